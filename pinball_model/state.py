"""The ball's state, in the two frames it is known in.

- :class:`DecodedState`: what the network says about one event package, in
  the network's input frame (pixels of the 128 x 128 input, input px/s);
  each field may be None (nothing seen, no speed model, a silent readout).
  ``pinball_model.decode.decode_state`` makes it.
- :class:`BallState`: what the strike policy acts on, in the game's frame
  (game px, game px/s), always complete. The closed loop's decoder and the
  oracle make it; :meth:`DecodedState.in_game` converts one into the other.

Both use image rows (y grows downwards) and angles with 0 = +x, 90 = up.
A camera ``view`` is anything with ``x0``, ``y0`` (the game point at the
input's corner) and ``scale`` (input px per game px), e.g. ``sim.render.View``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def input_to_game(view, px: float, py: float) -> tuple[float, float]:
    """Game coordinates of input pixel (px, py): pixel i covers ``x0 + (i + 1/2) / scale``."""
    s = view.scale
    return view.x0 + (px + 0.5) / s, view.y0 + (py + 0.5) / s


@dataclass(frozen=True)
class BallState:
    """The ball's state in the game's frame: position (game px), speed (game px/s),
    direction ``phi_deg`` (0 = +x, 90 = up, i.e. -y). ``t_s``: the time the
    state refers to (informative)."""

    x: float
    y: float
    v: float
    phi_deg: float
    t_s: float = 0.0

    @property
    def vx(self) -> float:
        return self.v * math.cos(math.radians(self.phi_deg))

    @property
    def vy(self) -> float:  # image rows grow downwards: up (90 deg) is -y
        return -self.v * math.sin(math.radians(self.phi_deg))

    @staticmethod
    def from_velocity(x: float, y: float, vx: float, vy: float, t_s: float = 0.0) -> "BallState":
        return BallState(x, y, math.hypot(vx, vy), math.degrees(math.atan2(-vy, vx)) % 360.0, t_s)

    def predict(self, dt_s: float) -> tuple[float, float]:
        """Constant-velocity position ``dt_s`` ahead."""
        return self.x + self.vx * dt_s, self.y + self.vy * dt_s


@dataclass
class DecodedState:
    """The decoded state of one package, in the network's input frame. ``x``, ``y``: input px (None: no
    filter-map spike); ``v``: speed in input px/s (None without a speed
    model or when the DS layer is silent); ``phi``: readout angle (deg, None
    when silent); ``coarse_dir``: one of the 8 directions (None when silent);
    ``mfr``: MFR of the winning DS population (spikes/neuron/s);
    ``t_ms``: end of the decoded window."""

    x: float | None
    y: float | None
    v: float | None
    phi: float | None
    coarse_dir: int | None
    mfr: float
    t_ms: float

    def as_tuple(self):
        return self.x, self.y, self.v, self.phi, self.coarse_dir

    def velocity(self) -> tuple[float, float] | None:
        """(vx, vy) in input px/s, image convention (vy > 0 is down), from v and
        phi (the readout) or, when the readout is silent, the coarse direction."""
        ang = self.phi if self.phi is not None else self.coarse_dir
        if self.v is None or ang is None:
            return None
        a = np.deg2rad(ang)
        return float(self.v * np.cos(a)), float(-self.v * np.sin(a))

    def in_game(self, view, t_s: float | None = None) -> BallState | None:
        """This state in the game's frame (None when no position was decoded).
        Without a speed or a direction it says "no motion" (v = 0), as the
        closed loop's decoder does; ``t_s`` defaults to the window's end."""
        if self.x is None or self.y is None:
            return None
        x, y = input_to_game(view, self.x, self.y)
        t = self.t_ms / 1000.0 if t_s is None else t_s
        ang = self.phi if self.phi is not None else self.coarse_dir
        if self.v is None or ang is None:
            return BallState(x, y, 0.0, 0.0 if ang is None else float(ang), t)
        return BallState(x, y, self.v / view.scale, float(ang), t)
