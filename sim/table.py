"""Playfield geometry of the interactive PinballSim, and its two presets.

Both presets share the authors' public game (MazdakFatahi/PinBallSimulator,
``PinBallGameEnvironment.py`` with the settings of its ``game.py``): a 256 px
wide table, flipper pivots at a quarter and three quarters of the width,
flipper length ``W//4 - (5R)//4``, idle angles of 45 deg (pointing down
towards the drain) and active angles of 0 deg (horizontal), and a camera
field of view of 256 x 256 px over the flipper zone and drain.

- ``upstream`` (:func:`upstream_table`): the authors' game, the one the
  paper's players and its nPA loop played (every constant and where it comes
  from is in the function's docstring);
- ``pinballsim`` (:func:`pinballsim_table`): this project's first table, with
  inlanes that return a struck ball to the flippers and no hit boost.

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
    """A round bumper: passive with the default gain 1 (restitution <= 1 adds no energy); the
    upstream game's return 1.2x the reflected velocity (``gain``)."""

    x: float
    y: float
    radius: float
    restitution: float = 0.9
    gain: float = 1.0  # the whole velocity is multiplied by this after a contact (upstream: 1.2)

    def capsule(self) -> Capsule:
        return Capsule(self.x, self.y, self.x, self.y, self.radius, self.restitution, CONTACT_BUMPER, self.gain)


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
    The ball drains when its centre passes ``drain_y``. A new ball starts
    uniformly in ``spawn_box`` with ``(vx, vy)`` uniform in ``spawn_v``
    (vx0, vx1, vy0, vy1 px/s), rounded to multiples of ``spawn_v_step`` when
    it is > 0. ``hit_boost``: a flipper's hit reflects the ball's velocity
    about the contact normal and multiplies it by this (then the speed cap
    applies) and moves the ball ``hit_clearance`` px off the flipper; 1.0
    keeps the flipper's own contact response. ``relaunch_below``: a ball
    resting (speed < ``stuck_speed`` px/s) with its centre below this y is
    relaunched from the spawn box within the same episode (None: never).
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
    spawn_v: tuple[float, float, float, float] = (-200.0, 200.0, 0.0, 150.0)  # vx0, vx1, vy0, vy1 (px/s)
    spawn_v_step: float = 0.0
    hit_boost: float = 1.0
    hit_clearance: float = 0.0
    relaunch_below: float | None = None
    stuck_speed: float = 3.0
    name: str = ""

    def __post_init__(self):
        if self.left is None or self.right is None:
            raise ValueError("a table needs a left and a right flipper")
        x0, y0, s = self.fov
        if s <= 0 or x0 < 0 or x0 + s > self.width:
            raise ValueError(f"field of view {self.fov} must lie within the table width {self.width}")
        if self.hit_boost <= 0 or self.hit_clearance < 0 or self.stuck_speed < 0:
            raise ValueError("hit_boost > 0, hit_clearance >= 0 and stuck_speed >= 0 are required")

    def static_colliders(self) -> list[Capsule]:
        return [Capsule(*w, radius=0.0, restitution=self.wall_restitution, kind=CONTACT_WALL)
                for w in self.walls] + [b.capsule() for b in self.bumpers]


def pinballsim_table(ball_radius: float = 15.0, with_bumpers: bool = True, n_leds: int = 4) -> Table:
    """This project's first table (preset ``pinballsim``), 256 x 512 px: the
    upstream flippers, but inlanes that guide the ball from the side walls to
    the flipper pivots, everything below the flippers drains, no hit boost."""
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
    return Table(w, h, r, walls, bumpers, leds, left, right, fov=(0.0, 256.0, 256.0), drain_y=h + r,
                 name="pinballsim")


# The authors' game (PinBallSimulator, PinBallGameEnvironment.py; settings of its game.py),
# in its own px and per-frame units at 60 frames/s.
UPSTREAM = {
    "width": 256,  # game.py: width=256
    "playground_height": 406,  # game.py: height = 250 + 256 + 150, bottom_area_height = 250 -> 656 - 250
    "ball_radius": 15.0,  # the paper: "radius = 15 px" (game.py passes 12; the paper's figure is used)
    "hit_boost": 55.5,  # FLIPPER_BOOST: the reflected velocity is multiplied by it
    "hitbox_scale": 1.1,  # collision_length = FLIPPER_LENGTH * 1.1
    "hit_clearance": 20.0,  # after a hit the ball is put at closest + normal * (R + 20)
    "wall_restitution": 0.98,  # WALL_RESTITUTION (side and top walls, the floor)
    "bumpers": ((0.5, 1 / 5, 15.0), (0.25, 1 / 3, 12.0), (0.75, 1 / 3, 12.0)),  # (x/W, y/H, r): game.py radii
    "bumper_gain": 1.2,  # "bounce": the reflected velocity x 1.2
    "n_leds": 10,  # game.py: num_leds = 10; radius 5, toggled every U(0.5, 1.5) s
    "launch_v_px_frame": (3, 10),  # _reset_ball: vx, vy = randint(3, 10) px/frame each
    "stuck_speed_px_frame": 0.05,  # both |v| components round to 0.0 px/frame at the floor: new ball
}


