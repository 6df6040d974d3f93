"""Parameter search for the sP network: the WTA that keeps what the DS layer knows, and the low-latency
network (``pinball_model.LOW_LATENCY``, ``pinball_lowlatency.yaml``). ``snn-pinball tune`` runs it.

Two stages, each a declared grid (no randomness; a rerun gives the same table):

1. **Timing** (``TIMING_GRID``): the filter map's synaptic time constant and weight, the segment map's,
   the TDE facilitation tau (tau_syn_E) and trigger tau (tau_syn_E2) and trigger weight, the angle readout's
   membrane and synaptic time constants, inhibition and gain. Every candidate network
   runs circles at 500 and 1000 px/s (cw and ccw) through the 60 Hz display and the EVK4 camera, AECP
   (N_evt 500, ΔT 16.7 ms), and the Prophesee spinning dot fitted to 1000 px/s; scores per run
   (``experiments.metrics.angle_metrics``): ``lag_ms`` and ``lag_fine_ms`` (the lag minimising the
   mean angle error, in 5 ms and in 1 ms steps), ``mae_at_lag_deg`` and ``mae_deg`` (no lag correction). It
   also runs the 8 directions of a short line
   profile (``SCREEN_PROFILE``) and scores the DS populations' own argmax (the WTA is tuned afterwards on
   whatever the DS layer gives). Feasible: lag in 1 ms steps <= ``MAX_LAG_MS`` on every circle and on the
   dot, the DS argmax accuracy >= ``MIN_DS_ACCURACY``, at most ``MAX_SILENT`` % silent readout windows on
   any run, and (checked on the candidates that meet the rest) the right DS population winning in every case
   of the acceptance property (``acceptance``: 8 directions x 200/500/1000 px/s). Winner:
   the feasible candidate with the smallest mean zero-lag error (circles and dot); when none is feasible,
   the candidate that keeps the DS accuracy and the readout's response with the smallest worst lag, then
   the smallest zero-lag error (``_timing_key``).
2. **WTA** (``WTA_GRID``): wta_weight, wta_inhibition, the ds_wta units' tau_m, tau_syn_E and tau_syn_I. The WTA feeds nothing back, so the DS spikes of the 8 directions over the paper's
   0-1000 px/s profile (RF 3x3, ΔT 16.7 ms) are recorded once and only the WTA stage is re-simulated, with
   DESIGN.md's step rules, vectorised over all candidates (``simulate_wta``; checked spike for spike
   against the full network, tests/test_lowlatency.py). Constraint: the median onset (release -> first
   ds_wta spike after WTA silence, ``experiments.metrics.wta_onsets``, as ``run_network_cell`` measures it)
   within the paper's reaction time, ``MAX_WTA_ONSET_MS``; objective: the WTA's own accuracy (silent windows
   count as wrong, so a WTA that never fires, leaving the decision to the DS fallback, cannot win), ties by
   the smallest per-direction accuracy.

The winner is confirmed with the full pipeline (``run_direction_cell`` scoring) and the acceptance property
of tests/test_pinball.py (every direction wins in its own DS population at 200/500/1000 px/s).
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from pinball_model import DIRECTIONS, PAPER, PinballParams, build_pinball, ds_name
from pinball_model.decode import (WTA_DIRECTIONS, coarse_directions, ds_counts_by_window, readout_counts_by_window,
                                  winning_directions, wta_counts_by_window)
from snn_graph import FLUSH_THRESHOLD
from snn_graph.atomic import write_text
from snn_graph.cache import provenance

from .metrics import angle_metrics, direction_metrics, wta_onsets
from .package_windows import release_edges, simulate_windows

MAX_LAG_MS = 25
MIN_DS_ACCURACY = 90.0
MIN_WTA_ACCURACY = 90.0
#: the WTA must answer within the paper's reaction time (ΔT 16.7 ms + 5 ms of synaptic delays): the median
#: delay from a package's release to the first ds_wta spike after >= 50 ms of WTA silence
MAX_WTA_ONSET_MS = 21.7
SCREEN_PROFILE = {"step": 250.0, "top": 1000.0, "hold_s": 0.5, "cycles": 1}  # 0..1000..250, 4 s
CIRCLES = [(500.0, "cw"), (500.0, "ccw"), (1000.0, "cw"), (1000.0, "ccw")]
DOT_SPEEDS = (1000.0,)
DOT_PATH = Path(__file__).resolve().parents[2] / "shared" / "data" / "prophesee_gen3_spinning_dot_evt2.raw"

# Stage 1: every combination (keys are PinballParams fields, or "<field>.<param>" for a neuron's parameter).
# The third round (docs/tuning.md): the second round's winner for the segment and TDE timing, with the
# filter map's synaptic time constant and weight and the angle readout's membrane and synaptic time
# constants and gain searched.
TIMING_GRID: dict[str, list] = {
    "filter_map.tau_syn_E": [2.0, 5.0],
    "filter_weight": [1.5, 3.0, 4.5],
    "segment_map.tau_syn_E": [5.0],
    "segment_weight": [1.8],
    "tde.tau_syn_E": [20.0],
    "tde.tau_syn_E2": [5.0],
    "trigger_weight": [0.2],
    "readout.tau_m": [2.0, 5.0, 10.0],
    "readout.tau_syn_E": [1.0, 2.0],
    "readout.tau_syn_I": [2.0],
    "readout_inhibition": [0.3],
    "readout_gain": [300.0, 600.0, 1200.0, 2400.0, 4800.0],
}
#: the second round's grid, kept for the record (docs/tuning.md says what it and the first round found)
TIMING_GRID_ROUND2: dict[str, list] = {
    "segment_map.tau_syn_E": [5.0, 10.0],
    "segment_weight": [0.9, 1.8],
    "tde.tau_syn_E": [10.0, 20.0],
    "tde.tau_syn_E2": [2.0, 5.0],
    "trigger_weight": [0.2, 0.5],
    "readout.tau_syn_E": [2.0],
    "readout.tau_syn_I": [2.0],
    "readout_inhibition": [0.3],
    "readout_gain": [100.0, 300.0],
}
TIMING_GRID_QUICK: dict[str, list] = {"tde.tau_syn_E2": [5.0, 20.0]}
MAX_SILENT = 25.0  # % of a run's windows (each circle, the dot) with a silent angle readout

# Stage 2 (ds_wta): every combination.
WTA_GRID: dict[str, list] = {
    "wta_weight": [0.005, 0.01, 0.02, 0.05],
    "wta_inhibition": [0.2, 1.0, 5.0, 20.0],
    "wta.tau_m": [10.0, 200.0, 1000.0],
    "wta.tau_syn_E": [5.0, 20.0, 40.0],
    "wta.tau_syn_I": [1.0, 2.0, 20.0],
}
WTA_GRID_QUICK: dict[str, list] = {"wta_weight": [0.01, 0.05], "wta_inhibition": [0.05, 0.5]}


# ------------------------------------------------------------------ parameters
def apply(params: PinballParams, overrides: dict) -> PinballParams:
    """``params`` with ``{"field": value}`` or ``{"field.param": value}`` (a neuron model's parameter)."""
    flat, nested = {}, {}
    for k, v in overrides.items():
        if "." in k:
            f, q = k.split(".", 1)
            nested.setdefault(f, {})[q] = v
        else:
            flat[k] = v
    for f, qs in nested.items():
        flat[f] = replace(getattr(params, f), **qs)
    return replace(params, **flat)


def grid(spec: dict[str, list]) -> list[dict]:
    keys = list(spec)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(spec[k] for k in keys))]


