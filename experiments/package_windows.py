"""One network run per recorded stream, cut into the decision windows the characterisation scores.

How ΔT enters (as in the paper, Section "Direction selectivity and speed
estimation"): the events are packaged with AECP, ``N_evt = 500`` and
``ΔT_max = ΔT`` (16.7 / 40 / 100 ms), positive events only; each package is
delivered to the network when it closes (``delivered(..., "release")``: all
its events stamped with the closing time, as the live loop sends it). The
decision window of package k is the network's activity from its release up
to the release of package k + 1, i.e. exactly what one ``program.step()``
per package returns in the closed loop. Direction, speed and angle are
decoded from that window's spikes (``pinball_model.decode``'s per-window
decoders); the ground truth is the simulator's state over the package's own
accumulation interval [t_start, t_end) (the motion the package's events show).

Stages, each usable alone: ``network_run`` (events -> packages -> recording),
``package_windows`` (one window per package), ``fixed_bins`` (windows of a fixed
length), ``mfr_bins`` and ``raster_and_truth``; ``simulate_windows`` chains
them for one trajectory.
"""

from __future__ import annotations

import numpy as np

from pinball_model.decode import (WTA_DIRECTIONS, ball_positions, ds_counts_by_window, ds_sizes_for,
                                  readout_counts_by_window, wta_counts_by_window)

from .base import compiled
from .recording import SCALE, record_events, truth_over

TAIL_STEPS = 50  # steps run after the stream ends, so the last package's window holds its answer


def program_for(rf_size: int, sigma_deg: float = 30.0, backend: str = "torch", network: str = "paper"):
    """Compiled sP network for (RF, sigma, backend, network), cached per process. ``network``: "paper"
    (the paper's parameters, pinball.yaml at RF 3) or "lowlatency" (``pinball_model.LOW_LATENCY``)."""
    from pinball_model import network_params

    network_params(network)  # a clear error for an unknown name
    return compiled(("rf", int(rf_size), float(sigma_deg), network), backend)  # "paper" keeps its old key


def network_run(events: np.ndarray, duration_s: float, program, dt_ms: float, n_evt: int = 500,
                timing: str = "release"):
    """``(recording, packages, n_steps)``: the events cut into AECP packages (``n_evt``, ``ΔT_max = dt_ms``;
    those closing after the stream's end dropped), delivered with ``timing`` into ``program``, run for the
    stream's length plus ``TAIL_STEPS``."""
    from events.packaging import AECP, delivered, package

    dur_us = int(round(duration_s * 1e6))
    pk = [p for p in package(events, AECP(int(n_evt), float(dt_ms)), 0, dur_us) if p.t_end_us <= dur_us]
    n_steps = int(np.ceil(duration_s * 1000.0)) + TAIL_STEPS
    return program.run(delivered(pk, timing), float(n_steps)), pk, n_steps


