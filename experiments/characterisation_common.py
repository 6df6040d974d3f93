"""Shared machinery of the characterisation experiments (and of the speed
calibration): minimal-sim recordings through display + camera, AECP
packaging, one network run per stream, and per-package decoding windows.

How ΔT enters (as in the paper, Section "Direction selectivity and speed
estimation"): the events are packaged with AECP, ``N_evt = 500`` and
``ΔT_max = ΔT`` (16.7 / 40 / 100 ms), positive events only; each package is
delivered to the network when it closes (``delivered(..., "release")``: all
its events stamped with the closing time, as the live loop sends it). The
decision window of package k is the network's activity from its release up
to the release of package k + 1, i.e. exactly what one ``program.step()``
per package returns in the closed loop. Direction, speed and angle are
decoded from that window's spikes; the ground truth is the simulator's
state over the package's own accumulation interval [t_start, t_end) (the
motion the package's events show).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from pinball_model import DIRECTIONS, ds_name
from pinball_model.decode import N_READOUT, WTA_DIRECTIONS, ds_sizes_for
from snn_graph.atomic import atomic_path
from snn_graph.cache import cache_dir as cache_dir_of
from snn_graph.cache import source_fingerprint

from .base import compiled

ROI = 128
FIELD = 256.0
SCALE = ROI / FIELD  # input px per simulator px (the camera ROI sees the 256 px field on 128 px)

_EVENTS: dict = {}


def program_for(rf_size: int, sigma_deg: float = 30.0, backend: str = "torch", network: str = "paper"):
    """Compiled sP network for (RF, sigma, backend, network), cached per process. ``network``: "paper"
    (the paper's parameters, pinball.yaml at RF 3) or "lowlatency" (``pinball_model.LOW_LATENCY``)."""
    from pinball_model import network_params

    network_params(network)  # a clear error for an unknown name
    return compiled(("rf", int(rf_size), float(sigma_deg), network), backend)  # "paper" keeps its old key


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


def _hist_by_window(steps: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Spikes per window [edges[k], edges[k+1])."""
    return np.diff(np.searchsorted(steps, edges, side="left"))


def _per_neuron_by_window(steps, idx, edges, n):
    w = np.searchsorted(edges, steps, side="right") - 1
    ok = (w >= 0) & (w < len(edges) - 1)
    out = np.zeros((len(edges) - 1, n), np.int64)
    np.add.at(out, (w[ok], idx[ok]), 1)
    return out


def window_counts(rec, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ds_wta spikes per unit, spikes per DS population) in each window [edges[k], edges[k+1]), both
    windows x 8 with columns ordered as ``WTA_DIRECTIONS``."""
    wta_t, wta_i = rec.spikes["ds_wta"]
    wta = _per_neuron_by_window(wta_t, wta_i, edges, len(WTA_DIRECTIONS))
    ds = (np.stack([_hist_by_window(rec.times(ds_name(a)), edges) for a in WTA_DIRECTIONS], axis=1)
          if len(edges) > 1 else np.zeros((0, len(WTA_DIRECTIONS)), np.int64))
    return wta, ds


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


def simulate_windows(traj: dict, rf_size: int, dt_ms: float, backend: str = "torch", sigma_deg: float = 30.0,
                     n_evt: int = 500, seed: int = 0, keep_raster: bool = False,
                     mfr_bin_ms: float | None = None, network: str = "paper", program=None,
                     refresh_hz: float | None = 60.0) -> dict:
    """Run one trajectory through the network and cut it into package windows.

    Returns numpy arrays, one entry per package (see the module docstring):
    ``w0``, ``w1`` (decision window, steps = ms), ``p0``, ``p1`` (package
    accumulation interval, ms), ``n_events``, ``wta`` (K x 8), ``ds`` (K x 8,
    ordered as ``WTA_DIRECTIONS``), ``readout`` (K x 36), ``filter_n``,
    ``filter_x``, ``filter_y`` (centroid, input px, nan when silent),
    ground truth over the package interval: ``speed`` (sim px/s, mean),
    ``speed_const`` (the speed did not change inside), ``gt_dir`` (deg of
    motion at the interval's middle), ``in_view`` (ball centre inside the
    field during the whole interval), ``gt_x``/``gt_y`` (ball centre at the
    interval's end, input px); ``ds_sizes``, ``counts`` (total spikes per
    population), ``duration_ms``; with ``mfr_bin_ms`` the 8 DS MFRs in
    fixed bins (``mfr_bins`` B x 8, ``bin_speed``); with ``keep_raster`` the
    angle-readout spikes (``raster_t``, ``raster_i``), the ground-truth
    direction every ms (``gt_dir_ms``) and the ball centre every ms
    (``gt_x_ms``, ``gt_y_ms``, input px). ``network`` names the network
    (``program_for``); ``program`` (a compiled RF-``rf_size`` network) overrides it.
    ``refresh_hz``: the display's refresh rate (None: the ideal, continuous display).
    """
    from events.packaging import AECP, delivered, package

    ev, gt, dur_s = record_events(traj, seed, refresh_hz)
    dur_us = int(round(dur_s * 1e6))
    pk = package(ev, AECP(int(n_evt), float(dt_ms)), 0, dur_us)
    pk = [p for p in pk if p.t_end_us <= dur_us]
    d = delivered(pk, "release")
    tail = 50
    n_steps = int(np.ceil(dur_s * 1000.0)) + tail
    prog = program if program is not None else program_for(rf_size, sigma_deg, backend, network)
    rec = prog.run(d, float(n_steps))

    rel = np.array([p.t_end_us // 1000 for p in pk], np.int64)  # release step of each package
    edges = np.concatenate([rel, [n_steps]])
    w0, w1 = edges[:-1], edges[1:]
    K = len(pk)
    out: dict = {"w0": w0, "w1": w1,
                 "p0": np.array([p.t_start_us / 1000.0 for p in pk]),
                 "p1": np.array([p.t_end_us / 1000.0 for p in pk]),
                 "n_events": np.array([len(p) for p in pk], np.int64)}
    out["wta"], out["ds"] = window_counts(rec, edges)
    ro_t, ro_i = rec.spikes["angle_readout"]
    out["readout"] = _per_neuron_by_window(ro_t, ro_i, edges, N_READOUT)
    ft, fi = rec.spikes["filter_map"]
    fw = np.searchsorted(edges, ft, side="right") - 1
    ok = (fw >= 0) & (fw < K)
    fn = np.bincount(fw[ok], minlength=K).astype(np.float64)
    sx = np.bincount(fw[ok], weights=2.0 * (fi[ok] % 64), minlength=K)
    sy = np.bincount(fw[ok], weights=2.0 * (fi[ok] // 64), minlength=K)
    with np.errstate(invalid="ignore", divide="ignore"):
        out["filter_x"], out["filter_y"] = sx / fn, sy / fn
    out["filter_n"] = fn.astype(np.int64)

    # ground truth over each package's accumulation interval (gt rows every 1 ms)
    tr = truth_over(gt, out["p0"], out["p1"])
    a, b = tr["a"], tr["b"]
    out["speed"], out["speed_const"], out["in_view"] = tr["speed"], tr["const"], tr["in_view"]
    sp = gt["speed"]
    # fixed ΔT bins (the paper counts spikes "over each ΔT window"; experiments.departures measures why
    # package windows, whose length the N_evt cap shortens at speed, make r fall with ΔT): DS and WTA counts per
    # bin, ground truth over the bin and the ΔT before it (the events that drove it)
    be = np.round(np.arange(0.0, dur_s * 1000.0 + 1e-9, float(dt_ms))).astype(np.int64)
    out["dtbin_w0"], out["dtbin_w1"] = be[:-1], be[1:]
    out["dtbin_wta"], out["dtbin_ds"] = window_counts(rec, be)
    tb = truth_over(gt, np.maximum(be[:-1] - float(dt_ms), 0), be[1:])
    out["dtbin_speed"], out["dtbin_const"], out["dtbin_in_view"] = tb["speed"], tb["const"], tb["in_view"]
    mid = np.minimum((a + b) // 2, len(gt) - 1)
    out["gt_dir"] = np.rad2deg(np.arctan2(-gt["vy"][mid], gt["vx"][mid])) % 360.0
    end = np.maximum(b - 1, 0)
    out["gt_x"] = gt["x"][end] * SCALE - 0.5  # ROI pixel j has its centre at j + 0.5
    out["gt_y"] = gt["y"][end] * SCALE - 0.5
    out["ds_sizes"] = ds_sizes_for(rf_size)
    out["counts"] = rec.counts()
    out["duration_ms"] = float(dur_s * 1000.0)
    out["n_steps"] = n_steps
    if mfr_bin_ms:
        be = np.arange(0, dur_s * 1000.0 + 1e-9, mfr_bin_ms).astype(np.int64)
        sizes = np.array([out["ds_sizes"][a_] for a_ in WTA_DIRECTIONS], np.float64)
        hist = np.stack([_hist_by_window(rec.times(ds_name(a_)), be) for a_ in WTA_DIRECTIONS], axis=1)
        out["mfr_bins"] = hist / sizes[None, :] / (mfr_bin_ms / 1000.0)
        mids = np.minimum(((be[:-1] + be[1:]) // 2).astype(np.int64), len(gt) - 1)
        out["bin_speed"] = sp[mids]
        out["bin_ms"] = float(mfr_bin_ms)
    if keep_raster:
        out["raster_t"], out["raster_i"] = ro_t, ro_i
        out["gt_dir_ms"] = np.rad2deg(np.arctan2(-gt["vy"], gt["vx"])) % 360.0
        out["gt_x_ms"], out["gt_y_ms"] = gt["x"] * SCALE - 0.5, gt["y"] * SCALE - 0.5
    out["recording"] = rec
    return out


def decoded_direction(wta: np.ndarray, ds: np.ndarray) -> np.ndarray:
    """Per window: direction (deg) of the most active ds_wta neuron; where the
    WTA is silent, of the most active DS population; -1 where all are silent."""
    dirs = np.array(WTA_DIRECTIONS)
    res = np.where(wta.max(axis=1) > 0, dirs[np.argmax(wta, axis=1)],
                   np.where(ds.max(axis=1) > 0, dirs[np.argmax(ds, axis=1)], -1))
    return res


def winner_mfr(wta: np.ndarray, ds: np.ndarray, ds_sizes: dict, w0: np.ndarray, w1: np.ndarray) -> np.ndarray:
    """Per window: MFR (spikes/neuron/s) of the winning DS population (0 when silent)."""
    dec = decoded_direction(wta, ds)
    col = np.array([WTA_DIRECTIONS.index(int(d)) if d >= 0 else 0 for d in dec], np.int64)
    sizes = np.array([ds_sizes[a] for a in WTA_DIRECTIONS], np.float64)
    dur_s = np.maximum(w1 - w0, 1) / 1000.0
    m = ds[np.arange(len(ds)), col] / sizes[col] / dur_s if len(ds) else np.zeros(0)
    return np.where(dec >= 0, m, 0.0)


def readout_angles(readout: np.ndarray) -> np.ndarray:
    """Population-vector angle (deg) per window, nan where the readout is silent."""
    phi = np.deg2rad(np.arange(N_READOUT) * 360.0 / N_READOUT)
    s, c = readout @ np.sin(phi), readout @ np.cos(phi)
    ang = np.rad2deg(np.arctan2(s, c)) % 360.0
    return np.where(readout.sum(axis=1) > 0, ang, np.nan)


def ang_diff(a, b):
    """Unsigned angular distance (deg), elementwise."""
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


def zscore(a: np.ndarray) -> np.ndarray:
    s = a.std()
    return (a - a.mean()) / s if s > 0 else a - a.mean()


def regression_metrics(x: np.ndarray, y: np.ndarray, normalise: bool = True) -> dict:
    """OLS of y on x; Pearson r, R², MAE, RMSE of the fit (in normalised units
    when ``normalise``: both z-scored first, as the paper's Table of speed
    estimation does — then RMSE = sqrt(1 - R²))."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    if len(x) < 3 or x.std() == 0 or y.std() == 0:
        return {"r": float("nan"), "r2": float("nan"), "mae": float("nan"), "rmse": float("nan"), "n": int(len(x)),
                "slope": float("nan"), "intercept": float("nan")}
    if normalise:
        x, y = zscore(x), zscore(y)
    slope, icpt = np.polyfit(x, y, 1)
    pred = slope * x + icpt
    res = y - pred
    r = float(np.corrcoef(x, y)[0, 1])
    return {"r": r, "r2": float(1.0 - (res ** 2).sum() / ((y - y.mean()) ** 2).sum()),
            "mae": float(np.abs(res).mean()), "rmse": float(np.sqrt((res ** 2).mean())), "n": int(len(x)),
            "slope": float(slope), "intercept": float(icpt)}


# ------------------------------------------------------------------ disk cache
def cache_dir() -> Path | None:
    """Where shared line simulations are kept between experiments (the same
    recording serves direction accuracy and speed estimation). Disabled with
    ``SNN_PINBALL_CACHE=off``."""
    d = os.environ.get("SNN_PINBALL_CACHE", "")
    if d.lower() in ("off", "0", "none", "no"):
        return None
    p = Path(d) if d else cache_dir_of("characterisation")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return p


_ARRAY_KEYS = ("w0", "w1", "p0", "p1", "n_events", "wta", "ds", "readout", "filter_n", "filter_x", "filter_y",
               "speed", "speed_const", "in_view", "gt_dir", "gt_x", "gt_y", "mfr_bins", "bin_speed", "dtbin_w0",
               "dtbin_w1", "dtbin_wta", "dtbin_ds", "dtbin_speed", "dtbin_const", "dtbin_in_view")


def line_windows_cached(traj: dict, rf_size: int, dt_ms: float, backend: str, sigma_deg: float = 30.0,
                        n_evt: int = 500, seed: int = 0, mfr_bin_ms: float = 100.0, network: str = "paper") -> dict:
    """``simulate_windows`` through a small on-disk cache keyed by every input and by the source fingerprint of
    the code that computes it (a change to any of it recomputes)."""
    parts = [source_fingerprint(), traj, rf_size, dt_ms, backend, sigma_deg, n_evt, seed, mfr_bin_ms]
    if network != "paper":  # the paper's network keeps its keys
        parts.append(network)
    key = json.dumps(parts, sort_keys=True)
    h = hashlib.sha1(key.encode()).hexdigest()[:20]
    d = cache_dir()
    f = d / f"{h}.npz" if d else None
    if f is not None and f.exists():
        try:
            with np.load(f, allow_pickle=False) as z:
                out = {k: z[k] for k in z.files if k != "meta"}
                meta = json.loads(str(z["meta"]))
            out.update(meta)
            out["ds_sizes"] = {int(k): v for k, v in out["ds_sizes"].items()}
            return out
        except Exception:  # a torn or stale file: recompute
            pass
    out = simulate_windows(traj, rf_size, dt_ms, backend, sigma_deg, n_evt, seed, mfr_bin_ms=mfr_bin_ms,
                           network=network)
    out.pop("recording", None)
    if f is not None:
        meta = {k: out[k] for k in ("ds_sizes", "counts", "duration_ms", "n_steps", "bin_ms") if k in out}
        try:
            with atomic_path(f) as tmp:
                np.savez_compressed(tmp, meta=json.dumps({**meta, "ds_sizes": {str(k): v for k, v in
                                                                                meta["ds_sizes"].items()}}),
                                    **{k: out[k] for k in _ARRAY_KEYS if k in out})
        except OSError:
            pass
    return out


def direction_names() -> dict[int, str]:
    """The paper's names of the 8 DS populations (Table of energy per population)."""
    return {0: "Rightward", 45: "Diagonal BL-TR", 90: "Upward", 135: "Diagonal BR-TL", 180: "Leftward",
            225: "Diagonal TR-BL", 270: "Downward", 315: "Diagonal TL-BR"}


__all__ = ["DIRECTIONS", "program_for", "record_events", "simulate_windows", "line_windows_cached",
           "decoded_direction", "winner_mfr", "readout_angles", "regression_metrics", "ang_diff", "SCALE"]