def upstream_table(ball_radius: float = UPSTREAM["ball_radius"], n_leds: int = UPSTREAM["n_leds"],
                   led_seed: int = 7) -> Table:
    """The authors' game (preset ``upstream``), the paper's table.

    Geometry (``U`` = :data:`UPSTREAM`): width W = 256, playground height
    H = 406, flipper pivots at (W/4, yf) and (3W/4, yf) with yf = H - H//5
    = 325. The bottom is a flat floor at yf left of the left pivot and right
    of the right one, with the 128 px centre gap between the pivots; the ball
    drains when its lowest point passes yf + L (L = W//4 - (5R)//4 = 46 px,
    the flipper length), i.e. its centre passes yf + L - R. No inlanes.
    Flippers idle at 45/135 deg and rise to 0/180 deg. Their collider is the
    upstream hit box, 1.1 L long. A hit reflects the ball's velocity and
    multiplies it by 55.5, capped at the 1000 px/s speed limit (so every hit
    sends the ball off at the cap), and moves it 20 px clear. Three bumpers
    at (W/2, 656/5) and (W/4, 656/3), (3W/4, 656/3) (656 is the upstream
    window height) of radii 15, 12, 12 that return 1.2x the reflected
    velocity. A new ball starts at (W/2, H/2) with vx and vy each a whole
    number of 3..10 px/frame (180..600 px/s), down and to the right. A ball
    at rest on the floor is relaunched within the same episode. Ten LEDs of
    radius 5 toggle every U(0.5, 1.5) s (placed at random upstream; here by
    ``led_seed``). Gravity 0.1 px/frame^2, friction 0.995/frame, speed cap
    1000 px/s are ``PhysicsParams``' defaults.

    The camera's 256 x 256 field of view spans x 0..256 and y yf + L - 256
    .. yf + L: the flippers and the drain, as the paper's ROI ("around the
    flippers and drain"). Upstream's ``show_fov`` box ends at the pivot line
    instead, which would cut the flippers off; the paper's words are used.
    Departure from upstream: walls are swept capsules, so a ball meeting the
    floor's end point at a gap edge is deflected by the rounded end rather
    than by the upstream test on its centre's x.
    """
    import numpy as np

    U = UPSTREAM
    w, hp, r = float(U["width"]), float(U["playground_height"]), float(ball_radius)
    yf = hp - float(int(hp) // 5)  # 325
    length = float(int(w) // 4 - (5 * int(r)) // 4)  # 46 for R = 15
    hit_len = U["hitbox_scale"] * length
    left = FlipperGeometry((w / 4, yf), hit_len, idle_deg=45.0, active_deg=0.0, radius=0.5, restitution=1.0,
                           kind=CONTACT_LEFT)
    right = FlipperGeometry((3 * w / 4, yf), hit_len, idle_deg=135.0, active_deg=180.0, radius=0.5, restitution=1.0,
                            kind=CONTACT_RIGHT)
    walls = ((0.0, 0.0, w, 0.0), (0.0, 0.0, 0.0, yf), (w, 0.0, w, yf),  # top and sides
             (0.0, yf, w / 4, yf), (3 * w / 4, yf, w, yf))  # the floor either side of the centre gap
    h_win = 656.0
    bumpers = tuple(Bumper(fx * w, float(int(h_win * fy)), br, restitution=1.0, gain=U["bumper_gain"])
                    for fx, fy, br in U["bumpers"])
    rng = np.random.default_rng(led_seed)
    leds = tuple(Led(float(rng.integers(10, int(w) - 10)), float(rng.integers(10, int(hp) - 10)), 5.0,
                     2.0 * float(rng.uniform(0.5, 1.5)), float(rng.uniform(0.0, 1.0))) for _ in range(n_leds))
    v0, v1 = U["launch_v_px_frame"]
    fps = 60.0
    bottom = yf + length
    return Table(w, hp, r, walls, bumpers, leds, left, right, fov=(0.0, bottom - 256.0, 256.0),
                 drain_y=bottom - r, wall_restitution=U["wall_restitution"],
                 spawn_box=(w / 2, hp / 2, w / 2, hp / 2), spawn_v=(v0 * fps, v1 * fps, v0 * fps, v1 * fps),
                 spawn_v_step=fps, hit_boost=U["hit_boost"], hit_clearance=U["hit_clearance"],
                 relaunch_below=yf - r - 1.0, stuck_speed=U["stuck_speed_px_frame"] * fps, name="upstream")


#: the named tables (``--table NAME``)
TABLES = {"upstream": upstream_table, "pinballsim": pinballsim_table}


def make_table(name: str) -> Table:
    """A preset by name; a clear error naming the presets otherwise."""
    if isinstance(name, Table):
        return name
    if name not in TABLES:
        raise ValueError(f"unknown table {name!r}: choose one of {', '.join(TABLES)}")
    return TABLES[name]()