def params_code(p: PinballParams, name: str = "LOW_LATENCY") -> str:
    """Python source of ``p`` as a change of the paper's parameters (for pinball_model/builder.py)."""
    parts = []
    for f, v in asdict(p).items():
        base = getattr(PAPER, f)
        cur = getattr(p, f)
        if cur == base:
            continue
        if hasattr(cur, "kind"):
            diff = {k: val for k, val in asdict(cur).items() if asdict(base).get(k) != val}
            parts.append(f"{f}=replace(PAPER.{f}, " + ", ".join(f"{k}={val!r}" for k, val in diff.items()) + ")")
        else:
            parts.append(f"{f}={cur!r}")
    return f"{name} = replace(PAPER, " + ", ".join(parts) + ")"


def _compile(params: PinballParams, backend: str = "torch"):
    from backends import compile

    return compile(build_pinball(params), backend)


# ------------------------------------------------------------------ stage 1: timing
def dot_windows(program, speed_px_s: float, dt_ms: float = 16.7, n_evt: int = 500, path=DOT_PATH) -> dict:
    """The fitted spinning dot through AECP into ``program``: per-package windows as ``simulate_windows``'s,
    with the true direction of motion from the dot's own fitted circle (``blob_trajectory`` on the fitted
    events: centre, and the dot's angle around it over time; motion is tangent, in the sense of rotation)."""
    from events.files import blob_trajectory, spinning_dot_input
    from events.packaging import AECP, delivered, package

    key = (str(path), float(speed_px_s))
    if key not in _DOT:
        fitted = spinning_dot_input(path, speed_px_s=speed_px_s)
        _DOT[key] = (fitted, blob_trajectory(fitted.events))
    fitted, tr = _DOT[key]
    ev = fitted.events
    dur_us = int(round(fitted.duration_ms * 1000.0))
    pk = [p for p in package(ev, AECP(int(n_evt), float(dt_ms)), 0, dur_us) if p.t_end_us <= dur_us]
    n_steps = int(fitted.duration_ms) + 50
    rec = program.run(delivered(pk, "release"), float(n_steps))
    edges = release_edges(pk, n_steps)
    cx, cy = tr.centre
    theta = np.unwrap(np.arctan2(-(tr.path_xy[:, 1] - cy), tr.path_xy[:, 0] - cx))  # y up
    t_ms = np.arange(n_steps, dtype=np.float64)
    th = np.interp(t_ms, tr.times_us / 1000.0, theta)
    gt_ms = (np.rad2deg(th) + 90.0 * np.sign(tr.omega_rad_s)) % 360.0
    p0 = np.array([p.t_start_us / 1000.0 for p in pk])
    p1 = np.array([p.t_end_us / 1000.0 for p in pk])
    mid = np.clip(((p0 + p1) / 2).astype(np.int64), 0, n_steps - 1)
    return {"w0": edges[:-1], "w1": edges[1:], "p0": p0, "p1": p1, "gt_dir": gt_ms[mid], "gt_dir_ms": gt_ms,
            "readout": readout_counts_by_window(rec, edges), "wta": wta_counts_by_window(rec, edges),
            "ds": ds_counts_by_window(rec, edges)}


