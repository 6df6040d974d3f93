"""The minimal PinballSim: the ball on predefined trajectories, with ground truth.

No walls, flippers or distractors: a bright ball on a dark 256 x 256 field
(the camera's field of view). Trajectories, in the paper's convention
(0 deg = +x, 90 deg = up, i.e. -y since image rows grow downwards):

- ``line``: a straight line through the field's centre along ``direction_deg``
  (one of the 8 directions or any angle); when the ball has fully left the
  field it re-enters on the opposite side, so a speed can be held for any time.
- ``circle``: a circle of ``circle_radius`` around the centre, ``cw`` or ``ccw``
  (as seen on the screen); the direction of motion turns through 360 deg.

Speed: fixed (``speed``) or the paper's profile (``SpeedProfile``): 0 to 1000
px/s in 100 px/s steps, each held 1 s, up and back down, repeated 3 times.
Position is the exact integral of that piecewise-constant speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .pinball import GROUND_TRUTH_DTYPE
from .render import Renderer, Scene, View

TRAJECTORIES = ("line", "circle")


@dataclass(frozen=True)
class SpeedProfile:
    """Piecewise-constant speed: ``0, step, ..., top, top - step, ..., step``
    (px/s), each held ``hold_s``, the cycle repeated ``cycles`` times."""

    step: float = 100.0
    top: float = 1000.0
    hold_s: float = 1.0
    cycles: int = 3

    def __post_init__(self):
        if self.step <= 0 or self.top < self.step or self.hold_s <= 0 or self.cycles < 1:
            raise ValueError("speed profile needs step > 0, top >= step, hold_s > 0 and cycles >= 1")

    @property
    def speeds(self) -> np.ndarray:
        n = int(round(self.top / self.step))
        up = np.arange(n + 1) * self.step
        one = np.concatenate([up, up[-2:0:-1]])
        return np.tile(one, self.cycles)

    @property
    def duration_s(self) -> float:
        return len(self.speeds) * self.hold_s

    def speed_at(self, t: np.ndarray) -> np.ndarray:
        v = self.speeds
        k = np.clip(np.floor(np.asarray(t, dtype=np.float64) / self.hold_s).astype(np.int64), 0, len(v) - 1)
        return v[k]

    def distance_at(self, t: np.ndarray) -> np.ndarray:
        """Path length travelled by time ``t`` (px): the integral of the speed."""
        v = self.speeds
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration_s)
        cum = np.concatenate([[0.0], np.cumsum(v) * self.hold_s])
        k = np.clip(np.floor(t / self.hold_s).astype(np.int64), 0, len(v) - 1)
        return cum[k] + v[k] * (t - k * self.hold_s)


@dataclass(frozen=True)
class ConstantSpeed:
    """A fixed speed (px/s) for ``duration_s``."""

    speed: float
    duration_s: float

    def __post_init__(self):
        if self.speed < 0 or self.duration_s <= 0:
            raise ValueError(f"speed must be >= 0 and duration > 0, got {self.speed}, {self.duration_s}")

    def speed_at(self, t):
        return np.full(np.shape(t), float(self.speed))

    def distance_at(self, t):
        return self.speed * np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration_s)


class MinimalSim:
    """Minimal PinballSim. ``scene(t)`` and ``ground_truth()`` are exact at any time.

    ``trajectory``: "line" (with ``direction_deg``) or "circle" (with
    ``rotation`` "cw"/"ccw"); ``speed``: px/s, or None for the paper's profile;
    ``duration_s`` is the profile's (63 s) unless given with a fixed speed.
    """

    def __init__(self, trajectory: str = "line", direction_deg: float = 0.0, rotation: str = "ccw",
                 speed: float | None = None, duration_s: float | None = None, field: float = 256.0,
                 ball_radius: float = 15.0, circle_radius: float = 80.0, gt_step_ms: float = 1.0,
                 profile: SpeedProfile | None = None):
        if trajectory not in TRAJECTORIES:
            raise ValueError(f"trajectory must be one of {TRAJECTORIES}, got {trajectory!r}")
        if rotation not in ("cw", "ccw"):
            raise ValueError(f"rotation must be 'cw' or 'ccw', got {rotation!r}")
        if circle_radius + ball_radius > field / 2:
            raise ValueError("the circle must fit in the field")
        self.trajectory, self.direction_deg, self.rotation = trajectory, float(direction_deg), rotation
        self.field, self.ball_radius, self.circle_radius, self.gt_step_ms = field, ball_radius, circle_radius, gt_step_ms
        if speed is None:
            self.motion = profile or SpeedProfile()
        else:
            self.motion = ConstantSpeed(float(speed), float(duration_s) if duration_s else 5.0)
        self.duration_s = float(duration_s) if duration_s else self.motion.duration_s
        c = field / 2.0
        self.centre = (c, c)
        # a line wraps once the ball is fully outside the field (beyond the half-diagonal)
        self.wrap = 2.0 * (c * math.sqrt(2.0) + ball_radius + 2.0)
        self.start = -(c - ball_radius - 2.0)  # ball fully visible near the entry edge at t = 0
        self._renderers = {}

    def state(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position and velocity (px, px/s) at times ``t`` (s)."""
        t = np.asarray(t, dtype=np.float64)
        d = self.motion.distance_at(t)
        v = self.motion.speed_at(t)
        cx, cy = self.centre
        if self.trajectory == "line":
            a = math.radians(self.direction_deg)
            ux, uy = math.cos(a), -math.sin(a)
            s = np.mod(d + self.start + self.wrap / 2.0, self.wrap) - self.wrap / 2.0
            return cx + s * ux, cy + s * uy, v * ux, v * uy
        sign = 1.0 if self.rotation == "ccw" else -1.0
        th = sign * d / self.circle_radius  # start at angle 0 (right of the centre)
        x = cx + self.circle_radius * np.cos(th)
        y = cy - self.circle_radius * np.sin(th)
        # d/dt of (cos th, -sin th) * rho  =  sign * v * (-sin th, -cos th)
        return x, y, -sign * v * np.sin(th), -sign * v * np.cos(th)

    def scene(self, t_s: float) -> Scene:
        x, y, _, _ = self.state(t_s)
        return Scene((float(x), float(y), self.ball_radius))

    def ground_truth(self, t0_s: float = 0.0, t1_s: float | None = None) -> np.ndarray:
        """Rows every ``gt_step_ms`` over ``[t0_s, t1_s)`` (``GROUND_TRUTH_DTYPE``)."""
        t1_s = self.duration_s if t1_s is None else t1_s
        t = np.arange(t0_s * 1000.0, t1_s * 1000.0 - 1e-9, self.gt_step_ms) / 1000.0
        x, y, vx, vy = self.state(t)
        gt = np.zeros(len(t), GROUND_TRUTH_DTYPE)
        gt["t_ms"], gt["x"], gt["y"], gt["vx"], gt["vy"] = t * 1000.0, x, y, vx, vy
        gt["speed"] = np.hypot(vx, vy)
        return gt

    def view(self, out: int = 128) -> View:
        return View(0.0, 0.0, self.field, out)

    def render(self, view: View | None = None, t_s: float = 0.0) -> np.ndarray:
        view = view or self.view()
        if view not in self._renderers:
            self._renderers[view] = Renderer(view)
        return self._renderers[view].render(self.scene(t_s))
