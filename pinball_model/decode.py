"""Reading the ball's direction, position and speed out of the sP network's spikes.

Each decoder of one recording (``coarse_direction(rec)``, ...) has a twin for many windows of one run
(``coarse_directions(wta, ds)``, ...), beside it: the twin reads per-window spike counts
(``*_counts_by_window(rec, edges)``, window k = steps [edges[k], edges[k+1])) and answers what the decoder
would answer on ``rec.window(edges[k], edges[k+1])``, -1 or nan where the decoder answers None.
"""

from __future__ import annotations

import numpy as np

from snn_graph import Recording
from snn_graph.connectors import wrap_deg

from .builder import DIRECTIONS, DS_POPULATIONS, ds_name
from .state import DecodedState

N_READOUT = 36


def ds_counts(rec: Recording) -> dict[int, int]:
    """Spike count of each DS population, keyed by preferred direction (deg)."""
    return {a: int(len(rec.times(name))) for a, name in zip(DIRECTIONS, DS_POPULATIONS)}


def ds_counts_by_window(rec: Recording, edges: np.ndarray) -> np.ndarray:
    """``ds_counts`` of each window: windows x 8, columns in ``DIRECTIONS`` order."""
    return np.stack([_counts_by_window(rec.times(ds_name(a)), edges) for a in DIRECTIONS], axis=1)