_DOT: dict = {}


def _angle_row(w) -> dict:
    m = angle_metrics(w)
    return {k: m[k] for k in ("lag_ms", "lag_fine_ms", "mae_at_lag_deg", "mae_deg", "silent")}


def evaluate_timing(params: PinballParams, circle_s: float = 1.5, screen: bool = True, dot: bool = True,
                    backend: str = "torch") -> dict:
    """Stage-1 scores of one parameter set (see the module docstring)."""
    prog = _compile(params, backend)
    row: dict = {}
    runs = []  # the angle runs scored: every circle, and the dot where its recording is present
    for speed, rot in CIRCLES:
        traj = {"trajectory": "circle", "rotation": rot, "speed": speed, "duration_s": circle_s}
        w = simulate_windows(traj, params.rf_size, 16.7, backend, keep_raster=True, program=prog)
        runs.append(f"circle{speed:g}{rot}")
        row.update({f"{runs[-1]}_{k}": v for k, v in _angle_row(w).items()})
    if dot and DOT_PATH.exists():
        for speed in DOT_SPEEDS:
            runs.append(f"dot{speed:g}")
            row.update({f"{runs[-1]}_{k}": v for k, v in _angle_row(dot_windows(prog, speed)).items()})
    if screen:
        accs = []
        for d in DIRECTIONS:
            traj = {"trajectory": "line", "direction_deg": float(d), "profile": SCREEN_PROFILE}
            w = simulate_windows(traj, params.rf_size, 16.7, backend, program=prog)
            accs.append(direction_metrics(w, d)["accuracy_ds"])
        row["screen_ds_accuracy"] = round(float(np.mean(accs)), 2)
        row["screen_ds_accuracy_min"] = round(float(np.min(accs)), 2)
    lags = [row[f"{k}_lag_fine_ms"] for k in runs]  # the lag in 1 ms steps, on every circle and the dot
    zero = [row[f"{k}_mae_deg"] for k in runs]
    row["max_lag_ms"] = max(lags)
    row["max_silent"] = max(row[f"{k}_silent"] for k in runs)
    row["mean_lag_ms"] = round(float(np.mean(lags)), 1)
    row["mean_mae0_deg"] = round(float(np.mean([z for z in zero if z is not None])), 2)
    row["feasible"] = bool(row["max_lag_ms"] <= MAX_LAG_MS and row["max_silent"] <= MAX_SILENT
                           and (not screen or row["screen_ds_accuracy"] >= MIN_DS_ACCURACY))
    return row


