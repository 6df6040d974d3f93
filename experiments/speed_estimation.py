"""Experiment ``speed_estimation`` (paper, Section "sP system characterisation"): Pearson r, R², MAE, RMSE of
the winning DS population's normalised MFR against the normalised speed (Table tab:mfr_speed_results),
MFR over time (Figure fig:mfr_all) and the std of the normalised MFR against speed (Figure fig:std_all).
The cells are direction accuracy's line runs (``experiments.line_runs``), scored in fixed ΔT bins.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pinball_model.decode import WTA_DIRECTIONS, winning_mfrs

from . import characterisation_paper as P
from .base import Experiment, register, write_table
from .line_runs import line_cells, line_windows
from .metrics import regression_metrics, zscore
from .networks import per_network
from .reporting import finite_mean, group_by, pyplot, report_folder, rounded, save_figure

COLUMNS = ["rf", "dt_ms", "directions", "windows", "r", "paper_r", "r2", "paper_r2", "mae", "paper_mae", "rmse",
           "paper_rmse", "pooled_r", "pooled_r2"]


def run_speed_cell(cell: dict) -> dict:
    """MFR of the winning DS population per fixed ΔT bin vs the true speed.

    Scored bins: ball inside the field and speed constant over the bin and
    the ΔT before it (speed 0 included; silent bins have MFR 0). Keys: r, r2, mae, rmse
    (normalised units: both z-scored, OLS), r_raw (Pearson on raw values),
    n, per_speed {speed: [mean z-MFR, std z-MFR, mean MFR, n]}, speed/mfr
    (the scored windows, for pooling), and for direction 90 (the paper's
    Figure fig:mfr_all) ``mfr_series`` (8 DS populations, 100 ms bins,
    spikes/neuron/s, ordered as ``WTA_DIRECTIONS``) with ``series_speed``."""
    w = line_windows(cell)
    # over fixed ΔT bins, as the paper ("over each ΔT window"): package windows shrink with speed once the
    # N_evt cap closes packages, and their short windows' MFR spread made r fall with ΔT (experiments.departures)
    m = winning_mfrs(w["dtbin_wta"], w["dtbin_ds"], w["ds_sizes"], w["dtbin_w0"], w["dtbin_w1"])
    ok = w["dtbin_in_view"] & w["dtbin_const"] & (w["dtbin_w1"] > w["dtbin_w0"])
    x, v = m[ok], w["dtbin_speed"][ok]
    met = regression_metrics(x, v, normalise=True)
    xz = zscore(x)
    per = {}
    for s in np.unique(np.round(v, 1)):
        sel = np.round(v, 1) == s
        per[f"{s:g}"] = [rounded(xz[sel].mean(), 4), rounded(xz[sel].std(), 4), rounded(x[sel].mean(), 4),
                         int(sel.sum())]
    res = {"direction": int(cell["direction"]), "rf": int(cell["rf"]), "dt_ms": float(cell["dt_ms"]),
           "r": rounded(met["r"], 4), "r2": rounded(met["r2"], 4), "mae": rounded(met["mae"], 4),
           "rmse": rounded(met["rmse"], 4),
           "r_raw": rounded(np.corrcoef(x, v)[0, 1] if len(x) > 2 and x.std() > 0 else float("nan"), 4),
           "n": int(len(x)), "per_speed": per,
           "speed": [round(float(a), 1) for a in v], "mfr": [round(float(a), 3) for a in x]}
    if int(cell["direction"]) == 90 and "mfr_bins" in w:
        res["mfr_series"] = [[round(float(a), 3) for a in col] for col in np.asarray(w["mfr_bins"]).T]
        res["series_speed"] = [round(float(a), 1) for a in w["bin_speed"]]
        res["series_bin_ms"] = float(w.get("bin_ms", 100.0))
    return res


def speed_table(rows: list[dict]) -> list[dict]:
    """Per (RF, ΔT): the mean over directions of r, R², MAE, RMSE beside the paper's, and one regression pooled
    over the directions."""
    g = group_by(rows, ("rf", "dt_ms"))
    table = []
    for rf, dt in sorted(g, key=lambda k: (k[0], k[1])):
        rs = g[(rf, dt)]
        # pooled over directions: z-score within each direction (population sizes and
        # rates differ between axis and diagonal populations), then one regression
        xs = np.concatenate([zscore(np.asarray(r["mfr"], float)) for r in rs if r["n"] > 2])
        vs = np.concatenate([zscore(np.asarray(r["speed"], float)) for r in rs if r["n"] > 2])
        pooled = regression_metrics(xs, vs, normalise=True)
        row = {"rf": f"{rf}x{rf}", "dt_ms": dt, "directions": len(rs), "windows": sum(r["n"] for r in rs)}
        for k in ("r", "r2", "mae", "rmse"):
            row[k] = round(finite_mean([r[k] for r in rs]), 3)
            row[f"paper_{k}"] = P.paper_speed(k, rf, dt)
        row["pooled_r"] = round(pooled["r"], 3)
        row["pooled_r2"] = round(pooled["r2"], 3)
        table.append(row)
    return table


def std_vs_speed(rows: list[dict]) -> list[tuple[float, int, list[float], list[float]]]:
    """Per ΔT, then RF: (ΔT, RF, speeds, std of the z-scored MFR at each speed, mean over directions)."""
    g = group_by(rows, ("rf", "dt_ms"))
    curves = []
    for dt in sorted({k[1] for k in g}):
        for rf in sorted({k[0] for k in g if k[1] == dt}):
            acc: dict[float, list] = {}
            for r in g[(rf, dt)]:
                for s, (mz, sz, mr, n) in r["per_speed"].items():
                    if sz is not None:
                        acc.setdefault(float(s), []).append(sz)
            ss = sorted(acc)
            curves.append((dt, rf, ss, [float(np.mean(acc[s])) for s in ss]))
    return curves


def std_table(curves) -> list[dict]:
    return [{"rf": rf, "dt_ms": dt, "speed": s, "std_norm_mfr": round(v, 4)}
            for dt, rf, ss, vals in curves for s, v in zip(ss, vals)]


def draw_mfr_over_time(series: list[dict], path: Path) -> None:
    """One panel per row with an ``mfr_series``: the 8 DS populations' MFR and the speed over time."""
    plt = pyplot()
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
    save_figure(fig, path, 110)


