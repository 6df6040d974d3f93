"""Ball state for the closed loop: network spikes -> (x, y, v, phi) in game units.

``pinball_model.decode.decode_state`` gives, per package, the filter-map
position (input px), the readout angle phi, the coarse WTA direction and,
when a calibrated speed model is given, the speed v from the winning DS
population's MFR (the paper's regression). This adapter

- maps input px to game px through the camera ``View``
  (``pinball_model.state.input_to_game``);
- optionally replaces the all-spike centroid by the centroid of the densest
  cluster (``position="cluster"``): the centroid of every filter-map spike is
  pulled towards blinking LEDs and moving flippers that are also in view;
- takes phi from the readout (``phi_source="readout"``; the coarse WTA
  direction when the readout is silent; the displacement direction when both
  are), or from the displacement of successive positions
  (``phi_source="displacement"``);
- takes v from the speed model when one is given, else from the displacement
  of successive positions divided by the time between them (the
  ``v_source`` reported in ``last``). Positions older than ``max_gap_s`` are
  not used for a displacement (the ball left the view, or a new episode).

The time a state refers to (``t_s``) is the mean time of the filter-map spikes
that made its position, mapped back from program steps to game time.
"""

from __future__ import annotations

import math

import numpy as np

from pinball_model.decode import ball_cells, coarse_direction, ds_sizes_for, fine_angle, winning_mfr
from pinball_model.speed import SpeedModel
from pinball_model.state import BallState, input_to_game


class LoopDecoder:
    """``decode(rec, t_start_s, t_end_s, step0, n_steps) -> BallState | None``.

    ``view``: the camera's ``View`` (game px <-> input px); ``speed_model``:
    a ``pinball_model.speed.SpeedModel`` or a path to its JSON (None: speed
    from displacement); ``position``: "cluster" or "centroid";
    ``cluster_radius_cells``: filter-map cells around the densest spike kept
    for the cluster centroid (a ball of radius 15 game px spans ~4 cells);
    ``min_spikes``: fewer filter-map spikes mean no ball.
    """

    def __init__(self, view, speed_model=None, position: str = "cluster", phi_source: str = "readout",
                 cluster_radius_cells: float = 5.0, min_spikes: int = 2, max_gap_s: float = 0.05,
                 width: int = 64, stride: int = 2):
        if position not in ("cluster", "centroid"):
            raise ValueError(f"position must be 'cluster' or 'centroid', got {position!r}")
        if phi_source not in ("readout", "displacement"):
            raise ValueError(f"phi_source must be 'readout' or 'displacement', got {phi_source!r}")
        self.view, self.position, self.phi_source = view, position, phi_source
        self.speed_model = speed_model
        if speed_model is not None and not hasattr(speed_model, "predict"):
            self.speed_model = SpeedModel.load(speed_model)
        self.r_cells, self.min_spikes, self.max_gap_s = cluster_radius_cells, min_spikes, max_gap_s
        self.width, self.stride = width, stride
        self.reset()

    def reset(self) -> None:
        self._prev = None  # (x, y, t_s) of the last position
        self.last: dict = {}

    def _position(self, rec, n_steps):
        cells = ball_cells(rec, self.width, self.min_spikes,
                           self.r_cells if self.position == "cluster" else None)
        if cells is None:
            return None
        ox, oy, steps = cells
        frac = float(np.mean(steps - rec.start_step) + 0.5) / max(n_steps, 1)
        return self.stride * ox.mean(), self.stride * oy.mean(), min(max(frac, 0.0), 1.0)

    # -- one package -----------------------------------------------------
    def decode(self, rec, t_start_s: float, t_end_s: float) -> BallState | None:
        pos = self._position(rec, rec.n_steps)
        if pos is None:
            self.last = {"seen": False}
            return None
        px, py, frac = pos
        x, y = input_to_game(self.view, px, py)
        t = t_start_s + frac * (t_end_s - t_start_s)
        coarse = coarse_direction(rec)
        readout = fine_angle(rec)
        disp = None
        if self._prev is not None and 1e-4 < t - self._prev[2] <= self.max_gap_s:
            dt = t - self._prev[2]
            disp = ((x - self._prev[0]) / dt, (y - self._prev[1]) / dt)
        self._prev = (x, y, t)
        v, v_source = None, "none"
        if self.speed_model is not None and coarse is not None:
            mfr = winning_mfr(rec, ds_sizes_for(getattr(self.speed_model, "rf_size", 3)), direction=coarse)
            v = float(self.speed_model.predict(mfr)) / self.view.scale  # input px/s -> game px/s
            v_source = "speed_model"
        elif disp is not None:
            v, v_source = math.hypot(*disp), "displacement"
        phi, phi_source = None, "none"
        if self.phi_source == "readout" and (readout is not None or coarse is not None):
            phi, phi_source = (readout, "readout") if readout is not None else (float(coarse), "wta")
        elif disp is not None and (disp[0] or disp[1]):
            phi, phi_source = math.degrees(math.atan2(-disp[1], disp[0])) % 360.0, "displacement"
        self.last = {"seen": True, "x": x, "y": y, "t_s": t, "v": v, "phi": phi, "coarse": coarse,
                     "v_source": v_source, "phi_source": phi_source}
        if v is None or phi is None:  # position only: predict no motion
            return BallState(x, y, 0.0, 0.0 if phi is None else phi, t)
        return BallState(x, y, v, phi, t)
