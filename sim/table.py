"""Playfield geometry of the interactive PinballSim.

Reference geometry follows the public upstream game (MazdakFatahi/
PinBallSimulator): a 256 px wide table, flipper pivots at a quarter and three
quarters of the width, flipper length ``W/4 - 5R/4``, idle angles of 45 deg
(pointing down towards the drain) and active angles of 0 deg (horizontal),
and a camera field of view of 256 x 256 px over the flipper zone and drain.
Angles are in image coordinates: a flipper of angle ``a`` points from its
pivot along ``(cos a, sin a)`` with y downwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .physics import CONTACT_BUMPER, CONTACT_LEFT, CONTACT_RIGHT, CONTACT_WALL, Capsule


@dataclass(frozen=True)
class FlipperGeometry:
    """One flipper: a capsule of ``radius`` from ``pivot`` to its tip.

    ``idle_deg``/``active_deg``: rest and raised angles (image coordinates);
    ``swing_frames``: frames a solid flipper takes to swing between them
    (angular speed = |active - idle| / (swing_frames / fps)).
    """

    pivot: tuple[float, float]
    length: float
    idle_deg: float
    active_deg: float
    radius: float = 4.0
    restitution: float = 0.7  # energy loss on flipper contact
    kind: int = CONTACT_LEFT

    def __post_init__(self):
        if self.length <= 0 or self.radius <= 0:
            raise ValueError("flipper length and radius must be > 0")
        if self.idle_deg == self.active_deg:
            raise ValueError("a flipper's idle and active angles must differ")

    def capsule(self, angle_deg: float) -> Capsule:
        a = math.radians(angle_deg)
        px, py = self.pivot
        return Capsule(px, py, px + self.length * math.cos(a), py + self.length * math.sin(a),
                       self.radius, self.restitution, self.kind)


@dataclass(frozen=True)
class Bumper:
    """A round passive bumper (restitution < 1: it never adds energy)."""

    x: float
    y: float
    radius: float
    restitution: float = 0.9

    def capsule(self) -> Capsule:
        return Capsule(self.x, self.y, self.x, self.y, self.radius, self.restitution, CONTACT_BUMPER)


@dataclass(frozen=True)
class Led:
    """A blinking LED, an event distractor: toggles every ``period_s / 2``, phase ``phase_s``."""

    x: float
    y: float
    radius: float = 5.0
    period_s: float = 0.8
    phase_s: float = 0.0

    def is_on(self, t_s: float) -> bool:
        return ((t_s + self.phase_s) % self.period_s) < self.period_s / 2.0


@dataclass(frozen=True)
class Table:
    """The playfield: walls (segments), bumpers, LEDs, two flippers, drain.

    ``fov``: (x0, y0, size) of the camera's field of view in playfield px.
    The ball drains when its centre passes ``drain_y``.
    """

    width: float = 256.0
    height: float = 512.0
    ball_radius: float = 15.0
    walls: tuple = ()
    bumpers: tuple = ()
    leds: tuple = ()
    left: FlipperGeometry | None = None
    right: FlipperGeometry | None = None
    fov: tuple[float, float, float] = (0.0, 256.0, 256.0)
    drain_y: float = 512.0 + 15.0
    wall_restitution: float = 0.98
    spawn_box: tuple[float, float, float, float] = (70.0, 30.0, 186.0, 60.0)  # x0, y0, x1, y1

    def __post_init__(self):
        if self.left is None or self.right is None:
            raise ValueError("a table needs a left and a right flipper")
        x0, y0, s = self.fov
        if s <= 0 or x0 < 0 or x0 + s > self.width:
            raise ValueError(f"field of view {self.fov} must lie within the table width {self.width}")

    def static_colliders(self) -> list[Capsule]:
        return [Capsule(*w, radius=0.0, restitution=self.wall_restitution, kind=CONTACT_WALL)
                for w in self.walls] + [b.capsule() for b in self.bumpers]


def upstream_table(ball_radius: float = 15.0, with_bumpers: bool = True, n_leds: int = 4) -> Table:
    """The reference table (see module docstring), 256 x 512 px."""
    w, h, r = 256.0, 512.0, ball_radius
    yf = 420.0  # flipper pivots: inside the 256..512 field of view, above the drain
    length = w / 4 - 5 * r / 4
    left = FlipperGeometry((w / 4, yf), length, idle_deg=45.0, active_deg=0.0, kind=CONTACT_LEFT)
    right = FlipperGeometry((3 * w / 4, yf), length, idle_deg=135.0, active_deg=180.0, kind=CONTACT_RIGHT)
    y_lane = 340.0  # inlanes guide the ball from the side walls to the flipper pivots
    walls = (
        (0.0, 40.0, 0.0, y_lane), (w, 40.0, w, y_lane),  # sides
        (0.0, 40.0, 40.0, 0.0), (40.0, 0.0, w - 40.0, 0.0), (w - 40.0, 0.0, w, 40.0),  # top with chamfers
        (0.0, y_lane, w / 4 - 4.0, yf - 2.0), (w, y_lane, 3 * w / 4 + 4.0, yf - 2.0),  # inlanes
    )
    bumpers = (Bumper(80.0, 140.0, 20.0), Bumper(176.0, 140.0, 20.0), Bumper(128.0, 215.0, 24.0)) if with_bumpers else ()
    led_spots = [(22.0, 290.0, 0.9, 0.0), (234.0, 290.0, 0.7, 0.2), (30.0, 470.0, 1.1, 0.5), (226.0, 470.0, 0.6, 0.1),
                 (60.0, 270.0, 1.3, 0.3), (196.0, 270.0, 0.5, 0.4)]
    leds = tuple(Led(x, y, 5.0, p, ph) for x, y, p, ph in led_spots[:n_leds])
    return Table(w, h, r, walls, bumpers, leds, left, right, fov=(0.0, 256.0, 256.0), drain_y=h + r)
