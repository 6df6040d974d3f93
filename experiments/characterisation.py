"""System characterisation of the sP network (paper, Section "sP system
characterisation" and "System efficiency"), as experiments of
:mod:`experiments.base`:

- ``direction_accuracy``: 8 directions x RF 3/5/7/9/11 x ΔT 16.7/40/100 ms
  over the 0-1000 px/s profile; per package window, the winning ``ds_wta``
  neuron against the true direction (Table tab:ref-size-delta-t).
- ``speed_estimation``: Pearson r, R², MAE, RMSE of normalised MFR vs
  normalised speed (Table tab:mfr_speed_results), MFR-over-time (Figure
  fig:mfr_all) and std-vs-speed (Figure fig:std_all).
- ``angle_readout``: circular trajectories (cw, ccw) at 1000 px/s, sigma
  10/30/50/150, RF 3x3/5x5: angle-readout rasters (Figure fig:circular)
  and angle errors.
- ``network_tables``: neuron counts, synaptic delays and latency, spikes,
  synaptic events, energy at 8 nJ per event and dynamic power.

How ΔT enters, and the decision windows: see
:mod:`experiments.characterisation_common` (AECP with N_evt = 500 and
ΔT_max = ΔT; one decision window per package, from its release to the
next). Cells run the given backend (``cell["backend"]``, default torch).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pinball_model import DIRECTIONS, NETWORKS, build_pinball, ds_name, network_params
from pinball_model.decode import WTA_DIRECTIONS
from snn_graph.atomic import savefig

from . import characterisation_paper as P
from .base import Experiment, register, write_table
from .characterisation_common import (SCALE, ang_diff, decoded_direction, direction_names, line_windows_cached,
                                      readout_angles, regression_metrics, simulate_windows, winner_mfr, zscore)

DIRS = list(DIRECTIONS)
NETWORK_NAMES = tuple(NETWORKS)
QUICK_PROFILE = {"step": 250.0, "top": 1000.0, "hold_s": 0.5, "cycles": 1}  # 0..1000..250, 4 s
TRANSIENT_MS = 100.0  # angle readout: windows before this are the network filling up


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _f(x, nd=3):
    return None if x is None or (isinstance(x, float) and not np.isfinite(x)) else round(float(x), nd)


def _line_cells(quick: bool, backend: str) -> list[dict]:
    if quick:
        dirs, rfs, dts, profile = [0, 45, 90, 135], [3, 5], [16.7], QUICK_PROFILE
    else:
        dirs, rfs, dts, profile = DIRS, list(P.RF_SIZES), list(P.DT_MS), None
    return [{"direction": d, "rf": rf, "dt_ms": dt, "profile": profile, "backend": backend or "torch", "seed": 0,
             "network": n} for n in _networks(quick) for dt in dts for rf in rfs for d in dirs]


def _networks(quick: bool) -> tuple[str, ...]:
    """The networks every characterisation runs on: both in the full grid, the paper's in the quick one."""
    return ("paper",) if quick else NETWORK_NAMES


def per_network(report):
    """A report over rows of several networks: the paper network's section as ``report`` writes it into
    ``out_dir``, then each other network's, written into ``out_dir/<network>`` under its own heading."""
    import re

    def wrapped(rows: list[dict], out_dir: Path) -> str:
        by: dict[str, list] = {}
        for r in rows:
            by.setdefault(r.get("network", "paper"), []).append(r)
        parts = []
        for n in sorted(by, key=lambda k: (NETWORK_NAMES.index(k) if k in NETWORK_NAMES else 9, k)):
            if n == "paper":
                parts.append(report(by[n], Path(out_dir)))
                continue
            md = report(by[n], Path(out_dir) / n)
            md = re.sub(r"(!?\[[^\]]*\])\((?![a-z]+://|/|#)([^)\s]+)\)", rf"\1({n}/\2)", md)
            md = "\n".join("#" + line if line.startswith("#") else line for line in md.splitlines())
            parts.append(f"#### The same on the {n} network (`pinball_model/pinball_{n}.yaml`)\n\n{md}")
        return "\n\n".join(parts)

    wrapped.__name__ = getattr(report, "__name__", "report")
    return wrapped


def _line(cell: dict) -> dict:
    traj = {"trajectory": "line", "direction_deg": float(cell["direction"]), "profile": cell.get("profile")}
    return line_windows_cached(traj, int(cell["rf"]), float(cell["dt_ms"]), cell.get("backend", "torch"),
                               float(cell.get("sigma", 30.0)), int(cell.get("n_evt", 500)), int(cell.get("seed", 0)),
                               network=cell.get("network", "paper"))


# ====================================================================== direction accuracy
def run_direction_cell(cell: dict) -> dict:
    """Per package window: winning ds_wta neuron (DS argmax where the WTA is
    silent) vs the true direction. Scored windows: ball centre inside the
    field and speed > 0 during the package; silent windows count as wrong.

    Keys: accuracy (%), accuracy_decided (% of non-silent windows),
    accuracy_ds (% by DS-population argmax alone), silent (%), n_windows,
    n_scored, per_speed {speed (nearest 100 px/s): [n, correct]}, confusion {decoded: n},
    position_error_px (median |filter-map centroid - ball centre|, input
    px), window_ms (mean decision window), events_per_package."""
    w = _line(cell)
    d = int(cell["direction"])
    return {"direction": d, "rf": int(cell["rf"]), "dt_ms": float(cell["dt_ms"]),
            **({"network": cell["network"]} if "network" in cell else {}), **direction_metrics(w, d)}


