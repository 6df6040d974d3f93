"""The line runs that direction accuracy and speed estimation share: their grid, and each cell's package
windows through a small on-disk cache, so that one simulation serves both experiments.

The cache lives in the project's result cache (``snn_graph.cache.cache_dir("characterisation")``); each entry
is keyed by every input and by the source fingerprint of the code that computes it, so a change to any of
it recomputes. ``SNN_PINBALL_CACHE`` moves it (a folder) or turns it off (``off``).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from pinball_model import DIRECTIONS
from snn_graph.atomic import atomic_path
from snn_graph.cache import cache_dir as cache_dir_of
from snn_graph.cache import source_fingerprint

from . import characterisation_paper as P
from .networks import networks
from .package_windows import simulate_windows

QUICK_PROFILE = {"step": 250.0, "top": 1000.0, "hold_s": 0.5, "cycles": 1}  # 0..1000..250, 4 s


def line_cells(quick: bool, backend: str) -> list[dict]:
    """One cell per (network, ΔT, RF, direction) over the speed profile (quick: 4 directions, RF 3/5, ΔT 16.7 ms,
    ``QUICK_PROFILE``; full: the paper's 8 x 5 x 3 over its 0-1000 px/s profile)."""
    if quick:
        dirs, rfs, dts, profile = [0, 45, 90, 135], [3, 5], [16.7], QUICK_PROFILE
    else:
        dirs, rfs, dts, profile = list(DIRECTIONS), list(P.RF_SIZES), list(P.DT_MS), None
    return [{"direction": d, "rf": rf, "dt_ms": dt, "profile": profile, "backend": backend or "torch", "seed": 0,
             "network": n} for n in networks(quick) for dt in dts for rf in rfs for d in dirs]


def line_windows(cell: dict) -> dict:
    """The package windows of a line cell (``simulate_windows`` with 100 ms MFR bins), through the cache."""
    traj = {"trajectory": "line", "direction_deg": float(cell["direction"]), "profile": cell.get("profile")}
    return line_windows_cached(traj, int(cell["rf"]), float(cell["dt_ms"]), cell.get("backend", "torch"),
                               float(cell.get("sigma", 30.0)), int(cell.get("n_evt", 500)), int(cell.get("seed", 0)),
                               network=cell.get("network", "paper"))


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
    """``simulate_windows`` through the on-disk cache (the module docstring)."""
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
    out = simulate_windows(traj, rf_size, dt_ms, backend, sigma_deg=sigma_deg, n_evt=n_evt, seed=seed,
                           mfr_bin_ms=mfr_bin_ms, network=network)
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