def draw_std_vs_speed(curves, path: Path) -> None:
    """One panel per ΔT, one line per RF (``std_vs_speed``)."""
    plt = pyplot()
    dts = sorted({dt for dt, *_ in curves})
    fig, axes = plt.subplots(1, len(dts), figsize=(4.2 * len(dts), 3.3), squeeze=False)
    for ax, dt in zip(axes[0], dts):
        for dt_, rf, ss, vals in curves:
            if dt_ == dt:
                ax.plot(ss, vals, "o-", ms=3, label=f"RF {rf}x{rf}")
        ax.set_title(f"ΔT {dt:g} ms", fontsize=9)
        ax.set_xlabel("speed (px/s)")
        ax.set_ylabel("std of normalised MFR")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, path, 110)


def report_speed(rows: list[dict], out_dir: Path) -> str:
    out_dir = report_folder(out_dir)
    md = write_table(speed_table(rows), out_dir / "speed_estimation", COLUMNS)
    series = sorted([r for r in rows if "mfr_series" in r], key=lambda r: (r["dt_ms"], r["rf"]))
    figs = []
    if series:  # MFR over time (direction 90)
        draw_mfr_over_time(series, out_dir / "mfr_over_time.png")
        figs.append("![MFR over time](mfr_over_time.png)")
    curves = std_vs_speed(rows)
    draw_std_vs_speed(curves, out_dir / "std_vs_speed.png")
    write_table(std_table(curves), out_dir / "std_vs_speed", ["rf", "dt_ms", "speed", "std_norm_mfr"])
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


SPEED_ESTIMATION = register(Experiment(
    "speed_estimation", "Speed estimation from DS mean firing rates",
    line_cells, run_speed_cell, per_network(report_speed), order=21))

__all__ = ["SPEED_ESTIMATION", "report_speed", "run_speed_cell", "speed_table", "std_table", "std_vs_speed"]
