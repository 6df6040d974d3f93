"""Experiment ``angle_readout`` (paper, Section "Angle specificity", Figure fig:circular): circular trajectories
(cw, ccw) at 1000 px/s, sigma 10/30/50/150, RF 3x3/5x5; per package window the readout's population-vector
angle against the true direction of motion (``experiments.metrics.angle_metrics``), the readout rasters,
and what the display allows: the zero-lag error of an ideal estimator through the same display
(``display_floor``), on the paper's 60 Hz monitor and on faster ones.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pinball_model import build_pinball, network_params

from . import characterisation_paper as P
from .base import Experiment, register, write_table
from .metrics import TRANSIENT_MS, ang_diff, angle_metrics, shortest_delay_ms
from .networks import networks, per_network
from .package_windows import simulate_windows
from .reporting import finite_mean, pyplot, report_folder, rounded, save_figure

#: displays the angle readout also runs on (RF 3x3, σ 30, full grid) besides the paper's 60 Hz monitor, to
#: separate what the display costs from what the network costs (None: the ideal, continuous display)
FLOOR_DISPLAYS = (120.0, None)
COLUMNS = ["rf", "sigma", "rotation", "mae_raw_deg", "floor_mae_deg", "median_raw_deg", "coarse_mae_deg", "lag_ms",
           "lag_fine_ms", "mae_lag_corrected_deg", "active_neurons", "silent", "n_windows"]
FLOOR_COLUMNS = ["display", "rotation", "mae_raw_deg", "floor_mae_deg", "floor_delay_ms", "lag_ms", "lag_fine_ms",
                 "mae_at_lag_fine_deg"]


def angle_cells(quick: bool, backend: str) -> list[dict]:
    sigmas, rfs, dur = ([30.0], [3, 5], 1.5) if quick else (list(P.SIGMAS), [3, 5], 3.0)
    base = {"speed": 1000.0, "duration_s": dur, "dt_ms": 16.7, "backend": backend or "torch", "seed": 0}
    cells = [{"rf": rf, "sigma": s, "rotation": rot, **base, "network": n}
             for n in networks(quick) for rf in rfs for s in sigmas for rot in ("cw", "ccw")]
    if not quick:
        cells += [{"rf": 3, "sigma": 30.0, "rotation": rot, **base, "network": n, "refresh_hz": hz}
                  for n in networks(quick) for hz in FLOOR_DISPLAYS for rot in ("cw", "ccw")]
    return cells


def display_label(refresh_hz) -> str:
    return "ideal" if refresh_hz is None else f"{float(refresh_hz):g} Hz"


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

    Keys: ``angle_metrics``' (mae_deg, median_deg, silent, coarse_mae_deg,
    lag_ms, mae_at_lag_deg, lag_fine_ms, mae_at_lag_fine_deg, active_neurons,
    n_windows), display ("60 Hz", "ideal": the cell's ``refresh_hz``, default 60),
    floor_mae_deg and floor_delay_ms (``display_floor``: the zero-lag error of
    the best ideal estimator through the same display, and its delay, at least
    the network's shortest input-to-readout delay ``path_ms``), raster (readout
    spikes, first second: [[step, neuron], ...]) and gt_dir (true direction
    every 5 ms)."""
    from sim.display import Display

    traj = {"trajectory": "circle", "rotation": cell["rotation"], "speed": float(cell["speed"]),
            "duration_s": float(cell["duration_s"])}
    hz = cell.get("refresh_hz", 60.0)
    net = cell.get("network", "paper")
    w = simulate_windows(traj, int(cell["rf"]), float(cell.get("dt_ms", 16.7)), cell.get("backend", "torch"),
                         sigma_deg=float(cell["sigma"]), n_evt=int(cell.get("n_evt", 500)),
                         seed=int(cell.get("seed", 0)), keep_raster=True, network=net, refresh_hz=hz)
    path = shortest_delay_ms(build_pinball(network_params(net), rf_size=int(cell["rf"]),
                                           sigma_deg=float(cell["sigma"])))
    floor, floor_delay = display_floor(w, Display(hz).period_s * 1000.0, path)
    rt, ri = w["raster_t"], w["raster_i"]
    keep = rt < 1000
    return {"rf": int(cell["rf"]), "sigma": float(cell["sigma"]), "rotation": cell["rotation"],
            "speed": float(cell["speed"]), **({"network": cell["network"]} if "network" in cell else {}),
            "display": display_label(hz), **angle_metrics(w), "floor_mae_deg": rounded(floor, 2),
            "floor_delay_ms": floor_delay, "path_ms": path,
            "readout_spikes": int(len(rt)),
            "raster": [[int(a), int(b)] for a, b in zip(rt[keep], ri[keep])],
            "gt_dir": [round(float(a), 1) for a in w["gt_dir_ms"][:1000:5]]}


def angle_table(rows: list[dict]) -> list[dict]:
    """One row per cell: the raw error first, the lag-corrected one labelled as such (its lag is chosen per
    cell on the same data)."""
    return [{**{k: r.get(k) for k in ("rf", "sigma", "rotation", "coarse_mae_deg", "lag_ms", "lag_fine_ms",
                                      "floor_mae_deg", "active_neurons", "silent", "n_windows")},
             "mae_raw_deg": r["mae_deg"], "median_raw_deg": r["median_deg"],
             "mae_lag_corrected_deg": r["mae_at_lag_deg"]} for r in rows]