def release_edges(packages, n_steps: int) -> np.ndarray:
    """Window edges (steps): each package's release step, then the run's end."""
    return np.concatenate([np.array([p.t_end_us // 1000 for p in packages], np.int64), [n_steps]])


def package_windows(rec, packages, gt: np.ndarray, n_steps: int) -> dict:
    """One window per package (``simulate_windows``'s per-package keys): ``w0``, ``w1``, ``p0``, ``p1``,
    ``n_events``, the counts ``wta``, ``ds``, ``readout``, the filter-map centroid ``filter_x``, ``filter_y``
    (nan when silent) and ``filter_n``, and the truth over each package's interval."""
    edges = release_edges(packages, n_steps)
    out: dict = {"w0": edges[:-1], "w1": edges[1:],
                 "p0": np.array([p.t_start_us / 1000.0 for p in packages]),
                 "p1": np.array([p.t_end_us / 1000.0 for p in packages]),
                 "n_events": np.array([len(p) for p in packages], np.int64)}
    out["wta"], out["ds"] = wta_counts_by_window(rec, edges), ds_counts_by_window(rec, edges)
    out["readout"] = readout_counts_by_window(rec, edges)
    out["filter_x"], out["filter_y"], out["filter_n"] = ball_positions(rec, edges)
    tr = truth_over(gt, out["p0"], out["p1"])
    a, b = tr["a"], tr["b"]
    out["speed"], out["speed_const"], out["in_view"] = tr["speed"], tr["const"], tr["in_view"]
    mid = np.minimum((a + b) // 2, len(gt) - 1)
    out["gt_dir"] = np.rad2deg(np.arctan2(-gt["vy"][mid], gt["vx"][mid])) % 360.0
    end = np.maximum(b - 1, 0)
    out["gt_x"] = gt["x"][end] * SCALE - 0.5  # ROI pixel j has its centre at j + 0.5
    out["gt_y"] = gt["y"][end] * SCALE - 0.5
    return out


def fixed_bins(rec, gt: np.ndarray, duration_ms: float, bin_ms: float, lookback_ms: float) -> dict:
    """Windows of ``bin_ms`` from 0 over the run: ``w0``, ``w1``, the counts ``wta``, ``ds``, and the truth
    over [w0 - ``lookback_ms``, w1) (the packages that feed a bin were accumulated up to one ΔT before it):
    ``speed``, ``const``, ``in_view``."""
    edges = np.round(np.arange(0.0, duration_ms + 1e-9, float(bin_ms))).astype(np.int64)
    tr = truth_over(gt, np.maximum(edges[:-1] - float(lookback_ms), 0), edges[1:])
    return {"w0": edges[:-1], "w1": edges[1:], "wta": wta_counts_by_window(rec, edges),
            "ds": ds_counts_by_window(rec, edges), "speed": tr["speed"], "const": tr["const"],
            "in_view": tr["in_view"]}


def mfr_bins(rec, gt: np.ndarray, duration_ms: float, bin_ms: float, ds_sizes: dict) -> dict:
    """The 8 DS populations' MFR (spikes/neuron/s) in fixed ``bin_ms`` bins (``mfr_bins``, bins x 8 ordered as
    ``WTA_DIRECTIONS``) and the speed at each bin's middle (``bin_speed``)."""
    be = np.arange(0, duration_ms + 1e-9, bin_ms).astype(np.int64)
    sizes = np.array([ds_sizes[a] for a in WTA_DIRECTIONS], np.float64)
    mids = np.minimum(((be[:-1] + be[1:]) // 2).astype(np.int64), len(gt) - 1)
    return {"mfr_bins": ds_counts_by_window(rec, be) / sizes[None, :] / (bin_ms / 1000.0),
            "bin_speed": gt["speed"][mids], "bin_ms": float(bin_ms)}


def raster_and_truth(rec, gt: np.ndarray) -> dict:
    """The angle readout's spikes (``raster_t``, ``raster_i``), the true direction every ms (``gt_dir_ms``) and
    the ball centre every ms (``gt_x_ms``, ``gt_y_ms``, input px)."""
    ro_t, ro_i = rec.spikes["angle_readout"]
    return {"raster_t": ro_t, "raster_i": ro_i, "gt_dir_ms": np.rad2deg(np.arctan2(-gt["vy"], gt["vx"])) % 360.0,
            "gt_x_ms": gt["x"] * SCALE - 0.5, "gt_y_ms": gt["y"] * SCALE - 0.5}


def simulate_windows(traj: dict, rf_size: int, dt_ms: float, backend: str = "torch", *, sigma_deg: float = 30.0,
                     n_evt: int = 500, seed: int = 0, keep_raster: bool = False,
                     mfr_bin_ms: float | None = None, network: str = "paper", program=None,
                     refresh_hz: float | None = 60.0) -> dict:
    """Run one trajectory through the network and cut it into package windows.

    Returns numpy arrays, one entry per package (see the module docstring):
    ``package_windows``' keys (ground truth over the package interval: ``speed``
    (sim px/s, mean), ``speed_const``, ``gt_dir`` (deg of motion at the
    interval's middle), ``in_view``, ``gt_x``/``gt_y`` (ball centre at the
    interval's end, input px)); the same counts per fixed ΔT bin, ``dtbin_*``
    (``fixed_bins``, truth over the bin and the ΔT before it); ``ds_sizes``,
    ``counts`` (total spikes per population), ``duration_ms``, ``n_steps`` and
    the ``recording``; with ``mfr_bin_ms`` the 8 DS MFRs in fixed bins
    (``mfr_bins``); with ``keep_raster`` ``raster_and_truth``'s keys.
    ``network`` names the network (``program_for``); ``program`` (a compiled
    RF-``rf_size`` network) overrides it. ``refresh_hz``: the display's refresh
    rate (None: the ideal, continuous display).
    """
    ev, gt, dur_s = record_events(traj, seed, refresh_hz)
    prog = program if program is not None else program_for(rf_size, sigma_deg, backend, network)
    rec, pk, n_steps = network_run(ev, dur_s, prog, dt_ms, n_evt)
    out = package_windows(rec, pk, gt, n_steps)
    # fixed ΔT bins (the paper counts spikes "over each ΔT window"; experiments.departures measures why
    # package windows, whose length the N_evt cap shortens at speed, make r fall with ΔT)
    bins = fixed_bins(rec, gt, dur_s * 1000.0, dt_ms, dt_ms)
    out.update({f"dtbin_{k}": v for k, v in bins.items()})
    out["ds_sizes"] = ds_sizes_for(rf_size)
    out["counts"] = rec.counts()
    out["duration_ms"] = float(dur_s * 1000.0)
    out["n_steps"] = n_steps
    if mfr_bin_ms:
        out.update(mfr_bins(rec, gt, dur_s * 1000.0, mfr_bin_ms, out["ds_sizes"]))
    if keep_raster:
        out.update(raster_and_truth(rec, gt))
    out["recording"] = rec
    return out