def _timing_key(r):
    """Feasible first; then candidates that keep the DS accuracy and a responsive readout (the lag bound is the
    one constraint given up when none meets all), by their worst lag (1 ms steps, circles and the dot); then
    the zero-lag error."""
    works = r["max_silent"] <= MAX_SILENT and r.get("screen_ds_accuracy", 100.0) >= MIN_DS_ACCURACY
    return (not r["feasible"], not works, r["max_lag_ms"], r["mean_mae0_deg"], r["mean_lag_ms"])


# ------------------------------------------------------------------ stage 2: WTA
def record_ds(params: PinballParams, directions=None, profile=None, dt_ms: float = 16.7, backend: str = "torch",
              program=None) -> list[dict]:
    """Per direction: the line run's windows (``simulate_windows``) plus ``ds_steps`` (steps x 8: DS spikes
    per step, ordered as ``WTA_DIRECTIONS``) for re-simulating the WTA alone."""
    prog = program or _compile(params, backend)
    out = []
    for d in (DIRECTIONS if directions is None else directions):
        traj = {"trajectory": "line", "direction_deg": float(d), "profile": profile}
        w = simulate_windows(traj, params.rf_size, dt_ms, backend, program=prog)
        rec = w.pop("recording")
        steps = np.zeros((int(w["n_steps"]), len(WTA_DIRECTIONS)), np.int32)
        for k, a in enumerate(WTA_DIRECTIONS):
            np.add.at(steps[:, k], rec.times(ds_name(a)).astype(np.int64), 1)
        w["ds_steps"] = steps
        w["direction"] = int(d)
        out.append(w)
    return out