def direction_metrics(w: dict, d: int) -> dict:
    """``run_direction_cell``'s scores of one line run's windows ``w`` (true direction ``d``)."""
    dec = decoded_direction(w["wta"], w["ds"])
    ds_only = np.where(w["ds"].max(axis=1) > 0, np.array(WTA_DIRECTIONS)[np.argmax(w["ds"], axis=1)], -1)
    scored = w["in_view"] & (w["speed"] > 0) & (w["w1"] > w["w0"])
    n = int(scored.sum())
    ok = dec[scored] == d
    decided = dec[scored] >= 0
    per_speed = {}
    sp = np.round(w["speed"][scored] / 100.0) * 100.0  # nearest 100 px/s (the profile's steps)
    for s in np.unique(sp):
        sel = sp == s
        per_speed[f"{s:g}"] = [int(sel.sum()), int(ok[sel].sum())]
    conf = {str(int(k)): int((dec[scored] == k).sum()) for k in [-1] + WTA_DIRECTIONS}
    fx, fy = w["filter_x"], w["filter_y"]
    pos_ok = np.isfinite(fx) & w["in_view"]
    perr = np.hypot(fx[pos_ok] - w["gt_x"][pos_ok], fy[pos_ok] - w["gt_y"][pos_ok])
    return {"accuracy": _f(100.0 * ok.mean() if n else float("nan"), 2),
            "accuracy_decided": _f(100.0 * ok[decided].mean() if decided.any() else float("nan"), 2),
            "accuracy_ds": _f(100.0 * (ds_only[scored] == d).mean() if n else float("nan"), 2),
            "silent": _f(100.0 * (1.0 - decided.mean()) if n else float("nan"), 2),
            "n_windows": int(len(dec)), "n_scored": n, "per_speed": per_speed, "confusion": conf,
            "position_error_px": _f(np.median(perr) if len(perr) else float("nan"), 2),
            "window_ms": _f(np.mean(w["w1"] - w["w0"]), 2),
            "events_per_package": _f(np.mean(w["n_events"]), 1)}


def _group(rows, keys):
    out = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out


def _mean(vals):
    vals = [v for v in vals if v is not None and np.isfinite(v)]
    return float(np.mean(vals)) if vals else float("nan")


