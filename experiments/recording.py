"""Recordings of the minimal simulator: a trajectory spec (JSON-able, so a cell can name it) through the
60 Hz display and the EVK4-preset camera into events, and the simulator's ground truth over intervals.

Positions: the simulator's field is 256 px; the camera's 128 x 128 ROI sees it at half scale (``SCALE``).
"""

from __future__ import annotations

import json

import numpy as np

ROI = 128
FIELD = 256.0
SCALE = ROI / FIELD  # input px per simulator px (the camera ROI sees the 256 px field on 128 px)

_EVENTS: dict = {}


def profile_from(spec: dict | None):
    """A ``SpeedProfile`` from a JSON-able spec (None: the paper's 0-1000 px/s, 63 s)."""
    from sim.minimal import SpeedProfile

    return SpeedProfile(**(spec or {}))


def make_sim(traj: dict):
    """A ``MinimalSim`` from a JSON-able trajectory spec: ``{"trajectory": "line",
    "direction_deg": 90, "profile": {...}}`` or ``{"trajectory": "line",
    "direction_deg": 0, "speed": 500, "duration_s": 2}`` or ``{"trajectory":
    "circle", "rotation": "cw", "speed": 1000, "duration_s": 3}``."""
    from sim.minimal import MinimalSim

    kw = dict(trajectory=traj.get("trajectory", "line"), direction_deg=float(traj.get("direction_deg", 0.0)),
              rotation=traj.get("rotation", "ccw"))
    if traj.get("speed") is not None:
        kw.update(speed=float(traj["speed"]), duration_s=float(traj["duration_s"]))
    else:
        kw.update(profile=profile_from(traj.get("profile")))
    return MinimalSim(**kw)


def record_events(traj: dict, seed: int = 0, refresh_hz: float | None = 60.0):
    """(events, ground_truth, duration_s) of a trajectory through the 60 Hz
    display and the EVK4-preset camera (128 x 128 ROI); cached per process."""
    key = json.dumps([traj, seed, refresh_hz], sort_keys=True)
    if key in _EVENTS:
        return _EVENTS[key]
    from sim.camera import EventCamera
    from sim.display import Display
    from sim.pipeline import record

    sim = make_sim(traj)
    dur = float(sim.duration_s)
    ev, gt = record(sim, dur, display=Display(refresh_hz), camera=EventCamera("evk4", shape=(ROI, ROI), seed=seed))
    while _EVENTS and (len(_EVENTS) >= 8 or sum(len(v[0]) for v in _EVENTS.values()) + len(ev) > 8_000_000):
        _EVENTS.pop(next(iter(_EVENTS)))
    _EVENTS[key] = (ev, gt, dur)
    return ev, gt, dur


def truth_over(gt: np.ndarray, a_ms, b_ms) -> dict:
    """Ground truth over the intervals [a, b) ms (rows every 1 ms): ``speed`` (mean), ``const`` (the speed
    did not change inside), ``in_view`` (the ball centre inside the field throughout), and the row indices
    ``a``, ``b`` (b > a) the intervals map to."""
    t = gt["t_ms"]
    a = np.searchsorted(t, a_ms, side="left")
    b = np.minimum(np.maximum(np.searchsorted(t, b_ms, side="left"), a + 1), len(gt))
    a = np.minimum(a, b - 1)
    sp = gt["speed"]
    csum = np.concatenate([[0.0], np.cumsum(sp)])
    chg = np.concatenate([[0], np.cumsum(sp[1:] != sp[:-1])])  # speed changes up to each row
    inside = (gt["x"] >= 0) & (gt["x"] <= FIELD) & (gt["y"] >= 0) & (gt["y"] <= FIELD)
    isum = np.concatenate([[0], np.cumsum(~inside)])
    return {"speed": (csum[b] - csum[a]) / (b - a), "const": chg[b - 1] == chg[a],
            "in_view": (isum[b] - isum[a]) == 0, "a": a, "b": b}