def _counts_by_window(steps: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Spikes per window [edges[k], edges[k+1]) of sorted spike ``steps``."""
    return np.diff(np.searchsorted(steps, edges, side="left"))


def _per_neuron_by_window(steps: np.ndarray, idx: np.ndarray, edges: np.ndarray, n: int) -> np.ndarray:
    """Spikes of each of ``n`` neurons per window [edges[k], edges[k+1]): windows x n."""
    w = np.searchsorted(edges, steps, side="right") - 1
    ok = (w >= 0) & (w < len(edges) - 1)
    out = np.zeros((max(len(edges) - 1, 0), n), np.int64)
    np.add.at(out, (w[ok], idx[ok]), 1)
    return out


def winning_direction(rec: Recording) -> int | None:
    """Preferred direction of the most active DS population (None if all silent)."""
    counts = ds_counts(rec)
    best = max(counts, key=counts.get)
    return best if counts[best] > 0 else None


def winning_directions(ds: np.ndarray) -> np.ndarray:
    """``winning_direction`` of each window from ``ds_counts_by_window``'s counts; -1 where all are silent."""
    return np.where(ds.max(axis=1) > 0, np.array(list(DIRECTIONS))[np.argmax(ds, axis=1)], -1)


def readout_counts(rec: Recording) -> np.ndarray:
    return rec.per_neuron("angle_readout", N_READOUT)


def readout_counts_by_window(rec: Recording, edges: np.ndarray) -> np.ndarray:
    """``readout_counts`` of each window: windows x 36."""
    t, i = rec.spikes["angle_readout"]
    return _per_neuron_by_window(t, i, edges, N_READOUT)


def readout_peaks(rec: Recording) -> list[float]:
    """Preferred angles (deg) of the most active readout neuron(s); ties all listed."""
    c = readout_counts(rec)
    if c.max() == 0:
        return []
    return [10.0 * j for j in np.flatnonzero(c == c.max())]


#: the readout neurons' preferred angles (rad), and their sines and cosines
_PHI = np.deg2rad(np.arange(N_READOUT) * 360.0 / N_READOUT)
_SIN_PHI, _COS_PHI = np.sin(_PHI), np.cos(_PHI)


def readout_angle(rec: Recording) -> float | None:
    """Population-vector estimate of the direction from the readout (deg, 0..360)."""
    if not len(rec.indices("angle_readout")):
        return None
    c = readout_counts(rec).astype(np.float64)
    return float(np.rad2deg(np.arctan2((c * _SIN_PHI).sum(), (c * _COS_PHI).sum())) % 360.0)


def readout_angles(readout: np.ndarray) -> np.ndarray:
    """``readout_angle`` of each window from ``readout_counts_by_window``'s counts; nan where silent."""
    s, c = readout @ _SIN_PHI, readout @ _COS_PHI
    ang = np.rad2deg(np.arctan2(s, c)) % 360.0
    return np.where(readout.sum(axis=1) > 0, ang, np.nan)


def angle_error(a: float, b: float) -> float:
    """Unsigned angular distance in degrees."""
    return float(abs(wrap_deg(a - b)))


# --------------------------------------------------------------------------
# Ball state (x, y, v, phi) for the closed loop and the characterisation.
#
# Conventions: positions are in *input-pixel* indices of the 128 x 128 input
# (column x, row y; filter-map cell o is centred on input pixel 2 o), angles
# in degrees with 0 = +x and 90 = up (-y), speeds in input px/s unless a
# speed model says otherwise. ``ds_wta`` neuron k stands for the k-th entry
# of ``DIRECTIONS`` (0, 45, ..., 315 deg), as the builder connects them.

WTA_DIRECTIONS: list[int] = list(DIRECTIONS)
FILTER_STRIDE = 2  # filter-map cell o is centred on input pixel FILTER_STRIDE * o


def _restrict(rec: Recording, window: tuple[int, int] | None) -> Recording:
    return rec if window is None else rec.window(int(window[0]), int(window[1]))


def ball_cells(rec: Recording, width: int = 64, min_spikes: int = 1,
               cluster_radius_cells: float | None = None):
    """The filter-map spikes that make the ball: ``(ox, oy, steps)`` of the cells
    that fired, or None when fewer than ``min_spikes``. With
    ``cluster_radius_cells`` only the densest cluster is kept (the spikes within
    that radius of the spike with the most neighbours): blinking LEDs and moving
    flippers in view would otherwise pull the centroid."""
    steps, idx = rec.times("filter_map"), rec.indices("filter_map")
    if len(idx) < max(min_spikes, 1):
        return None
    ox = (idx % width).astype(np.float64)
    oy = (idx // width).astype(np.float64)
    if cluster_radius_cells is not None and len(idx) > 1:
        keep = _densest_cluster(ox, oy, float(cluster_radius_cells) ** 2)
        if keep.sum() < max(min_spikes, 1):
            return None
        ox, oy, steps = ox[keep], oy[keep], steps[keep]
    return ox, oy, steps


def _densest_cluster(ox, oy, r2):
    """The spikes within sqrt(r2) of the spike with the most such neighbours (the first on ties)."""
    n = ox.shape[0]
    best, best_count = 0, -1
    for i in range(n):
        c = 0
        for j in range(n):
            dx, dy = ox[i] - ox[j], oy[i] - oy[j]
            c += dx * dx + dy * dy <= r2
        if c > best_count:
            best, best_count = i, c
    keep = np.empty(n, np.bool_)
    for j in range(n):
        dx, dy = ox[best] - ox[j], oy[best] - oy[j]
        keep[j] = dx * dx + dy * dy <= r2
    return keep


try:
    from numba import njit

    _densest_cluster = njit(cache=True, nogil=True)(_densest_cluster)
except ImportError:  # plain Python: the same loops
    pass


def ball_position(rec: Recording, window: tuple[int, int] | None = None, width: int = 64,
                  min_spikes: int = 1, cluster_radius_cells: float | None = None) -> tuple[float, float] | None:
    """Ball centre (x, y) in input-pixel indices: the spike-weighted centroid
    of the filter-map cells that fired (in ``window`` = (start_step,
    stop_step) if given; of the densest cluster with ``cluster_radius_cells``),
    cell (ox, oy) mapped to input pixel (2 ox, 2 oy).
    None when fewer than ``min_spikes`` filter-map spikes."""
    cells = ball_cells(_restrict(rec, window), width, min_spikes, cluster_radius_cells)
    if cells is None:
        return None
    ox, oy, _ = cells
    return float(FILTER_STRIDE * ox.mean()), float(FILTER_STRIDE * oy.mean())


def ball_positions(rec: Recording, edges: np.ndarray, width: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ball_position`` (all filter-map spikes, no cluster) of each window: ``(x, y, n)``, the centroid in
    input-pixel indices (nan where the filter map is silent) and the filter-map spikes counted."""
    ft, fi = rec.spikes["filter_map"]
    k = len(edges) - 1
    fw = np.searchsorted(edges, ft, side="right") - 1
    ok = (fw >= 0) & (fw < k)
    fn = np.bincount(fw[ok], minlength=k).astype(np.float64)
    sx = np.bincount(fw[ok], weights=float(FILTER_STRIDE) * (fi[ok] % width), minlength=k)
    sy = np.bincount(fw[ok], weights=float(FILTER_STRIDE) * (fi[ok] // width), minlength=k)
    with np.errstate(invalid="ignore", divide="ignore"):
        return sx / fn, sy / fn, fn.astype(np.int64)


def wta_counts(rec: Recording) -> np.ndarray:
    """Spike count of each ``ds_wta`` neuron (ordered as ``WTA_DIRECTIONS``)."""
    return rec.per_neuron("ds_wta", len(WTA_DIRECTIONS))


def wta_counts_by_window(rec: Recording, edges: np.ndarray) -> np.ndarray:
    """``wta_counts`` of each window: windows x 8."""
    t, i = rec.spikes["ds_wta"]
    return _per_neuron_by_window(t, i, edges, len(WTA_DIRECTIONS))


def coarse_direction(rec: Recording, fallback_ds: bool = True) -> int | None:
    """Coarse direction (one of the 8, deg): the most active ``ds_wta`` neuron
    (ties: the first in ``WTA_DIRECTIONS`` order); when the WTA is silent and
    ``fallback_ds``, the most active DS population; None when all are silent."""
    if len(rec.indices("ds_wta")):
        return WTA_DIRECTIONS[int(np.argmax(wta_counts(rec)))]
    return winning_direction(rec) if fallback_ds else None


def coarse_directions(wta: np.ndarray, ds: np.ndarray | None = None) -> np.ndarray:
    """``coarse_direction`` of each window from ``wta_counts_by_window``'s counts, falling back on
    ``ds_counts_by_window``'s when ``ds`` is given (``fallback_ds``); -1 where all are silent."""
    fallback = winning_directions(ds) if ds is not None else -1
    return np.where(wta.max(axis=1) > 0, np.array(WTA_DIRECTIONS)[np.argmax(wta, axis=1)], fallback)


def fine_angle(rec: Recording) -> float | None:
    """Fine direction phi (deg, 0..360) from the angle readout (population vector)."""
    return readout_angle(rec)


def ds_sizes_for(rf_size: int, input_size: int = 128) -> dict[int, int]:
    """Neurons in each DS population of the network built with ``rf_size``."""
    from .builder import segment_geometry

    n, _ = segment_geometry(input_size // 2, rf_size)
    return {a: (n - abs(dy)) * (n - abs(dx)) for a, (dx, dy) in DIRECTIONS.items()}


def ds_mfr(rec: Recording, ds_sizes: dict[int, int], duration_ms: float | None = None) -> dict[int, float]:
    """Mean firing rate (spikes per neuron per second) of each DS population
    over the recording (or ``duration_ms``, default ``rec.n_steps * rec.dt``)."""
    dur = (rec.n_steps * rec.dt) if duration_ms is None else float(duration_ms)
    if dur <= 0:
        return {a: 0.0 for a in DIRECTIONS}
    counts = ds_counts(rec)
    return {a: counts[a] / ds_sizes[a] / (dur / 1000.0) for a in DIRECTIONS}


def winning_mfr(rec: Recording, ds_sizes: dict[int, int], duration_ms: float | None = None,
                direction: int | None = None) -> float:
    """MFR of the winning DS population (the one ``coarse_direction`` names,
    or ``direction``); 0.0 when the network is silent."""
    d = coarse_direction(rec) if direction is None else direction
    if d is None:
        return 0.0
    return ds_mfr(rec, ds_sizes, duration_ms)[d]


def winning_mfrs(wta: np.ndarray, ds: np.ndarray, ds_sizes: dict[int, int], w0: np.ndarray,
                 w1: np.ndarray) -> np.ndarray:
    """``winning_mfr`` of each window [w0, w1) (steps of 1 ms) from its ``wta`` and ``ds`` counts; 0.0 where
    the network is silent."""
    dec = coarse_directions(wta, ds)
    col = np.array([WTA_DIRECTIONS.index(int(d)) if d >= 0 else 0 for d in dec], np.int64)
    sizes = np.array([ds_sizes[a] for a in WTA_DIRECTIONS], np.float64)
    dur_s = np.maximum(w1 - w0, 1) / 1000.0
    m = ds[np.arange(len(ds)), col] / sizes[col] / dur_s if len(ds) else np.zeros(0)
    return np.where(dec >= 0, m, 0.0)


def window_steps(package_window, dt: float = 1.0) -> tuple[int, int] | None:
    """(start_step, stop_step) from a ``(t_start_us, t_end_us)`` pair or any
    object with ``t_start_us``/``t_end_us`` (a ``events.packaging.Package``)."""
    if package_window is None:
        return None
    if hasattr(package_window, "t_start_us"):
        a, b = package_window.t_start_us, package_window.t_end_us
    else:
        a, b = package_window
    dt_us = dt * 1000.0
    return int(np.floor(a / dt_us)), max(int(np.ceil(b / dt_us)), int(np.floor(a / dt_us)) + 1)


def decode_state(rec: Recording, package_window=None, speed_model=None, rf_size: int | None = None,
                 ds_sizes: dict[int, int] | None = None) -> DecodedState:
    """Decode (x, y, v, phi, coarse_dir) from the recording of one package.

    ``rec``: what ``program.step()`` returned for the package (all its steps
    are used unless ``package_window`` — ``(t_start_us, t_end_us)`` or a
    ``Package`` — narrows them). ``speed_model``: a ``pinball_model.speed.
    SpeedModel`` (or a path to its JSON); its ``rf_size`` fixes the DS
    population sizes unless ``rf_size``/``ds_sizes`` are given (default RF 3).
    The MFR is normalised by the length of the decoded window, as the
    calibration does.
    """
    if speed_model is not None and not hasattr(speed_model, "predict"):
        from .speed import SpeedModel

        speed_model = SpeedModel.load(speed_model)
    w = window_steps(package_window, rec.dt)
    r = _restrict(rec, w)
    if ds_sizes is None:
        rf = rf_size or (speed_model.rf_size if speed_model is not None else 3)
        ds_sizes = ds_sizes_for(rf)
    pos = ball_position(r)
    d = coarse_direction(r)
    mfr = winning_mfr(r, ds_sizes, direction=d) if d is not None else 0.0
    v = None
    if speed_model is not None and d is not None:
        v = float(speed_model.predict(mfr))
    x, y = pos if pos is not None else (None, None)
    end_ms = (r.start_step + r.n_steps) * r.dt
    return DecodedState(x, y, v, fine_angle(r), d, float(mfr), float(end_ms))