def report_direction(rows: list[dict], out_dir: Path) -> str:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    g = _group(rows, ("rf", "dt_ms"))
    table = []
    for (rf, dt), rs in sorted(g.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        paper = P.DIRECTION_ACCURACY.get(dt, {}).get(rf)
        acc = _mean([r["accuracy"] for r in rs])
        table.append({"dt_ms": dt, "rf": f"{rf}x{rf}", "directions": len(rs), "accuracy_%": round(acc, 2),
                      "paper_%": paper, "diff_pp": None if paper is None else round(acc - paper, 2),
                      "decided_%": round(_mean([r["accuracy_decided"] for r in rs]), 2),
                      "ds_argmax_%": round(_mean([r["accuracy_ds"] for r in rs]), 2),
                      "silent_%": round(_mean([r["silent"] for r in rs]), 2),
                      "windows": sum(r["n_scored"] for r in rs),
                      "window_ms": round(_mean([r["window_ms"] for r in rs]), 2),
                      "pos_err_px": round(_mean([r["position_error_px"] for r in rs]), 2)})
    md = write_table(table, out_dir / "direction_accuracy", ["dt_ms", "rf", "directions", "accuracy_%", "paper_%",
                                                             "diff_pp", "decided_%", "ds_argmax_%", "silent_%",
                                                             "windows", "window_ms", "pos_err_px"])
    # per-direction breakdown: rows direction, columns RFxΔT
    combos = sorted(g, key=lambda k: (k[1], k[0]))
    names = direction_names()
    per_dir = []
    for d in sorted({r["direction"] for r in rows}):
        row = {"direction": f"{d} ({names[d]})"}
        for rf, dt in combos:
            hit = [r for r in g[(rf, dt)] if r["direction"] == d]
            row[f"RF{rf}/{dt:g}ms"] = hit[0]["accuracy"] if hit else None
        per_dir.append(row)
    md_dir = write_table(per_dir, out_dir / "direction_accuracy_per_direction",
                         ["direction"] + [f"RF{rf}/{dt:g}ms" for rf, dt in combos])
    # accuracy vs speed figure
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for rf, dt in combos:
        acc_n, acc_c = {}, {}
        for r in g[(rf, dt)]:
            for s, (n, c) in r["per_speed"].items():
                acc_n[float(s)] = acc_n.get(float(s), 0) + n
                acc_c[float(s)] = acc_c.get(float(s), 0) + c
        ss = sorted(acc_n)
        ax.plot(ss, [100.0 * acc_c[s] / acc_n[s] for s in ss], "o-", ms=3, label=f"RF {rf}, ΔT {dt:g} ms")
    ax.set_xlabel("ball speed (simulator px/s)")
    ax.set_ylabel("direction accuracy (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    savefig(fig, out_dir / "direction_accuracy_vs_speed.png", dpi=120)
    plt.close(fig)
    return "\n".join([
        "### Direction detection accuracy",
        "",
        f"Reference: paper {P.DIRECTION_ACCURACY_SOURCE}. Ours: minimal simulator line trajectories through "
        "the 60 Hz display and the event camera, AECP (N_evt = 500, ΔT_max = ΔT, positive events), one "
        "decision per package (the network's activity from the package's release to the next one's), the "
        "winning `ds_wta` neuron against the true direction; windows with the ball inside the field and "
        "speed > 0 are scored and silent ones count as wrong (`decided_%` leaves them out). Accuracy is the "
        "mean over the directions run.",
        "",
        md,
        "",
        "Per direction (ours, %; the paper's per-direction tables are in its Supplementary Material, "
        "which the source text does not contain):",
        "",
        md_dir,
        "",
        "![accuracy vs speed](direction_accuracy_vs_speed.png)",
        "",
    ])


# ====================================================================== speed estimation
def run_speed_cell(cell: dict) -> dict:
    """MFR of the winning DS population per fixed ΔT bin vs the true speed.

    Scored bins: ball inside the field and speed constant over the bin and
    the ΔT before it (speed 0 included; silent bins have MFR 0). Keys: r, r2, mae, rmse
    (normalised units: both z-scored, OLS), r_raw (Pearson on raw values),
    n, per_speed {speed: [mean z-MFR, std z-MFR, mean MFR, n]}, speed/mfr
    (the scored windows, for pooling), and for direction 90 (the paper's
    Figure fig:mfr_all) ``mfr_series`` (8 DS populations, 100 ms bins,
    spikes/neuron/s, ordered as ``WTA_DIRECTIONS``) with ``series_speed``."""
    w = _line(cell)
    # over fixed ΔT bins, as the paper ("over each ΔT window"): package windows shrink with speed once the
    # N_evt cap closes packages, and their short windows' MFR spread made r fall with ΔT (experiments.departures)
    m = winner_mfr(w["dtbin_wta"], w["dtbin_ds"], w["ds_sizes"], w["dtbin_w0"], w["dtbin_w1"])
    ok = w["dtbin_in_view"] & w["dtbin_const"] & (w["dtbin_w1"] > w["dtbin_w0"])
    x, v = m[ok], w["dtbin_speed"][ok]
    met = regression_metrics(x, v, normalise=True)
    xz = zscore(x)
    per = {}
    for s in np.unique(np.round(v, 1)):
        sel = np.round(v, 1) == s
        per[f"{s:g}"] = [_f(xz[sel].mean(), 4), _f(xz[sel].std(), 4), _f(x[sel].mean(), 4), int(sel.sum())]
    res = {"direction": int(cell["direction"]), "rf": int(cell["rf"]), "dt_ms": float(cell["dt_ms"]),
           "r": _f(met["r"], 4), "r2": _f(met["r2"], 4), "mae": _f(met["mae"], 4), "rmse": _f(met["rmse"], 4),
           "r_raw": _f(np.corrcoef(x, v)[0, 1] if len(x) > 2 and x.std() > 0 else float("nan"), 4),
           "n": int(len(x)), "per_speed": per,
           "speed": [round(float(a), 1) for a in v], "mfr": [round(float(a), 3) for a in x]}
    if int(cell["direction"]) == 90 and "mfr_bins" in w:
        res["mfr_series"] = [[round(float(a), 3) for a in col] for col in np.asarray(w["mfr_bins"]).T]
        res["series_speed"] = [round(float(a), 1) for a in w["bin_speed"]]
        res["series_bin_ms"] = float(w.get("bin_ms", 100.0))
    return res


def report_speed(rows: list[dict], out_dir: Path) -> str:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    g = _group(rows, ("rf", "dt_ms"))
    combos = sorted(g, key=lambda k: (k[0], k[1]))
    table = []
    for rf, dt in combos:
        rs = g[(rf, dt)]
        # pooled over directions: z-score within each direction (population sizes and
        # rates differ between axis and diagonal populations), then one regression
        xs = np.concatenate([zscore(np.asarray(r["mfr"], float)) for r in rs if r["n"] > 2])
        vs = np.concatenate([zscore(np.asarray(r["speed"], float)) for r in rs if r["n"] > 2])
        pooled = regression_metrics(xs, vs, normalise=True)
        row = {"rf": f"{rf}x{rf}", "dt_ms": dt, "directions": len(rs), "windows": sum(r["n"] for r in rs)}
        for k in ("r", "r2", "mae", "rmse"):
            row[k] = round(_mean([r[k] for r in rs]), 3)
            row[f"paper_{k}"] = P.paper_speed(k, rf, dt)
        row["pooled_r"] = round(pooled["r"], 3)
        row["pooled_r2"] = round(pooled["r2"], 3)
        table.append(row)
    cols = ["rf", "dt_ms", "directions", "windows", "r", "paper_r", "r2", "paper_r2", "mae", "paper_mae",
            "rmse", "paper_rmse", "pooled_r", "pooled_r2"]
    md = write_table(table, out_dir / "speed_estimation", cols)
    plt = _plt()
    # MFR over time (direction 90)
    series = sorted([r for r in rows if "mfr_series" in r], key=lambda r: (r["dt_ms"], r["rf"]))
    figs = []
    if series:
        fig, axes = plt.subplots(len(series), 1, figsize=(8, 2.2 * len(series)), squeeze=False)
        for ax, r in zip(axes[:, 0], series):
            bin_ms = r.get("series_bin_ms", 100.0)
            t = (np.arange(len(r["series_speed"])) + 0.5) * bin_ms / 1000.0
            for k, a in enumerate(WTA_DIRECTIONS):
                ax.plot(t, r["mfr_series"][k], lw=1.6 if a == 90 else 0.8,
                        color="tab:red" if a == 90 else None, label=f"ds_{a}")
            ax2 = ax.twinx()
            ax2.plot(t, r["series_speed"], "k--", lw=0.8)
            ax2.set_ylabel("speed (px/s)", fontsize=7)
            ax.set_ylabel("MFR (Hz/neuron)", fontsize=7)
            ax.set_title(f"upward motion, RF {r['rf']}x{r['rf']}, ΔT {r['dt_ms']:g} ms ({bin_ms:g} ms bins)",
                         fontsize=8)
        axes[0, 0].legend(fontsize=6, ncol=8, loc="upper left")
        axes[-1, 0].set_xlabel("time (s)")
        fig.tight_layout()
        savefig(fig, out_dir / "mfr_over_time.png", dpi=110)
        plt.close(fig)
        figs.append("![MFR over time](mfr_over_time.png)")
    # std of normalised MFR vs speed, per RF, one panel per ΔT
    dts = sorted({k[1] for k in g})
    fig, axes = plt.subplots(1, len(dts), figsize=(4.2 * len(dts), 3.3), squeeze=False)
    std_rows = []
    for ax, dt in zip(axes[0], dts):
        for rf in sorted({k[0] for k in g if k[1] == dt}):
            acc: dict[float, list] = {}
            for r in g[(rf, dt)]:
                for s, (mz, sz, mr, n) in r["per_speed"].items():
                    if sz is not None:
                        acc.setdefault(float(s), []).append(sz)
            ss = sorted(acc)
            vals = [float(np.mean(acc[s])) for s in ss]
            ax.plot(ss, vals, "o-", ms=3, label=f"RF {rf}x{rf}")
            std_rows += [{"rf": rf, "dt_ms": dt, "speed": s, "std_norm_mfr": round(v_, 4)} for s, v_ in zip(ss, vals)]
        ax.set_title(f"ΔT {dt:g} ms", fontsize=9)
        ax.set_xlabel("speed (px/s)")
        ax.set_ylabel("std of normalised MFR")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    savefig(fig, out_dir / "std_vs_speed.png", dpi=110)
    plt.close(fig)
    write_table(std_rows, out_dir / "std_vs_speed", ["rf", "dt_ms", "speed", "std_norm_mfr"])
    figs.append("![std vs speed](std_vs_speed.png)")
    return "\n".join([
        "### Speed estimation from the winning DS population's MFR",
        "",
        f"Reference: paper {P.SPEED_SOURCE} (`paper_*` columns) and Figures fig:mfr_all, fig:std_all. Ours: per "
        "fixed ΔT bin (the paper counts \"over each ΔT window\"; package windows, which the 500-event cap "
        "shortens at speed, make r fall with ΔT: see the departures section), the MFR (spikes/neuron/s) of the "
        "winning DS population against the simulator's speed; "
        "both z-scored, then an ordinary least-squares line (so RMSE = sqrt(1 - R²), as the paper's numbers "
        "also satisfy). Bins: ball inside the field, speed constant over the bin and the ΔT before it (0 px/s included, "
        "silent windows as MFR 0). r, R², MAE, RMSE are the mean over directions; `pooled_*` one regression "
        "over all directions (z-scored per direction).",
        "",
        md,
        "",
        *figs,
        "",
    ])


# ====================================================================== angle readout
#: displays the angle readout also runs on (RF 3x3, σ 30, full grid) besides the paper's 60 Hz monitor, to
#: separate what the display costs from what the network costs (None: the ideal, continuous display)
FLOOR_DISPLAYS = (120.0, None)


def _angle_cells(quick: bool, backend: str) -> list[dict]:
    sigmas, rfs, dur = ([30.0], [3, 5], 1.5) if quick else (list(P.SIGMAS), [3, 5], 3.0)
    base = {"speed": 1000.0, "duration_s": dur, "dt_ms": 16.7, "backend": backend or "torch", "seed": 0}
    cells = [{"rf": rf, "sigma": s, "rotation": rot, **base, "network": n}
             for n in _networks(quick) for rf in rfs for s in sigmas for rot in ("cw", "ccw")]
    if not quick:
        cells += [{"rf": 3, "sigma": 30.0, "rotation": rot, **base, "network": n, "refresh_hz": hz}
                  for n in _networks(quick) for hz in FLOOR_DISPLAYS for rot in ("cw", "ccw")]
    return cells


def display_label(refresh_hz) -> str:
    return "ideal" if refresh_hz is None else f"{float(refresh_hz):g} Hz"


def path_delays(graph, longest: bool = True) -> dict[str, tuple[float, list[str]]]:
    """Per population reachable from the input: the longest (or shortest) sum of synaptic delays from the
    input to it, recurrent projections left out, and the populations on that path."""
    pick, delay = (max, np.max) if longest else (min, np.min)
    best: dict[str, tuple[float, list[str]]] = {"input": (0.0, ["input"])}
    for name in graph.layer_order():
        for p in graph.projections:
            if p.recurrent or p.post != name or p.pre not in best:
                continue
            d = best[p.pre][0] + float(delay(graph.expand(p).delay)) * graph.dt
            if name not in best or pick(d, best[name][0]) != best[name][0]:
                best[name] = (d, best[p.pre][1] + [name])
    return best


def shortest_delay_ms(graph, target: str = "angle_readout") -> float:
    """Smallest sum of synaptic delays from the input to ``target``: no spike of ``target`` can reflect input
    delivered less than this long before it."""
    return path_delays(graph, longest=False)[target][0]


def displayed_direction(x_ms: np.ndarray, y_ms: np.ndarray, t_ms: np.ndarray, period_ms: float) -> np.ndarray:
    """Direction of motion (deg, y up) that a display refreshed every ``period_ms`` shows at times ``t_ms``:
    from the ball's position at the refresh before the last one to its position at the last refresh at or
    before ``t``. ``x_ms``, ``y_ms``: the ball centre every ms. The most any observer of the screen can know."""
    t = np.asarray(t_ms, np.float64)
    last = np.floor(t / period_ms + 1e-9) * period_ms
    grid = np.arange(len(x_ms), dtype=np.float64)

    def at(tt):
        return np.interp(tt, grid, x_ms), np.interp(tt, grid, y_ms)

    (x1, y1), (x0, y0) = at(last), at(last - period_ms)
    return np.rad2deg(np.arctan2(-(y1 - y0), x1 - x0)) % 360.0


def display_floor(w: dict, period_ms: float, path_ms: float, transient_ms: float = TRANSIENT_MS,
                  max_extra_ms: int = 20) -> tuple[float, int]:
    """(mean zero-lag error in deg, delay in ms) of the best ideal estimator scored like the readout
    (``angle_metrics``): for each window it reports the displayed direction (``displayed_direction``) at the
    window's last step minus a fixed delay, at least ``path_ms`` (the newest motion on the screen that a
    readout spike inside the window can carry) and up to ``max_extra_ms`` more, the delay that scores best.
    It knows the displayed ball exactly; what it cannot do is pick a different delay for each window, which
    is the lag correction that ``mae_deg`` excludes."""
    use = (w["p0"] >= transient_ms) & (w["w1"] > w["w0"])
    if not use.any():
        return float("nan"), int(path_ms)
    best = (float("inf"), int(path_ms))
    for extra in range(max_extra_ms + 1):
        t = w["w1"][use] - 1.0 - float(path_ms) - extra
        est = displayed_direction(w["gt_x_ms"], w["gt_y_ms"], t, float(period_ms))
        e = float(ang_diff(est, w["gt_dir"][use]).mean())
        if e < best[0]:
            best = (e, int(path_ms) + extra)
    return best


def run_angle_cell(cell: dict) -> dict:
    """Circular trajectory at ``speed``: per package window, the readout's
    population-vector angle vs the true direction of motion over the package.

    Keys: mae_deg (mean |error|, deg, windows after the first 100 ms with a
    non-silent readout), median_deg, silent (%), coarse_mae_deg (ds_wta
    direction), lag_ms and mae_at_lag_deg (error against the true direction
    ``lag_ms`` earlier, the lag that minimises it in 5 ms steps: the estimate's
    delay), lag_fine_ms and mae_at_lag_fine_deg (the same in 1 ms steps),
    display ("60 Hz", "ideal": the cell's ``refresh_hz``, default 60),
    floor_mae_deg and floor_delay_ms (``display_floor``: the zero-lag error of
    the best ideal estimator through the same display, and its delay, at least
    the network's shortest input-to-readout delay ``path_ms``), active_neurons (mean number of readout neurons firing per window: the
    breadth of the response), raster (readout spikes, first second:
    [[step, neuron], ...]) and gt_dir (true direction every 5 ms)."""
    from sim.display import Display

    traj = {"trajectory": "circle", "rotation": cell["rotation"], "speed": float(cell["speed"]),
            "duration_s": float(cell["duration_s"])}
    hz = cell.get("refresh_hz", 60.0)
    net = cell.get("network", "paper")
    w = simulate_windows(traj, int(cell["rf"]), float(cell.get("dt_ms", 16.7)), cell.get("backend", "torch"),
                         float(cell["sigma"]), int(cell.get("n_evt", 500)), int(cell.get("seed", 0)),
                         keep_raster=True, network=net, refresh_hz=hz)
    path = shortest_delay_ms(build_pinball(network_params(net), rf_size=int(cell["rf"]),
                                           sigma_deg=float(cell["sigma"])))
    floor, floor_delay = display_floor(w, Display(hz).period_s * 1000.0, path)
    rt, ri = w["raster_t"], w["raster_i"]
    keep = rt < 1000
    return {"rf": int(cell["rf"]), "sigma": float(cell["sigma"]), "rotation": cell["rotation"],
            "speed": float(cell["speed"]), **({"network": cell["network"]} if "network" in cell else {}),
            "display": display_label(hz), **angle_metrics(w), "floor_mae_deg": _f(floor, 2), "floor_delay_ms": floor_delay,
            "path_ms": path,
            "readout_spikes": int(len(rt)),
            "raster": [[int(a), int(b)] for a, b in zip(rt[keep], ri[keep])],
            "gt_dir": [round(float(a), 1) for a in w["gt_dir_ms"][:1000:5]]}


def angle_metrics(w: dict, transient_ms: float = TRANSIENT_MS, max_lag_ms: int = 200) -> dict:
    """Angle errors of one run's package windows (``simulate_windows`` with ``keep_raster``, or any dict with
    ``readout``, ``wta``, ``ds``, ``p0``, ``p1``, ``w0``, ``w1``, ``gt_dir`` per window and ``gt_dir_ms``
    every ms): mae_deg, median_deg, silent, coarse_mae_deg, lag_ms, mae_at_lag_deg, lag_fine_ms,
    mae_at_lag_fine_deg, active_neurons, n_windows (see ``run_angle_cell``)."""
    ang = readout_angles(w["readout"])
    use = (w["p0"] >= transient_ms) & (w["w1"] > w["w0"])
    have = use & np.isfinite(ang)
    err = ang_diff(ang[have], w["gt_dir"][have])
    coarse = decoded_direction(w["wta"], w["ds"])
    cu = use & (coarse >= 0)
    cerr = ang_diff(coarse[cu], w["gt_dir"][cu])
    gd = w["gt_dir_ms"]
    mid = ((w["p0"] + w["p1"]) / 2.0).astype(np.int64)
    def best_lag(step: int) -> tuple[int, float]:
        best = (0, float(err.mean()) if len(err) else float("nan"))
        for lag in range(0, max_lag_ms + 1, step):
            j = np.clip(mid[have] - lag, 0, len(gd) - 1)
            e = float(ang_diff(ang[have], gd[j]).mean()) if have.any() else float("nan")
            if np.isfinite(e) and (not np.isfinite(best[1]) or e < best[1]):
                best = (lag, e)
        return best

    best, fine = best_lag(5), best_lag(1)
    return {"mae_deg": _f(err.mean() if len(err) else float("nan"), 2),
            "median_deg": _f(np.median(err) if len(err) else float("nan"), 2),
            "silent": _f(100.0 * (1 - have.sum() / max(use.sum(), 1)), 2),
            "coarse_mae_deg": _f(cerr.mean() if len(cerr) else float("nan"), 2),
            "lag_ms": int(best[0]), "mae_at_lag_deg": _f(best[1], 2),
            "lag_fine_ms": int(fine[0]), "mae_at_lag_fine_deg": _f(fine[1], 2),
            "active_neurons": _f(((w["readout"][use] > 0).sum(axis=1)).mean() if use.any() else float("nan"), 2),
            "n_windows": int(use.sum())}


def report_angle(rows: list[dict], out_dir: Path) -> str:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    displays = [r for r in rows if r.get("display", "60 Hz") != "60 Hz"]
    rows = sorted([r for r in rows if r.get("display", "60 Hz") == "60 Hz"],
                  key=lambda r: (r["rf"], r["sigma"], r["rotation"]))
    # raw error first; the lag-corrected one is labelled as such (its lag is chosen per cell on the same data)
    cols = ["rf", "sigma", "rotation", "mae_raw_deg", "floor_mae_deg", "median_raw_deg", "coarse_mae_deg", "lag_ms",
            "lag_fine_ms", "mae_lag_corrected_deg", "active_neurons", "silent", "n_windows"]
    table = [{**{k: r.get(k) for k in ("rf", "sigma", "rotation", "coarse_mae_deg", "lag_ms", "lag_fine_ms",
                                       "floor_mae_deg", "active_neurons", "silent", "n_windows")},
              "mae_raw_deg": r["mae_deg"], "median_raw_deg": r["median_deg"],
              "mae_lag_corrected_deg": r["mae_at_lag_deg"]} for r in rows]
    md = write_table(table, out_dir / "angle_readout", cols)
    floor_md = _report_display_floor(rows, displays, out_dir)
    plt = _plt()
    rfs = sorted({r["rf"] for r in rows})
    sigmas = sorted({r["sigma"] for r in rows})
    rots = sorted({r["rotation"] for r in rows})
    fig, axes = plt.subplots(len(sigmas), len(rfs) * len(rots), figsize=(3.4 * len(rfs) * len(rots),
                                                                         1.9 * len(sigmas) + 0.6), squeeze=False)
    for r in rows:
        i = sigmas.index(r["sigma"])
        j = rfs.index(r["rf"]) * len(rots) + rots.index(r["rotation"])
        ax = axes[i, j]
        ras = np.asarray(r["raster"], float).reshape(-1, 2)
        ax.scatter(ras[:, 0], ras[:, 1] * 10.0, s=1.5, c="k", marker="|", lw=0.5)
        ax.plot(np.arange(len(r["gt_dir"])) * 5, r["gt_dir"], ".", color="tab:red", ms=0.8)
        ax.set_ylim(-5, 360)
        ax.set_yticks([0, 90, 180, 270])
        ax.set_title(f"RF {r['rf']}x{r['rf']}, σ {r['sigma']:g}, {r['rotation']}: {r['mae_deg']}°", fontsize=7)
        ax.tick_params(labelsize=6)
    for ax in axes[-1]:
        ax.set_xlabel("time (ms)", fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("readout neuron (deg)", fontsize=7)
    fig.tight_layout()
    savefig(fig, out_dir / "angle_readout_raster.png", dpi=110)
    plt.close(fig)
    summary = []
    for rf in rfs:
        for s in sigmas:
            rs = [r for r in rows if r["rf"] == rf and r["sigma"] == s]
            summary.append({"rf": f"{rf}x{rf}", "sigma": s,
                            "mae_raw_deg": round(_mean([r["mae_deg"] for r in rs]), 2),
                            "lag_ms": round(_mean([r["lag_ms"] for r in rs]), 1),
                            "mae_lag_corrected_deg": round(_mean([r["mae_at_lag_deg"] for r in rs]), 2),
                            "active_neurons": round(_mean([r["active_neurons"] for r in rs]), 2)})
    md_sum = write_table(summary, out_dir / "angle_readout_summary",
                         ["rf", "sigma", "mae_raw_deg", "lag_ms", "mae_lag_corrected_deg", "active_neurons"])
    raw = [r["mae_deg"] for r in rows if np.isfinite(r["mae_deg"])]
    cor = [r["mae_at_lag_deg"] for r in rows if np.isfinite(r["mae_at_lag_deg"])]
    lags = [r["lag_ms"] for r in rows]
    headline = (f"**Raw error (no lag correction): {min(raw):.0f}–{max(raw):.0f}°** over the {len(raw)} cells. "
                f"Lag-corrected: {min(cor):.0f}–{max(cor):.0f}° at lags of {min(lags)}–{max(lags)} ms, each lag "
                "chosen per cell on the same windows it is scored on — an optimistic figure that a live decoder, "
                "which cannot pick its lag after the fact, does not reach; it measures how far the estimate "
                "trails the turning direction." if raw and cor and lags else "No scored windows.")
    return "\n".join([
        "### Angle specificity of the readout (circular trajectories)",
        "",
        f"Reference: paper {P.ANGLE_SOURCE}. The paper gives no angle-error numbers; ours: the readout's "
        "population-vector angle per package window (AECP, ΔT 16.7 ms) against the true direction of motion "
        f"over the package, windows after the first {TRANSIENT_MS:g} ms. `mae_raw_deg` compares each window "
        "with the direction at that window; `mae_lag_corrected_deg` compares it with the direction `lag_ms` "
        "earlier, the lag (0–200 ms, chosen per cell) that minimises the error; `active_neurons` the mean number "
        "of readout neurons firing per window (breadth of the tuning; the paper's 'overlap').",
        "",
        headline,
        "",
        md_sum,
        "",
        "Per rotation:",
        "",
        md,
        "",
        "![angle readout rasters](angle_readout_raster.png)",
        "",
        "Raster: readout neurons (preferred angle) over the first second; red: true direction of motion.",
        "",
        *floor_md,
    ])


def _report_display_floor(rows: list[dict], displays: list[dict], out_dir: Path) -> list[str]:
    """What the display costs: RF 3x3, σ 30 on the 60 Hz monitor and the other displays, each beside the
    ideal estimator through the same display (``display_floor``)."""
    pick = [r for r in rows if r["rf"] == 3 and r["sigma"] == 30.0 and r.get("floor_mae_deg") is not None]
    pick += [r for r in displays if r.get("floor_mae_deg") is not None]
    if not pick:
        return []

    def rank(r):  # the paper's 60 Hz first, then faster displays, the ideal one last
        d = r.get("display", "60 Hz")
        return (d != "60 Hz", d == "ideal", float(d.split()[0]) if d != "ideal" else 0.0, r["rotation"])

    pick = sorted(pick, key=rank)
    table = [{"display": r.get("display", "60 Hz"), "rotation": r["rotation"], "mae_raw_deg": r["mae_deg"],
              "floor_mae_deg": r["floor_mae_deg"], "floor_delay_ms": r.get("floor_delay_ms"), "lag_ms": r["lag_ms"],
              "lag_fine_ms": r.get("lag_fine_ms"), "mae_at_lag_fine_deg": r.get("mae_at_lag_fine_deg")} for r in pick]
    md = write_table(table, out_dir / "angle_display_floor", ["display", "rotation", "mae_raw_deg", "floor_mae_deg",
                                                              "floor_delay_ms", "lag_ms", "lag_fine_ms",
                                                              "mae_at_lag_fine_deg"])
    at60 = [r["floor_mae_deg"] for r in pick if r.get("display", "60 Hz") == "60 Hz"]
    path = sorted({r.get("path_ms") for r in pick if r.get("path_ms") is not None})
    lines = ["#### What the display allows: the zero-lag error of an ideal estimator", "",
             "`floor_mae_deg` scores, on the same windows and against the same truth as `mae_raw_deg`, an estimator "
             "that knows the displayed ball exactly: for each window, the direction from the ball's position at the "
             "refresh before last to its position at the last refresh, taken at the window's last step minus a "
             "fixed delay (`floor_delay_ms`), the one of "
             f"{'/'.join(f'{p:g}' for p in path)}–{max(path) + 20:g} ms that scores best; "
             f"{'/'.join(f'{p:g}' for p in path)} ms is the network's shortest input-to-readout delay, so the "
             "newest motion on the screen that a readout spike inside the window can carry "
             "(`experiments.characterisation.display_floor`). A network that reports the motion it was shown, "
             "with no prediction and no delay chosen window by window after the fact (the lag correction "
             "`mae_raw_deg` excludes), does no better. The other displays rerun RF 3x3, σ 30 with the refresh "
             "rate changed and nothing else (`ideal`: a continuous display).", ""]
    if at60:
        span = (f"{min(at60):.1f}°" if f"{min(at60):.1f}" == f"{max(at60):.1f}"
                else f"{min(at60):.1f}–{max(at60):.1f}°")
        lines += [f"**Through the paper's 60 Hz monitor the ideal estimator's error is {span}** at 1000 px/s: the "
                  "monitor holds each frame for 16.7 ms, so the newest motion on the screen is on average half a "
                  "frame old when it appears and up to a frame older before the next one.", ""]
    lines += [md, ""]
    return lines


# ====================================================================== network tables
def _net_cells(quick: bool, backend: str) -> list[dict]:
    rfs, profile = ([3], QUICK_PROFILE) if quick else (list(P.RF_SIZES), None)
    return [{"rf": rf, "direction": 90, "dt_ms": 16.7, "profile": profile, "backend": backend or "torch", "seed": 0,
             "network": n} for n in _networks(quick) for rf in rfs]


def _delay_table(graph) -> list[dict]:
    groups: dict[str, set] = {}
    for p in graph.projections:
        if p.pre.startswith("ds_") and p.pre != "ds_wta":
            key = f"ds->{p.post}"
        elif p.post.startswith("ds_") and p.post != "ds_wta":
            key = f"{p.pre}->ds:{p.receptor}"
        else:
            key = p.label
        groups.setdefault(key, set()).update(int(d) for d in np.unique(graph.expand(p).delay) * graph.dt)
    return [{"connection": k, "delay_ms": "/".join(str(d) for d in sorted(v))} for k, v in groups.items()]


def _latency(graph) -> tuple[float, list[str]]:
    """Longest sum of synaptic delays from the input to the readouts (``path_delays``): the paper's
    network latency."""
    best = path_delays(graph)
    ends = [best[k] for k in ("ds_wta", "angle_readout") if k in best]
    return max(ends, key=lambda t: t[0])


def out_degrees(graph) -> dict[str, np.ndarray]:
    """Synapses leaving each neuron, per population (from the graph's expansion)."""
    deg = {n: np.zeros(p.size, np.int64) for n, p in graph.populations.items()}
    for p in graph.projections:
        syn = graph.expand(p)
        deg[p.pre] += np.bincount(syn.pre, minlength=graph.populations[p.pre].size)
    return deg


def run_network_cell(cell: dict) -> dict:
    """Neuron counts, delays and latency of the RF-``rf`` network, and one
    upward line run over the speed profile (RF, ΔT 16.7 ms AECP): spikes,
    synaptic events (spikes x out-degree of the firing neuron) and energy at
    8 nJ per synaptic event per population; totals, per 16.7 ms and the
    dynamic power; measured release-to-first-WTA-spike delay.

    Keys: neurons {pop: n}, total_neurons, delays [{connection, delay_ms}],
    latency_ms, latency_path, reaction_ms, spikes {pop}, syn_events {pop},
    duration_ms, n_packages, mean_package_ms, measured_wta_delay_ms."""
    rf = int(cell["rf"])
    network = cell.get("network", "paper")
    graph = build_pinball(network_params(network), rf_size=rf)
    neurons = {n: int(p.size) for n, p in graph.populations.items()}
    lat, path = _latency(graph)
    traj = {"trajectory": "line", "direction_deg": float(cell.get("direction", 90)), "profile": cell.get("profile")}
    w = simulate_windows(traj, rf, float(cell.get("dt_ms", 16.7)), cell.get("backend", "torch"), 30.0,
                         int(cell.get("n_evt", 500)), int(cell.get("seed", 0)), network=network)
    rec = w["recording"]
    deg = out_degrees(graph)
    spikes = {n: int(len(rec.times(n))) for n in graph.populations}
    syn = {n: int(deg[n][rec.indices(n)].sum()) for n in graph.populations}
    # measured onset delay: a package showing the moving ball, released into a network whose
    # ds_wta stayed silent over the previous 50 ms -> first ds_wta spike after its release
    wta_t = np.sort(rec.times("ds_wta"))
    moving = w["in_view"] & (w["speed"] > 0) & (w["w1"] > w["w0"]) & (w["n_events"] >= 20)
    delays = []
    for a in w["w0"][moving]:
        k = np.searchsorted(wta_t, a)
        if (k == 0 or wta_t[k - 1] < a - 50) and k < len(wta_t) and wta_t[k] < a + 100:
            delays.append(int(wta_t[k] - a))
    return {"rf": rf, "neurons": neurons, "total_neurons": int(graph.n_neurons), "delays": _delay_table(graph),
            "latency_ms": lat, "latency_path": path, "reaction_ms": round(float(cell.get("dt_ms", 16.7)) + lat, 2),
            "spikes": spikes, "syn_events": syn, "duration_ms": float(w["duration_ms"]),
            "n_packages": int(len(w["w0"])), "mean_package_ms": _f(np.mean(w["p1"] - w["p0"]), 2),
            "measured_wta_delay_ms": _f(np.median(delays) if delays else float("nan"), 1), "n_onsets": len(delays),
            "dt_ms": float(cell.get("dt_ms", 16.7))}


def _neuron_row(r):
    n = r["neurons"]
    ds = sum(v for k, v in n.items() if k.startswith("ds_") and k != "ds_wta")
    return {"input": n["input"], "filter_map": n["filter_map"], "segment_map": n["segment_map"],
            "ds (8 populations)": ds, "ds_wta": n["ds_wta"], "angle_readout": n["angle_readout"],
            "total": r["total_neurons"]}


def report_network(rows: list[dict], out_dir: Path) -> str:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = sorted(rows, key=lambda r: r["rf"])
    cols = ["input", "filter_map", "segment_map", "ds (8 populations)", "ds_wta", "angle_readout", "total"]
    ntab = [{"network": "paper (RF 3x3)", **P.NEURON_COUNT}]
    ntab += [{"network": f"ours RF {r['rf']}x{r['rf']}", **_neuron_row(r)} for r in rows]
    md_n = write_table(ntab, out_dir / "neuron_count", ["network"] + cols)
    r3 = next((r for r in rows if r["rf"] == 3), rows[0])
    paper_d = {**P.DELAYS, **P.DELAYS_DETAIL}

    def paper_delay(conn):
        if conn.startswith("ds->"):
            return P.DELAYS["ds->ds_wta / ds->angle_readout"]
        return paper_d.get(conn)

    dtab = [{"connection": d["connection"], "ours_ms": d["delay_ms"], "paper_ms": paper_delay(d["connection"])}
            for d in r3["delays"]]
    md_d = write_table(dtab, out_dir / "synaptic_delays", ["connection", "ours_ms", "paper_ms"])
    ltab = [{"quantity": "measured: package release -> first ds_wta spike after >= 50 ms of WTA silence "
                         f"(median of {r3['n_onsets']} onsets, ms)",
             "ours": r3["measured_wta_delay_ms"], "paper": None},
            {"quantity": "configured network latency: sum of synaptic delays input -> readout (ms; a setting, "
                         "not a measurement)", "ours": r3["latency_ms"], "paper": P.NETWORK_LATENCY_MS},
            {"quantity": "configured reaction time = ΔT + summed delays (ms; a setting)", "ours": r3["reaction_ms"],
             "paper": P.REACTION_TIME_MS},
            {"quantity": "measured: mean AECP package length (ms)", "ours": r3["mean_package_ms"], "paper": None}]
    md_l = write_table(ltab, out_dir / "latency", ["quantity", "ours", "paper"])
    # energy, per 16.7 ms window, RF 3 run
    scale = P.ACCUMULATION_MS / r3["duration_ms"]
    names = direction_names()
    label = {"filter_map": "Filter-Map", "segment_map": "Segment-Map", "ds_wta": "DS-WTA",
             "angle_readout": "Angle Readout", **{ds_name(a): f"DS-{names[a]} ({a}°)" for a in DIRS}}
    order = ["filter_map", "segment_map", "ds_270", "ds_90", "ds_0", "ds_180", "ds_315", "ds_135", "ds_45", "ds_225",
             "ds_wta", "angle_readout"]
    etab, tot = [], {"s": 0.0, "e": 0.0}
    for pop in order:
        s = r3["spikes"][pop] * scale
        e = r3["syn_events"][pop] * scale
        tot["s"] += s
        tot["e"] += e
        etab.append({"population": label[pop], "spikes": round(s, 1), "paper_spikes": P.ENERGY_SPIKES[pop],
                     "energy_nJ (spikes x 8)": round(s * P.NJ_PER_EVENT, 1),
                     "paper_energy_nJ": P.ENERGY_SPIKES[pop] * P.NJ_PER_EVENT,
                     "syn_events": round(e, 1), "energy_nJ (syn events x 8)": round(e * P.NJ_PER_EVENT, 1)})
    etab.append({"population": "Total", "spikes": round(tot["s"], 1), "paper_spikes": P.ENERGY_TOTAL_SPIKES,
                 "energy_nJ (spikes x 8)": round(tot["s"] * P.NJ_PER_EVENT, 1), "paper_energy_nJ": P.ENERGY_TOTAL_NJ,
                 "syn_events": round(tot["e"], 1), "energy_nJ (syn events x 8)": round(tot["e"] * P.NJ_PER_EVENT, 1)})
    md_e = write_table(etab, out_dir / "energy_per_population",
                       ["population", "spikes", "paper_spikes", "energy_nJ (spikes x 8)", "paper_energy_nJ",
                        "syn_events", "energy_nJ (syn events x 8)"])
    inp = r3["spikes"]["input"] * scale
    inp_e = r3["syn_events"]["input"] * scale
    p_spk = tot["s"] * P.NJ_PER_EVENT / P.ACCUMULATION_MS  # nJ/ms = µW
    p_syn = tot["e"] * P.NJ_PER_EVENT / P.ACCUMULATION_MS
    ptab = [{"convention": "8 nJ per spike (the paper's table: one event per spike)", "ours_uW": round(p_spk, 1),
             "paper_uW": P.DYNAMIC_POWER_UW},
            {"convention": "8 nJ per synaptic event (spikes x out-degree)", "ours_uW": round(p_syn, 1),
             "paper_uW": None},
            {"convention": "  + input population's synaptic events", "ours_uW":
                round((tot["e"] + inp_e) * P.NJ_PER_EVENT / P.ACCUMULATION_MS, 1), "paper_uW": None}]
    md_p = write_table(ptab, out_dir / "dynamic_power", ["convention", "ours_uW", "paper_uW"])
    all_rf = [{"rf": f"{r['rf']}x{r['rf']}", "neurons": r["total_neurons"],
               "spikes_per_16.7ms": round(sum(v for k, v in r["spikes"].items() if k != "input")
                                          * P.ACCUMULATION_MS / r["duration_ms"], 1),
               "syn_events_per_16.7ms": round(sum(v for k, v in r["syn_events"].items() if k != "input")
                                              * P.ACCUMULATION_MS / r["duration_ms"], 1),
               "power_uW (syn events)": round(sum(v for k, v in r["syn_events"].items() if k != "input")
                                              * P.NJ_PER_EVENT / r["duration_ms"], 1),
               "latency_ms": r["latency_ms"]} for r in rows]
    md_all = write_table(all_rf, out_dir / "energy_per_rf", ["rf", "neurons", "spikes_per_16.7ms",
                                                             "syn_events_per_16.7ms", "power_uW (syn events)",
                                                             "latency_ms"])
    return "\n".join([
        "### Network size, latency and energy",
        "",
        f"Neuron counts (paper: {P.NEURON_COUNT_SOURCE}):",
        "",
        md_n,
        "",
        f"Synaptic delays, RF 3x3 (paper: {P.DELAYS_SOURCE}):",
        "",
        md_d,
        "",
        f"Latency (path: {' -> '.join(r3['latency_path'])}):",
        "",
        md_l,
        "",
        f"Spikes and energy per population, averaged per 16.7 ms over an upward line run over the speed profile "
        f"({r3['duration_ms'] / 1000:g} s, RF 3x3, AECP 500 events / 16.7 ms) (paper: {P.ENERGY_SOURCE}). The "
        "paper's 'synaptic events' equal its spike counts (309 spikes -> 2,472 nJ); we give both that convention "
        "and synaptic events = spikes x out-degree of the firing neuron, from the graph's expansion. Input "
        f"population (not in the paper's table): {inp:.1f} spikes, {inp_e:.1f} synaptic events per 16.7 ms.",
        "",
        md_e,
        "",
        "Dynamic power (energy per 16.7 ms / 16.7 ms):",
        "",
        md_p,
        "",
        "All RF sizes:",
        "",
        md_all,
        "",
    ])


# ====================================================================== registration
DIRECTION_ACCURACY = register(Experiment(
    "direction_accuracy", "Direction detection accuracy (RF size x ΔT)",
    _line_cells, run_direction_cell, per_network(report_direction), order=20))
SPEED_ESTIMATION = register(Experiment(
    "speed_estimation", "Speed estimation from DS mean firing rates",
    _line_cells, run_speed_cell, per_network(report_speed), order=21))
ANGLE_READOUT = register(Experiment(
    "angle_readout", "Angle specificity of the readout on circular trajectories",
    _angle_cells, run_angle_cell, per_network(report_angle), order=22))
NETWORK_TABLES = register(Experiment(
    "network_tables", "Neuron counts, synaptic delays, latency and energy",
    _net_cells, run_network_cell, per_network(report_network), order=23))

__all__ = ["DIRECTION_ACCURACY", "SPEED_ESTIMATION", "ANGLE_READOUT", "NETWORK_TABLES", "angle_metrics",
           "direction_metrics", "run_direction_cell",
           "run_speed_cell", "run_angle_cell", "run_network_cell", "out_degrees", "SCALE"]
