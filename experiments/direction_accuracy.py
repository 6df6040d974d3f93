"""Experiment ``direction_accuracy`` (paper, Section "sP system characterisation", Table
tab:ref-size-delta-t): 8 directions x RF 3/5/7/9/11 x ΔT 16.7/40/100 ms over the 0-1000 px/s profile; per
package window (``experiments.package_windows``), the winning ``ds_wta`` neuron against the true direction.
Cells run the given backend (``cell["backend"]``, default torch) on both networks (``experiments.networks``).
"""

from __future__ import annotations

from pathlib import Path


from . import characterisation_paper as P
from .base import Experiment, register, write_table
from .line_runs import line_cells, line_windows
from .metrics import direction_metrics
from .networks import per_network
from .reporting import finite_mean, group_by, pyplot, report_folder, save_figure

COLUMNS = ["dt_ms", "rf", "directions", "accuracy_%", "paper_%", "diff_pp", "decided_%", "ds_argmax_%", "silent_%",
           "windows", "window_ms", "pos_err_px"]


def run_direction_cell(cell: dict) -> dict:
    """Per package window: winning ds_wta neuron (DS argmax where the WTA is silent) vs the true direction
    (``direction_metrics``, whose keys the row carries beside the cell's direction, RF, ΔT and network)."""
    w = line_windows(cell)
    d = int(cell["direction"])
    return {"direction": d, "rf": int(cell["rf"]), "dt_ms": float(cell["dt_ms"]),
            **({"network": cell["network"]} if "network" in cell else {}), **direction_metrics(w, d)}


def _combos(g: dict) -> list[tuple]:
    """(rf, ΔT) pairs, by ΔT then RF."""
    return sorted(g, key=lambda k: (k[1], k[0]))


def accuracy_table(rows: list[dict]) -> list[dict]:
    """Per (ΔT, RF): the mean over directions of each score, beside the paper's accuracy."""
    table = []
    for (rf, dt), rs in sorted(group_by(rows, ("rf", "dt_ms")).items(), key=lambda kv: (kv[0][1], kv[0][0])):
        paper = P.DIRECTION_ACCURACY.get(dt, {}).get(rf)
        acc = finite_mean([r["accuracy"] for r in rs])
        table.append({"dt_ms": dt, "rf": f"{rf}x{rf}", "directions": len(rs), "accuracy_%": round(acc, 2),
                      "paper_%": paper, "diff_pp": None if paper is None else round(acc - paper, 2),
                      "decided_%": round(finite_mean([r["accuracy_decided"] for r in rs]), 2),
                      "ds_argmax_%": round(finite_mean([r["accuracy_ds"] for r in rs]), 2),
                      "silent_%": round(finite_mean([r["silent"] for r in rs]), 2),
                      "windows": sum(r["n_scored"] for r in rs),
                      "window_ms": round(finite_mean([r["window_ms"] for r in rs]), 2),
                      "pos_err_px": round(finite_mean([r["position_error_px"] for r in rs]), 2)})
    return table


def per_direction_table(rows: list[dict]) -> tuple[list[dict], list[str]]:
    """(rows, columns): one row per direction, one column per RF x ΔT, the accuracy (%)."""
    g = group_by(rows, ("rf", "dt_ms"))
    combos = _combos(g)
    table = []
    for d in sorted({r["direction"] for r in rows}):
        row = {"direction": f"{d} ({P.DIRECTION_NAMES[d]})"}
        for rf, dt in combos:
            hit = [r for r in g[(rf, dt)] if r["direction"] == d]
            row[f"RF{rf}/{dt:g}ms"] = hit[0]["accuracy"] if hit else None
        table.append(row)
    return table, ["direction"] + [f"RF{rf}/{dt:g}ms" for rf, dt in combos]


def accuracy_vs_speed(rows: list[dict]) -> list[tuple[str, list[float], list[float]]]:
    """Per (RF, ΔT): (label, speeds, accuracy % at each speed) pooled over the directions' scored windows."""
    g = group_by(rows, ("rf", "dt_ms"))
    curves = []
    for rf, dt in _combos(g):
        acc_n, acc_c = {}, {}
        for r in g[(rf, dt)]:
            for s, (n, c) in r["per_speed"].items():
                acc_n[float(s)] = acc_n.get(float(s), 0) + n
                acc_c[float(s)] = acc_c.get(float(s), 0) + c
        ss = sorted(acc_n)
        curves.append((f"RF {rf}, ΔT {dt:g} ms", ss, [100.0 * acc_c[s] / acc_n[s] for s in ss]))
    return curves


def draw_accuracy_vs_speed(curves, path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for label, ss, acc in curves:
        ax.plot(ss, acc, "o-", ms=3, label=label)
    ax.set_xlabel("ball speed (simulator px/s)")
    ax.set_ylabel("direction accuracy (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    save_figure(fig, path, 120)


def report_direction(rows: list[dict], out_dir: Path) -> str:
    out_dir = report_folder(out_dir)
    md = write_table(accuracy_table(rows), out_dir / "direction_accuracy", COLUMNS)
    per_dir, cols = per_direction_table(rows)
    md_dir = write_table(per_dir, out_dir / "direction_accuracy_per_direction", cols)
    draw_accuracy_vs_speed(accuracy_vs_speed(rows), out_dir / "direction_accuracy_vs_speed.png")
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


DIRECTION_ACCURACY = register(Experiment(
    "direction_accuracy", "Direction detection accuracy (RF size x ΔT)",
    line_cells, run_direction_cell, per_network(report_direction), order=20))

__all__ = ["DIRECTION_ACCURACY", "accuracy_table", "accuracy_vs_speed", "per_direction_table", "report_direction",
           "run_direction_cell"]