def simulate_wta(traces: list[dict], cands: list[dict], base: PinballParams = PAPER, spike_steps: bool = False):
    """Window spike counts of the ds_wta units for every candidate (``{"wta_weight", "wta_inhibition",
    "wta.tau_m", ...}`` overrides of ``base``) on every trace of ``record_ds``: an array of objects
    [candidate][trace] -> (windows x 8). DESIGN.md's step rules for a LIF population of 8 units fed by
    PopulationToOne (the DS spike count per step times wta_weight) and LateralInhibition (the other units'
    spikes times wta_inhibition), vectorised over candidates x traces. With ``spike_steps`` also the steps
    at which any ds_wta unit spiked, [candidate][trace] -> sorted int64 array (for ``wta_onsets``)."""
    ps = [apply(base, c) for c in cands]
    C, D, U = len(ps), len(traces), len(WTA_DIRECTIONS)
    T = max(int(t["ds_steps"].shape[0]) for t in traces)
    X = np.zeros((D, T, U))
    for j, t in enumerate(traces):
        X[j, :len(t["ds_steps"])] = t["ds_steps"]
    consts = [p.wta.constants(1.0) for p in ps]

    def col(f):
        return np.array([f(c) for c in consts], np.float64)[:, None, None]

    init_e, init_i = col(lambda c: c.init["excitatory"]), col(lambda c: c.init["inhibitory"])
    dec_e, dec_i = col(lambda c: c.decay["excitatory"]), col(lambda c: c.decay["inhibitory"])
    exp_tc, R = col(lambda c: c.exp_tc), col(lambda c: c.R)
    v_rest, v_reset, v_thr = col(lambda c: c.v_rest), col(lambda c: c.v_reset), col(lambda c: c.v_thresh)
    i_off = col(lambda c: c.i_offset)
    t_ref = np.array([c.T_refract for c in consts], np.int64)[:, None, None]
    w_e = np.array([p.wta_weight for p in ps])[:, None, None]
    w_i = np.array([p.wta_inhibition for p in ps])[:, None, None]
    d_e = np.array([int(round(p.delay_wta)) for p in ps], np.int64)
    d_i = np.array([int(round(p.delay_wta_inhibition)) for p in ps], np.int64)[:, None, None]
    H = int(d_i.max()) + 1
    hist = np.zeros((H, C, D, U), bool)
    v = np.broadcast_to(col(lambda c: c.v_init), (C, D, U)).copy()
    ref = np.zeros((C, D, U), np.int64)
    Ie = np.zeros((C, D, U))
    Ii = np.zeros((C, D, U))
    csum = np.zeros((C, D, U), np.int64)
    # window edges per trace: snapshot the running count before the step of each edge
    snaps = [np.zeros((len(t["w0"]) + 1, C, U), np.int64) for t in traces]
    edge_at: dict[int, list] = {}
    for j, t in enumerate(traces):
        for k, e in enumerate(np.concatenate([t["w0"], [t["w1"][-1]]]) if len(t["w0"]) else []):
            edge_at.setdefault(int(e), []).append((j, k))
    cand_idx = np.arange(C)
    fired: list = []
    same_delay = bool((d_e == d_e[0]).all())
    for step in range(T + 1):
        for j, k in edge_at.get(step, ()):
            snaps[j][k] = csum[:, j, :]
        if step == T:
            break
        # 1. arriving weights
        if same_delay:
            s = step - int(d_e[0])
            exc = X[:, s, :][None] if s >= 0 else np.zeros((1, D, U))
        else:
            s = step - d_e
            exc = np.where((s >= 0)[:, None, None], X[:, np.maximum(s, 0), :].transpose(1, 0, 2), 0.0)
        Ie += exc * w_e * init_e
        past = hist[(step - d_i[:, 0, 0]) % H, cand_idx]  # C x D x U: spikes of step - delay
        Ii += (past.sum(axis=2, keepdims=True) - past) * w_i * init_i
        # 2. membrane, threshold, reset
        alpha = (Ie - Ii + i_off) * R + v_rest
        active = ref <= 0
        v = np.where(active, alpha - exp_tc * (alpha - v), v)
        ref = np.where(active, ref, ref - 1)
        spk = v >= v_thr
        v = np.where(spk, v_reset, v)
        ref = np.where(spk, t_ref, ref)
        hist[step % H] = spk
        csum += spk
        if spike_steps:
            ci, ji = np.nonzero(spk.any(axis=2))
            if len(ci):
                fired.append((step, ci, ji))
        # 3. decay and flush
        Ie *= dec_e
        Ie[np.abs(Ie) < FLUSH_THRESHOLD] = 0.0
        Ii *= dec_i
        Ii[np.abs(Ii) < FLUSH_THRESHOLD] = 0.0
    out = np.empty((C, D), object)
    for j in range(D):
        counts = np.diff(snaps[j], axis=0)  # windows x C x U
        for c in range(C):
            out[c, j] = counts[:, c, :]
    if not spike_steps:
        return out
    steps = np.concatenate([np.full(len(ci), st, np.int64) for st, ci, _ in fired]) if fired else np.zeros(0, int)
    cc = np.concatenate([ci for _, ci, _ in fired]) if fired else np.zeros(0, int)
    jj = np.concatenate([ji for _, _, ji in fired]) if fired else np.zeros(0, int)
    order = np.lexsort((steps, jj, cc))
    steps, key = steps[order], cc[order] * D + jj[order]
    bounds = np.searchsorted(key, np.arange(C * D + 1))
    times = np.empty((C, D), object)
    for c in range(C):
        for j in range(D):
            times[c, j] = steps[bounds[c * D + j]:bounds[c * D + j + 1]]
    return out, times


