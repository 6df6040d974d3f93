"""The strike policy of the paper: constant-velocity prediction + strike regions.

Given the decoded ball state ``(x, y, v, phi)`` at time ``t`` (game px, px/s,
phi in degrees with 0 = +x and 90 = up, i.e. towards -y in image rows), the
ball position one horizon ``dt`` ahead is (paper, eq. update_x_y)

    x' = x + v cos(phi) dt,     y' = y - v sin(phi) dt

and the policy triggers a flipper whenever ``(x', y')`` *enters* that
flipper's strike region (the rising edge: one trigger per entry, not one per
decision while inside; ``trigger="inside"`` gives the latter). The horizon is
the package duration plus the loop latency (``latency_s``, default 5 ms, the
network's synaptic-delay latency): 16.7 + 5 = 21.7 ms, the paper's reaction
time, for a full AECP package.

Strike regions (paper, closed-loop section), for a flipper of pivot P, length
L, rest (idle) angle a0 and raised (active) angle a1, ball radius R:

- ``binary`` (binary gate): "a disc of one ball-radius around the flipper":
  every point within ``R * f(s)`` of the raised flipper's surface, i.e.
  within ``R * f(s) + r_f`` of the segment from P to the raised tip (r_f the
  flipper's own radius, 4 px; a capsule: the union of discs of radius R
  around the flipper), where a ball touches the raised flipper. This is the upstream game's hit test (MazdakFatahi/
  PinBallSimulator, ``_check_flippers_collision``: the ball centre closer
  than one ball radius to the flipper segment at its current, i.e. raised,
  angle), and the paper scores a hit with the same condition. Our gate
  sweeps rest -> raised within its frame, so a ball in this region is
  struck whether it lies above the raised flipper or inside the sweep.
- ``solid``: the triangle (P, rest tip, raised tip) the flipper sweeps,
  scaled by ``f(s)`` about its centroid; the predicted centre must lie in it.

Re-arming (``rearm_px``, beyond the paper; 0 = the paper's policy): a flipper that fired stays disarmed
until a decoded ball position lies more than ``rearm_px`` outside its strike region. One descent then gets
one strike: after a hit the ball leaves upwards, but the decoded velocity lags the reversal by a package or
two, so the paper's policy predicts the ball still entering the region and fires again at nothing (on the
paper's game most wasted actions are of this kind: ``docs/closed_loop.md``).

Strike-region size ``s1 .. s9`` (the solid-regime sweep, smallest to largest):
a linear scale factor ``f(s_k) = 2 ** ((k - 5) / 4)``, so s5 = 1 is the
nominal region of the paper, s1 half its linear size (a quarter of its area),
s9 twice it (four times the area), in equal ratios of 2^(1/4) per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pinball_model.state import BallState

REGIMES = ("binary", "solid")
SIZES = tuple(range(1, 10))
NOMINAL_SIZE = 5
DEFAULT_LATENCY_S = 0.005


def parse_size(size) -> int:
    """``5``, ``"5"``, ``"s5"`` -> 5; refuses anything outside s1..s9."""
    text = str(size).strip().lower()
    if text.startswith("s"):
        text = text[1:]
    try:
        k = int(text)
    except ValueError:
        raise ValueError(f"strike-region size must be s1..s9, got {size!r}") from None
    if k not in SIZES:
        raise ValueError(f"strike-region size must be s1..s9, got {size!r}")
    return k


def size_factor(size) -> float:
    """Linear scale of strike region ``s_k``: 2^((k - 5) / 4) (s5 = 1, nominal)."""
    return 2.0 ** ((parse_size(size) - NOMINAL_SIZE) / 4.0)


@dataclass(frozen=True)
class Disc:
    cx: float
    cy: float
    r: float

    def contains(self, x: float, y: float) -> bool:
        return (x - self.cx) ** 2 + (y - self.cy) ** 2 <= self.r * self.r

    @property
    def centre(self) -> tuple[float, float]:
        return self.cx, self.cy

    @property
    def area(self) -> float:
        return math.pi * self.r * self.r


@dataclass(frozen=True)
class Capsule:
    """Points within ``r`` of the segment ``a``-``b``."""

    a: tuple[float, float]
    b: tuple[float, float]
    r: float

    def outside(self, x: float, y: float) -> float:
        """How far ``(x, y)`` lies outside the region (<= 0: inside)."""
        return self.distance(x, y) - self.r

    def distance(self, x: float, y: float) -> float:
        (ax, ay), (bx, by) = self.a, self.b
        dx, dy = bx - ax, by - ay
        ll = dx * dx + dy * dy
        u = 0.0 if ll == 0 else min(max(((x - ax) * dx + (y - ay) * dy) / ll, 0.0), 1.0)
        return math.hypot(x - ax - u * dx, y - ay - u * dy)

    def contains(self, x: float, y: float) -> bool:
        return self.distance(x, y) <= self.r

    @property
    def centre(self) -> tuple[float, float]:
        return (self.a[0] + self.b[0]) / 2.0, (self.a[1] + self.b[1]) / 2.0

    @property
    def area(self) -> float:
        return 2.0 * self.r * math.dist(self.a, self.b) + math.pi * self.r * self.r


@dataclass(frozen=True)
class Triangle:
    a: tuple[float, float]
    b: tuple[float, float]
    c: tuple[float, float]

    def outside(self, x: float, y: float) -> float:
        """How far ``(x, y)`` lies outside the triangle (0: inside or on it)."""
        if self.contains(x, y):
            return 0.0
        return min(Capsule(p, q, 0.0).distance(x, y) for p, q in ((self.a, self.b), (self.b, self.c),
                                                                    (self.c, self.a)))

    def contains(self, x: float, y: float) -> bool:
        def cross(p, q):
            return (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])

        d1, d2, d3 = cross(self.a, self.b), cross(self.b, self.c), cross(self.c, self.a)
        neg = d1 < 0 or d2 < 0 or d3 < 0
        pos = d1 > 0 or d2 > 0 or d3 > 0
        return not (neg and pos)

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.a[0] + self.b[0] + self.c[0]) / 3.0, (self.a[1] + self.b[1] + self.c[1]) / 3.0)

    def scaled(self, f: float) -> "Triangle":
        cx, cy = self.centre
        return Triangle(*(((p[0] - cx) * f + cx, (p[1] - cy) * f + cy) for p in (self.a, self.b, self.c)))

    @property
    def area(self) -> float:
        (ax, ay), (bx, by), (cx, cy) = self.a, self.b, self.c
        return abs((bx - ax) * (cy - ay) - (cx - ax) * (by - ay)) / 2.0

    @property
    def vertices(self) -> list[tuple[float, float]]:
        return [self.a, self.b, self.c]


def _tip(geom, angle_deg: float) -> tuple[float, float]:
    a = math.radians(angle_deg)
    return geom.pivot[0] + geom.length * math.cos(a), geom.pivot[1] + geom.length * math.sin(a)


def gate_region(geom, ball_radius: float, f: float = 1.0) -> Capsule:
    """The binary gate's strike region: within ``f * R`` of the raised flipper's
    surface (its centre line + the flipper's own radius)."""
    return Capsule(tuple(geom.pivot), _tip(geom, geom.active_deg), ball_radius * f + geom.radius)


def swept_triangle(geom) -> Triangle:
    """The triangle (pivot, rest tip, raised tip) a flipper sweeps."""
    return Triangle(tuple(geom.pivot), _tip(geom, geom.idle_deg), _tip(geom, geom.active_deg))


def strike_region(geom, regime: str, ball_radius: float, size=NOMINAL_SIZE):
    """The strike region of one flipper (see the module docstring)."""
    f = size_factor(size)
    if regime == "binary":
        return gate_region(geom, ball_radius, f)
    if regime == "solid":
        return swept_triangle(geom).scaled(f)
    raise ValueError(f"regime must be one of {REGIMES}, got {regime!r}")


class StrikePolicy:
    """``act(state, package_duration_s) -> (left, right)``.

    ``table``: the playfield (default the upstream table); ``size``: s1..s9;
    ``latency_s`` is added to the package duration to form the prediction
    horizon; ``trigger``: "enter" (rising edge of predicted-in-region, per
    flipper) or "inside" (every decision while inside). ``state`` None (no
    ball seen) never triggers and re-arms the edge detector. ``rearm_px`` > 0:
    a flipper that fired re-arms only once a decoded position lies more than
    ``rearm_px`` outside its region (see the module docstring).
    """

    def __init__(self, regime: str = "binary", size=NOMINAL_SIZE, table=None,
                 latency_s: float = DEFAULT_LATENCY_S, trigger: str = "enter", rearm_px: float = 0.0):
        if regime not in REGIMES:
            raise ValueError(f"regime must be one of {REGIMES}, got {regime!r}")
        if trigger not in ("enter", "inside"):
            raise ValueError(f"trigger must be 'enter' or 'inside', got {trigger!r}")
        if latency_s < 0:
            raise ValueError(f"latency_s must be >= 0, got {latency_s}")
        if not rearm_px >= 0:
            raise ValueError(f"rearm_px must be >= 0 (0: the paper's policy), got {rearm_px}")
        if table is None:
            from sim.table import pinballsim_table

            table = pinballsim_table()
        self.regime, self.size, self.trigger = regime, parse_size(size), trigger
        self.latency_s, self.rearm_px = float(latency_s), float(rearm_px)
        self.table = table
        self.regions = (strike_region(table.left, regime, table.ball_radius, size),
                        strike_region(table.right, regime, table.ball_radius, size))
        self.reset()

    def reset(self) -> None:
        self._inside = [False, False]
        self._armed = [True, True]
        self.last_prediction: tuple[float, float] | None = None

    def horizon(self, package_duration_s: float) -> float:
        return float(package_duration_s) + self.latency_s

    def inside(self, x: float, y: float) -> tuple[bool, bool]:
        return tuple(r.contains(x, y) for r in self.regions)

    def act(self, state: BallState | None, package_duration_s: float,
            horizon_s: float | None = None) -> tuple[bool, bool]:
        """Flipper commands for this decision. ``horizon_s`` overrides the
        paper's horizon (package duration + latency)."""
        if state is None:
            self._inside = [False, False]
            self.last_prediction = None
            return False, False
        h = self.horizon(package_duration_s) if horizon_s is None else float(horizon_s)
        px, py = state.predict(h)
        self.last_prediction = (px, py)
        now = self.inside(px, py)
        if self.trigger == "inside":
            out = now
        else:
            out = tuple(n and not was for n, was in zip(now, self._inside))
        self._inside = list(now)
        if self.rearm_px > 0:
            out = list(out)
            for i, region in enumerate(self.regions):
                if not self._armed[i]:
                    self._armed[i] = region.outside(state.x, state.y) > self.rearm_px
                    out[i] = False
                elif out[i]:
                    self._armed[i] = False
        return bool(out[0]), bool(out[1])