def summary_table(rows: list[dict]) -> list[dict]:
    """Per (RF, σ): the means over rotations."""
    summary = []
    for rf in sorted({r["rf"] for r in rows}):
        for s in sorted({r["sigma"] for r in rows}):
            rs = [r for r in rows if r["rf"] == rf and r["sigma"] == s]
            summary.append({"rf": f"{rf}x{rf}", "sigma": s,
                            "mae_raw_deg": round(finite_mean([r["mae_deg"] for r in rs]), 2),
                            "lag_ms": round(finite_mean([r["lag_ms"] for r in rs]), 1),
                            "mae_lag_corrected_deg": round(finite_mean([r["mae_at_lag_deg"] for r in rs]), 2),
                            "active_neurons": round(finite_mean([r["active_neurons"] for r in rs]), 2)})
    return summary


def headline(rows: list[dict]) -> str:
    raw = [r["mae_deg"] for r in rows if np.isfinite(r["mae_deg"])]
    cor = [r["mae_at_lag_deg"] for r in rows if np.isfinite(r["mae_at_lag_deg"])]
    lags = [r["lag_ms"] for r in rows]
    if not (raw and cor and lags):
        return "No scored windows."
    return (f"**Raw error (no lag correction): {min(raw):.0f}–{max(raw):.0f}°** over the {len(raw)} cells. "
            f"Lag-corrected: {min(cor):.0f}–{max(cor):.0f}° at lags of {min(lags)}–{max(lags)} ms, each lag "
            "chosen per cell on the same windows it is scored on — an optimistic figure that a live decoder, "
            "which cannot pick its lag after the fact, does not reach; it measures how far the estimate "
            "trails the turning direction.")


def draw_rasters(rows: list[dict], path: Path) -> None:
    """One panel per (σ; RF, rotation): readout spikes over the first second and the true direction."""
    plt = pyplot()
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
    save_figure(fig, path, 110)


def display_floor_rows(rows: list[dict], displays: list[dict]) -> list[dict]:
    """The cells that say what the display costs: RF 3x3, σ 30 on the 60 Hz monitor and the other displays,
    the paper's 60 Hz first, then faster displays, the ideal one last."""
    pick = [r for r in rows if r["rf"] == 3 and r["sigma"] == 30.0 and r.get("floor_mae_deg") is not None]
    pick += [r for r in displays if r.get("floor_mae_deg") is not None]

    def rank(r):
        d = r.get("display", "60 Hz")
        return (d != "60 Hz", d == "ideal", float(d.split()[0]) if d != "ideal" else 0.0, r["rotation"])

    return sorted(pick, key=rank)


def floor_table(pick: list[dict]) -> list[dict]:
    return [{"display": r.get("display", "60 Hz"), "rotation": r["rotation"], "mae_raw_deg": r["mae_deg"],
             "floor_mae_deg": r["floor_mae_deg"], "floor_delay_ms": r.get("floor_delay_ms"), "lag_ms": r["lag_ms"],
             "lag_fine_ms": r.get("lag_fine_ms"), "mae_at_lag_fine_deg": r.get("mae_at_lag_fine_deg")} for r in pick]


def _floor_section(pick: list[dict], md: str) -> list[str]:
    """What the display costs, each display beside the ideal estimator through it (``display_floor``)."""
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
             "(`experiments.angle_readout.display_floor`). A network that reports the motion it was shown, "
             "with no prediction and no delay chosen window by window after the fact (the lag correction "
             "`mae_raw_deg` excludes), does no better. The other displays rerun RF 3x3, σ 30 with the refresh "
             "rate changed and nothing else (`ideal`: a continuous display).", ""]
    if at60:
        span = (f"{min(at60):.1f}°" if f"{min(at60):.1f}" == f"{max(at60):.1f}"
                else f"{min(at60):.1f}–{max(at60):.1f}°")
        lines += [f"**Through the paper's 60 Hz monitor the ideal estimator's error is {span}** at 1000 px/s: the "
                  "monitor holds each frame for 16.7 ms, so the newest motion on the screen is on average half a "
                  "frame old when it appears and up to a frame older before the next one.", ""]
    return lines + [md, ""]


def report_angle(rows: list[dict], out_dir: Path) -> str:
    out_dir = report_folder(out_dir)
    displays = [r for r in rows if r.get("display", "60 Hz") != "60 Hz"]
    rows = sorted([r for r in rows if r.get("display", "60 Hz") == "60 Hz"],
                  key=lambda r: (r["rf"], r["sigma"], r["rotation"]))
    md = write_table(angle_table(rows), out_dir / "angle_readout", COLUMNS)
    pick = display_floor_rows(rows, displays)
    floor_md = _floor_section(pick, write_table(floor_table(pick), out_dir / "angle_display_floor",
                                                FLOOR_COLUMNS)) if pick else []
    draw_rasters(rows, out_dir / "angle_readout_raster.png")
    md_sum = write_table(summary_table(rows), out_dir / "angle_readout_summary",
                         ["rf", "sigma", "mae_raw_deg", "lag_ms", "mae_lag_corrected_deg", "active_neurons"])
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
        headline(rows),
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


ANGLE_READOUT = register(Experiment(
    "angle_readout", "Angle specificity of the readout on circular trajectories",
    angle_cells, run_angle_cell, per_network(report_angle), order=22))

__all__ = ["ANGLE_READOUT", "FLOOR_DISPLAYS", "angle_table", "display_floor", "displayed_direction",
           "floor_table", "report_angle", "run_angle_cell", "summary_table"]