def wta_scores(traces: list[dict], wta_counts, wta_steps=None) -> dict:
    """Per candidate row of ``simulate_wta``: the WTA's own accuracy (silent = wrong), run_direction_cell's
    accuracy (DS fallback where silent), the agreement with the DS argmax, the smallest per-direction
    accuracy and the silent share, all in % of the scored windows, mean over directions; with ``wta_steps``
    (``simulate_wta(..., spike_steps=True)``) the median onset delay over all traces (``wta_onsets``)."""
    own, full, agree, silent = [], [], [], []
    for t, wta in zip(traces, wta_counts):
        scored = t["in_view"] & (t["speed"] > 0) & (t["w1"] > t["w0"])
        fired = wta.max(axis=1) > 0
        dec_own, ds_dec, dec_full = coarse_directions(wta), winning_directions(t["ds"]), coarse_directions(wta, t["ds"])
        n = max(int(scored.sum()), 1)
        own.append(100.0 * (dec_own[scored] == t["direction"]).sum() / n)
        full.append(100.0 * (dec_full[scored] == t["direction"]).sum() / n)
        agree.append(100.0 * (dec_own[scored] == ds_dec[scored]).sum() / n)
        silent.append(100.0 * (~fired[scored]).sum() / n)
    res = {"wta_accuracy": round(float(np.mean(own)), 2), "accuracy": round(float(np.mean(full)), 2),
           "min_direction_accuracy": round(float(np.min(full)), 2),
           "agreement_with_ds": round(float(np.mean(agree)), 2), "silent": round(float(np.mean(silent)), 2)}
    if wta_steps is not None:
        ons = [d for t, st in zip(traces, wta_steps) for d in wta_onsets(t, st)]
        res["onset_ms"] = float(np.median(ons)) if ons else float("inf")
        res["n_onsets"] = len(ons)
    return res


def search_wta(traces: list[dict], spec: dict[str, list], base: PinballParams, chunk: int = 240,
               progress=None) -> list[dict]:
    """Every candidate of ``spec``'s grid on ``traces``; rows sorted best first."""
    cands = grid(spec)
    rows = []
    for i in range(0, len(cands), chunk):
        part = cands[i:i + chunk]
        counts, steps = simulate_wta(traces, part, base, spike_steps=True)
        for c, cnt, st in zip(part, counts, steps):
            rows.append({**c, **wta_scores(traces, cnt, st)})
        if progress is not None:
            progress.update(len(part))
    for r in rows:
        r["onset_ok"] = bool(r["onset_ms"] <= MAX_WTA_ONSET_MS)
    rows.sort(key=lambda r: (not r["onset_ok"], -r["wta_accuracy"], -r["min_direction_accuracy"],
                             -r["agreement_with_ds"]))
    return rows


