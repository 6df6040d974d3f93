"""Synthetic event streams written without a camera model.

A bright disc moving over a dark background: each pixel emits an ON event
when the disc's leading edge covers it and an OFF event when the trailing
edge uncovers it. Directions follow the paper: 0 deg = +x (right),
90 deg = up (-y, image rows grow downwards).
"""

from __future__ import annotations

import numpy as np

from snn_graph.program import make_events


def unit_vector(angle_deg: float) -> tuple[float, float]:
    a = np.deg2rad(angle_deg)
    return float(np.cos(a)), float(-np.sin(a))


def disc_events(path_xy: np.ndarray, times_us: np.ndarray, radius: float = 15.0,
                size: int = 128) -> np.ndarray:
    """Events of a disc whose centre is at ``path_xy[k]`` at ``times_us[k]``."""
    ys, xs = np.mgrid[0:size, 0:size]
    xs = xs.ravel().astype(np.float64)
    ys = ys.ravel().astype(np.float64)
    inside_prev = np.zeros(size * size, dtype=bool)
    chunks = []
    r2 = radius * radius
    for (cx, cy), t in zip(path_xy, times_us):
        inside = (xs - cx) ** 2 + (ys - cy) ** 2 <= r2
        on = np.flatnonzero(inside & ~inside_prev)
        off = np.flatnonzero(~inside & inside_prev)
        if len(on) or len(off):
            idx = np.concatenate([on, off])
            p = np.concatenate([np.ones(len(on), np.int8), np.zeros(len(off), np.int8)])
            chunks.append((idx, np.full(len(idx), int(t), np.int64), p))
        inside_prev = inside
    if not chunks:
        return make_events([], [], [], [])
    idx = np.concatenate([c[0] for c in chunks])
    return make_events(idx % size, idx // size, np.concatenate([c[1] for c in chunks]),
                       np.concatenate([c[2] for c in chunks]))


def moving_disc(angle_deg: float, speed_px_s: float, radius: float = 15.0, size: int = 128,
                offset_px: float = 0.0, sample_us: int = 250, lead_in_ms: float = 5.0):
    """A disc crossing the field of view in a straight line through its centre
    (shifted sideways by ``offset_px``), entering and leaving fully outside it.

    Returns ``(events, duration_ms)``; the path is sampled every ``sample_us``.
    """
    ux, uy = unit_vector(angle_deg)
    centre = np.array([(size - 1) / 2.0, (size - 1) / 2.0]) + offset_px * np.array([-uy, ux])
    half = size / np.sqrt(2.0) + radius + 2.0
    length = 2.0 * half
    duration_us = length / speed_px_s * 1e6
    t = np.arange(0.0, duration_us, sample_us)
    s = -half + speed_px_s * t / 1e6
    path = centre[None, :] + s[:, None] * np.array([ux, uy])[None, :]
    t_us = t + lead_in_ms * 1000.0
    events = disc_events(path, t_us, radius, size)
    return events, float(np.ceil((duration_us / 1000.0) + 2 * lead_in_ms))


def noise_events(rate_hz_per_px: float, duration_ms: float, size: int = 128, seed: int = 0,
                 height: int | None = None) -> np.ndarray:
    """Uniform background-activity noise, ON and OFF alike, on ``size`` x ``height`` pixels
    (square when ``height`` is None)."""
    rng = np.random.default_rng(seed)
    h = size if height is None else height
    n = rng.poisson(rate_hz_per_px * size * h * duration_ms / 1000.0)
    return make_events(rng.integers(0, size, n), rng.integers(0, h, n),
                       np.sort(rng.integers(0, int(duration_ms * 1000), n)), rng.integers(0, 2, n))


def crossings(angle_deg: float, speeds_px_s=(200.0, 500.0, 1000.0, 500.0), radius: float = 15.0,
              size: int = 128, gap_ms: float = 20.0):
    """The disc crossing the field of view once per speed, one pass after the
    other in the same direction (a speed profile, as the paper's minimal
    simulator). Returns ``(events, duration_ms)``."""
    parts, t0 = [], 0.0
    for v in speeds_px_s:
        ev, dur = moving_disc(angle_deg, v, radius, size)
        ev = ev.copy()
        ev["t"] += int(t0 * 1000)
        parts.append(ev)
        t0 += dur + gap_ms
    events = np.concatenate(parts)
    return events[np.argsort(events["t"], kind="stable")], float(np.ceil(t0))
