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
  are), from the displacement of successive positions
  (``phi_source="displacement"``), or from the track (``phi_source="track"``:
  the least-squares velocity of the last ``track_n`` positions, each within
  ``max_gap_s`` of the next; beyond the paper);
- takes v from the speed model when one is given, else from the track fit
  with ``phi_source="track"``, else from the displacement of successive
  positions divided by the time between them (the ``v_source`` reported in
  ``last``). Positions older than ``max_gap_s`` are not used for a
  displacement or a track (the ball left the view, or a new episode).

Why a track: one package's position is good to ~3 game px (median, the paper's game), so a velocity from two
successive positions 16.7 ms apart carries ~250 px/s of noise, and the readout angle near the flippers is
pulled by the flippers' own events. On the paper's game a least-squares line through the last 4-5 positions
predicts the ball near the flippers 21.7 ms ahead to ~5 px (median) where the readout angle with the two-point
speed misses by ~19 px, worse than predicting no motion at all (``docs/closed_loop.md``).

The time a state refers to (``t_s``) is the mean time of the filter-map spikes
that made its position, mapped back from program steps to game time.
"""

from __future__ import annotations

import math

import numpy as np

from pinball_model.decode import ball_cells, coarse_direction, ds_sizes_for, fine_angle, winning_mfr
from pinball_model.speed import SpeedModel
from pinball_model.state import BallState, input_to_game


PHI_SOURCES = ("readout", "displacement", "track")


def track_velocity(track) -> tuple[float, float]:
    """Least-squares velocity (px/s) of ``[(x, y, t_s), ...]`` (>= 2 points at distinct times): the slope
    of x(t) and y(t); for two points, their displacement over the time between them."""
    if len(track) == 2:
        (x0, y0, t0), (x1, y1, t1) = track
        return (x1 - x0) / (t1 - t0), (y1 - y0) / (t1 - t0)
    t = np.array([p[2] for p in track], dtype=np.float64)
    tc = t - t.mean()
    den = float(tc @ tc)
    return (float(tc @ np.array([p[0] for p in track])) / den,
            float(tc @ np.array([p[1] for p in track])) / den)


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
                 width: int = 64, stride: int = 2, track_n: int = 4):
        if position not in ("cluster", "centroid"):
            raise ValueError(f"position must be 'cluster' or 'centroid', got {position!r}")
        if phi_source not in PHI_SOURCES:
            raise ValueError(f"phi_source must be one of {PHI_SOURCES}, got {phi_source!r}")
        if int(track_n) < 2:
            raise ValueError(f"track_n must be >= 2 positions, got {track_n}")
        self.view, self.position, self.phi_source = view, position, phi_source
        self.speed_model = speed_model
        if speed_model is not None and not hasattr(speed_model, "predict"):
            self.speed_model = SpeedModel.load(speed_model)
        self.r_cells, self.min_spikes, self.max_gap_s = cluster_radius_cells, min_spikes, max_gap_s
        self.width, self.stride, self.track_n = width, stride, int(track_n)
        self.reset()

    def reset(self) -> None:
        self._track: list[tuple[float, float, float]] = []  # (x, y, t_s) of the last positions, oldest first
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
        if self._track and not 1e-4 < t - self._track[-1][2] <= self.max_gap_s:
            self._track = []  # a gap (or time not advancing): a new track
        self._track = (self._track + [(x, y, t)])[-self.track_n:]
        fit = self._track if self.phi_source == "track" else self._track[-2:]
        disp = track_velocity(fit) if len(fit) >= 2 else None
        v, v_source = None, "none"
        if self.speed_model is not None and coarse is not None:
            mfr = winning_mfr(rec, ds_sizes_for(getattr(self.speed_model, "rf_size", 3)), direction=coarse)
            v = float(self.speed_model.predict(mfr)) / self.view.scale  # input px/s -> game px/s
            v_source = "speed_model"
        elif disp is not None:
            v, v_source = math.hypot(*disp), "track" if self.phi_source == "track" else "displacement"
        phi, phi_source = None, "none"
        if self.phi_source == "readout" and (readout is not None or coarse is not None):
            phi, phi_source = (readout, "readout") if readout is not None else (float(coarse), "wta")
        elif disp is not None and (disp[0] or disp[1]):
            phi = math.degrees(math.atan2(-disp[1], disp[0])) % 360.0
            phi_source = "track" if self.phi_source == "track" else "displacement"
        self.last = {"seen": True, "x": x, "y": y, "t_s": t, "v": v, "phi": phi, "coarse": coarse,
                     "v_source": v_source, "phi_source": phi_source}
        if v is None or phi is None:  # position only: predict no motion
            return BallState(x, y, 0.0, 0.0 if phi is None else phi, t)
        return BallState(x, y, v, phi, t)