# ------------------------------------------------------------------ confirmation
def full_direction_accuracy(params: PinballParams, backend: str = "torch", program=None) -> dict:
    """run_direction_cell's scoring of the full pipeline over the 8 directions x the paper's profile
    (RF 3x3, ΔT 16.7 ms): mean and per-direction accuracy, DS argmax accuracy."""
    prog = program or _compile(params, backend)
    per = {}
    for d in DIRECTIONS:
        traj = {"trajectory": "line", "direction_deg": float(d), "profile": None}
        w = simulate_windows(traj, params.rf_size, 16.7, backend, program=prog)
        m = direction_metrics(w, d)
        per[d] = {"accuracy": m["accuracy"], "accuracy_ds": m["accuracy_ds"], "silent": m["silent"]}
    return {"accuracy": round(float(np.mean([v["accuracy"] for v in per.values()])), 2),
            "accuracy_ds": round(float(np.mean([v["accuracy_ds"] for v in per.values()])), 2),
            "per_direction": per}


def acceptance(params: PinballParams, backend: str = "torch", speeds=(200, 500, 1000)) -> dict:
    """tests/test_pinball.py's acceptance property on ``params``: for each direction and speed, a disc of
    radius 15 px crossing the input; the winning DS population must be the true direction and every
    readout peak and the readout vector within 20 deg. Returns {"passed": n, "total": n, "failures": [...]}."""
    from events.synthetic import moving_disc
    from pinball_model.decode import angle_error, ds_counts, readout_angle, readout_peaks, winning_direction

    prog = _compile(params, backend)
    fails, n = [], 0
    for speed in speeds:
        for angle in DIRECTIONS:
            ev, dur = moving_disc(angle, speed, radius=15.0)
            rec = prog.run(ev, dur)
            n += 1
            peaks = readout_peaks(rec)
            est = readout_angle(rec)
            ok = (winning_direction(rec) == angle and bool(peaks) and max(angle_error(p, angle) for p in peaks)
                  <= 20 and est is not None and angle_error(est, angle) <= 20)
            if not ok:
                fails.append({"speed": speed, "direction": angle, "winner": winning_direction(rec),
                              "counts": ds_counts(rec)})
    return {"passed": n - len(fails), "total": n, "failures": fails}


def ds_wins(acc: dict) -> dict:
    """Of an ``acceptance`` result: the cases whose winning DS population is the true direction
    (``ds_wins`` of ``ds_cases``) and the cases that pass the whole property (``acceptance_passed``)."""
    wrong = sum(1 for f in acc["failures"] if f["winner"] != f["direction"])
    return {"ds_wins": acc["total"] - wrong, "ds_cases": acc["total"], "acceptance_passed": acc["passed"]}


# ------------------------------------------------------------------ the whole search
def run_search(out_dir: Path, quick: bool = False, base: PinballParams = PAPER, stages=("timing", "wta"),
               progress: bool = True, log=print) -> dict:
    """Stage 1, stage 2 on the stage-1 winner, then the confirmation; writes ``timing.csv``, ``wta.csv``
    and ``result.json`` in ``out_dir`` (atomically) and returns the result."""
    from tqdm import tqdm

    from .base import write_table

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result: dict = {"quick": quick, "base": asdict(base)}
    best = base
    if "timing" in stages:
        spec = TIMING_GRID_QUICK if quick else TIMING_GRID
        cands = grid(spec)
        rows = []
        bar = tqdm(total=len(cands), desc="timing grid", disable=not progress)
        for c in cands:
            row = {**c, **evaluate_timing(apply(base, c), circle_s=1.0 if quick else 1.5, screen=not quick,
                                          dot=True)}
            rows.append(row)
            bar.update(1)
        bar.close()
        if not quick:
            for row in rows:  # the acceptance property's first half, on the candidates feasible so far
                if row["feasible"]:
                    row.update(ds_wins(acceptance(apply(base, {k: row[k] for k in spec}))))
                    row["feasible"] = row["ds_wins"] == row["ds_cases"]
        rows.sort(key=_timing_key)
        write_table(rows, out_dir / "timing")
        result["timing_grid"] = spec
        result["timing_winner"] = rows[0]
        best = apply(base, {k: rows[0][k] for k in spec})
        log(f"timing winner: {json.dumps({k: rows[0][k] for k in spec})} lag max {rows[0]['max_lag_ms']} ms, "
            f"zero-lag error {rows[0]['mean_mae0_deg']} deg, feasible {rows[0]['feasible']}")
    if "wta" in stages:
        spec = WTA_GRID_QUICK if quick else WTA_GRID
        profile = SCREEN_PROFILE if quick else None
        dirs = [45, 90] if quick else None
        traces = record_ds(best, dirs, profile)
        bar = tqdm(total=len(grid(spec)), desc="wta grid", disable=not progress)
        rows = search_wta(traces, spec, best, chunk=240, progress=bar)
        bar.close()
        write_table(rows, out_dir / "wta")
        result["wta_grid"] = spec
        result["wta_winner"] = rows[0]
        best = apply(best, {k: rows[0][k] for k in spec})
        log(f"wta winner: {json.dumps({k: rows[0][k] for k in spec})} wta accuracy {rows[0]['wta_accuracy']} %, "
            f"onset {rows[0]['onset_ms']} ms (limit {MAX_WTA_ONSET_MS})")
    result["params"] = asdict(best)
    result["params_code"] = params_code(best)
    if not quick:
        result["confirmed"] = full_direction_accuracy(best)
        result["acceptance"] = acceptance(best)
        log(f"full pipeline: ds_wta accuracy {result['confirmed']['accuracy']} % (DS argmax "
            f"{result['confirmed']['accuracy_ds']} %), acceptance {result['acceptance']['passed']}/"
            f"{result['acceptance']['total']}")
    write_text(out_dir / "result.json", json.dumps({**result, "written_by": provenance()}, indent=1, default=str) + "\n")
    result["best"] = best
    return result


def lowlatency_yaml(params: PinballParams) -> str:
    """pinball_lowlatency.yaml's text: a header, then ``snn_graph.dumps`` of the built network."""
    from snn_graph import dumps

    head = [
        "# The low-latency sP network: the architecture and neuron counts of pinball.yaml (24,620 neurons),",
        "# with timing and WTA parameters chosen by `snn-pinball tune` (experiments/tune.py; docs/tuning.md).",
        "# Generated by `snn-pinball tune --write-yaml` from pinball_model.builder.LOW_LATENCY; a test holds",
        "# them equal. Do not edit by hand: change the preset and regenerate.",
        "#",
    ]
    p = params
    for name, tau in (("trigger", p.tde.tau_syn_E2),):
        peak = p.trigger_weight * (tau * (1 - math.exp(-1.0 / tau)))
        lat = 33 * 2.0 ** -15
        head.append(f"# TDE timing (trigger tau {tau:g} ms, one trigger spike of weight {p.trigger_weight:g} -> peak "
                    f"{peak:.3f} nA): reuse {tau * math.log(peak / lat):.0f} ms, deaf "
                    f"{tau * math.log(lat / 2.0 ** -15):.0f} ms.")
    return "\n".join(head) + "\n" + dumps(build_pinball(params))


__all__ = ["CIRCLES", "MAX_LAG_MS", "TIMING_GRID", "WTA_GRID", "acceptance", "apply", "dot_windows",
           "evaluate_timing", "full_direction_accuracy", "grid", "lowlatency_yaml", "params_code", "record_ds",
           "run_search", "search_wta", "simulate_wta", "wta_scores"]
