"""Where our characterisation departs from the paper, and why (experiment ``departures``).

Two questions, each answered by measurements in cells of their own:

- ``kind: "speed"`` -- why Pearson r of the winning DS population's MFR vs speed *falls* with ΔT
  (paper: rises). One line run per (direction, ΔT) through AECP (N_evt 500, ΔT_max = ΔT, released
  packages, as :mod:`experiments.package_windows`), scored three ways on the *same* network
  output: per package window (our current definition), per fixed ΔT bin (the paper's "spikes
  accumulated over each ΔT window") and per fixed 100 ms bin (its Figure fig:mfr_all), each also over
  speeds <= 700 px/s only; plus two more runs: the N_evt cap removed (pure ΔT packages) and the events
  delivered with their camera timestamps instead of stamped at release. Per speed: package length,
  share of count-closed packages, packages per second, MFR (saturation).
- ``kind: "rf"`` -- why RF 5x5 falls below the paper while RF 3x3 lies above it. One line run per
  (direction, RF, lateral offset of the track relative to the RF grid, segment weight): accuracy,
  confusion split (perpendicular / neighbouring diagonal / opposite / silent), and for straight
  directions the filter-map drive (events) and segment-map spikes per cell per passage in the track's
  row and its two flanking rows.

The decision windows, scoring rules and MFR normalisation are those of ``run_direction_cell`` /
``run_speed_cell`` (silent windows count: wrong for direction, MFR 0 for speed); the variants change
one thing each. Cells take ``backend`` (default torch).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pinball_model import ds_name
from pinball_model.decode import (WTA_DIRECTIONS, coarse_directions, ds_counts_by_window, ds_sizes_for,
                                  winning_mfrs, wta_counts_by_window)

from . import characterisation_paper as P
from .base import Experiment, register, write_table
from .metrics import regression_metrics, zscore
from .package_windows import fixed_bins, network_run, program_for, release_edges
from .recording import FIELD, record_events, truth_over
from .reporting import finite_mean, pyplot, report_folder, rounded, save_figure

FULL_PROFILE = {"step": 100.0, "top": 1000.0, "hold_s": 1.0, "cycles": 1}  # 0..1000..100 px/s, 20 s
QUICK_PROFILE = {"step": 500.0, "top": 1000.0, "hold_s": 0.5, "cycles": 1}  # 0, 500, 1000, 500: 2 s
SATURATION_PX_S = 700.0
OFFSETS_PX = [-4, -2, 0, 2, 4]  # lateral track offsets, input px (2 px = one filter-map cell)
PAPER_SEGMENT_WEIGHT = 0.45
_PROGRAMS: dict = {}


def _program(rf: int, backend: str, segment_weight: float | None):
    if segment_weight is None or abs(segment_weight - PAPER_SEGMENT_WEIGHT) < 1e-12:
        return program_for(rf, 30.0, backend)
    key = (rf, backend, round(float(segment_weight), 6))
    if key not in _PROGRAMS:
        from backends import compile
        from pinball_model import build_pinball

        _PROGRAMS[key] = compile(build_pinball(rf_size=rf, segment_weight=float(segment_weight)), backend)
    return _PROGRAMS[key]


def _shift_axis(direction: int) -> str:
    """The image axis a lateral track offset moves along: y for horizontal motion, x otherwise."""
    return "y" if direction % 180 == 0 else "x"


def _run(direction: int, profile, rf: int, dt_ms: float, backend: str = "torch", n_evt: int = 500,
         timing: str = "release", offset_px: int = 0, segment_weight: float | None = None, seed: int = 0) -> dict:
    """One line run: camera events (shifted ``offset_px`` across the track), AECP packages, the network."""
    traj = {"trajectory": "line", "direction_deg": float(direction), "profile": profile}
    ev, gt, dur_s = record_events(traj, seed)
    if offset_px:
        ax = _shift_axis(direction)
        a = ev[ax].astype(np.int64) + int(offset_px)
        keep = (a >= 0) & (a < 128)
        ev = ev[keep].copy()
        ev[ax] = a[keep]
    rec, pk, n_steps = network_run(ev, dur_s, _program(rf, backend, segment_weight), dt_ms, n_evt, timing)
    return {"rec": rec, "pk": pk, "gt": gt, "dur_ms": dur_s * 1000.0, "n_steps": n_steps, "rf": rf,
            "offset_px": int(offset_px), "direction": int(direction)}


def _truth_of(gt, a_ms, b_ms) -> dict:
    t = truth_over(gt, a_ms, b_ms)
    return {"speed": t["speed"], "const": t["const"], "in_view": t["in_view"]}


def _package_windows(run: dict) -> dict:
    """Our current definition: one window per package, from its release to the next one's; truth over the
    package's own accumulation interval."""
    pk = run["pk"]
    edges = release_edges(pk, run["n_steps"])
    wta, ds = wta_counts_by_window(run["rec"], edges), ds_counts_by_window(run["rec"], edges)
    tr = _truth_of(run["gt"], np.array([p.t_start_us / 1000.0 for p in pk]), np.array([p.t_end_us / 1000.0 for p in pk]))
    return {"wta": wta, "ds": ds, "len_ms": np.diff(edges).astype(np.float64), **tr,
            "pk_ms": np.array([p.duration_ms for p in pk]), "n_events": np.array([len(p) for p in pk])}


def _fixed_windows(run: dict, bin_ms: float, lookback_ms: float) -> dict:
    """Fixed bins of ``bin_ms`` over the run; truth over [start - lookback, end) (the packages that feed the
    bin were accumulated up to one ΔT before it): ``package_windows.fixed_bins``."""
    b = fixed_bins(run["rec"], run["gt"], run["dur_ms"], bin_ms, lookback_ms)
    return {"wta": b["wta"], "ds": b["ds"], "len_ms": (b["w1"] - b["w0"]).astype(np.float64), "speed": b["speed"],
            "const": b["const"], "in_view": b["in_view"]}


def _r(win: dict, rf: int, vmax: float | None = None) -> tuple[float, int, np.ndarray, np.ndarray]:
    """Pearson r (z-scored, as ``run_speed_cell``) of winner MFR vs speed over windows in view, speed
    constant, non-empty; optionally speeds <= ``vmax``."""
    m = winning_mfrs(win["wta"], win["ds"], ds_sizes_for(rf), np.zeros_like(win["len_ms"]), win["len_ms"])
    ok = win["in_view"] & win["const"] & (win["len_ms"] > 0)
    if vmax is not None:
        ok &= win["speed"] <= vmax + 1e-9
    return regression_metrics(m[ok], win["speed"][ok])["r"], int(ok.sum()), m[ok], win["speed"][ok]


# ====================================================================== speed cells
def run_speed_departure(cell: dict) -> dict:
    d, rf, dt = int(cell["direction"]), int(cell["rf"]), float(cell["dt_ms"])
    be, prof = cell.get("backend", "torch"), cell.get("profile")
    base = _run(d, prof, rf, dt, be, int(cell.get("n_evt", 500)))
    pw = _package_windows(base)
    fw = _fixed_windows(base, dt, dt)
    f100 = _fixed_windows(base, 100.0, dt)
    variants = {}
    for name, win, vmax in (("package", pw, None), ("package_le700", pw, SATURATION_PX_S),
                            ("fixed_dt", fw, None), ("fixed_dt_le700", fw, SATURATION_PX_S),
                            ("fixed_100ms", f100, None)):
        r, n, _, _ = _r(win, rf, vmax)
        variants[name] = {"r": rounded(r, 4), "n": n}
    for name, kw in (("no_cap", {"n_evt": 10 ** 9}), ("original_timing", {"timing": "original"})):
        run = _run(d, prof, rf, dt, be, **{"n_evt": int(cell.get("n_evt", 500)), **kw})
        r, n, _, _ = _r(_package_windows(run), rf)
        rf_, nf_, _, _ = _r(_fixed_windows(run, dt, dt), rf)
        variants[name] = {"r": rounded(r, 4), "n": n}
        variants[name + "_fixed_dt"] = {"r": rounded(rf_, 4), "n": nf_}
    # per speed: package length, count-closed share, packages/s, MFR per definition
    _, _, mp, vp = _r(pw, rf)
    _, _, mf, vf = _r(fw, rf)
    ok = pw["in_view"] & pw["const"]
    per = {}
    for s in np.unique(np.round(pw["speed"][ok], 1)):
        sel = ok & (np.round(pw["speed"], 1) == s)
        span_s = float(pw["pk_ms"][sel].sum()) / 1000.0
        sp_ = np.round(vp, 1) == s
        sf_ = np.round(vf, 1) == s
        per[f"{s:g}"] = {"pk_ms": rounded(pw["pk_ms"][sel].mean(), 2),
                         "count_closed": rounded((pw["n_events"][sel] >= int(cell.get("n_evt", 500))).mean(), 3),
                         "pk_per_s": rounded(sel.sum() / span_s if span_s > 0 else float("nan"), 1),
                         "n_pk": int(sel.sum()),
                         "mfr_pkg": rounded(mp[sp_].mean() if sp_.any() else float("nan"), 3),
                         "mfr_fixed": rounded(mf[sf_].mean() if sf_.any() else float("nan"), 3),
                         "std_z_pkg": rounded(zscore(mp)[sp_].std() if sp_.any() else float("nan"), 4),
                         "std_z_fixed": rounded(zscore(mf)[sf_].std() if sf_.any() else float("nan"), 4)}
    return {"kind": "speed", "direction": d, "rf": rf, "dt_ms": dt, "variants": variants, "per_speed": per}


# ====================================================================== RF cells
def _segment_profile(run: dict) -> dict | None:
    """For straight motion: filter-map spikes (drive) and segment-map spikes per cell per passage in the
    segment row the track runs along and in the rows either side of it ("minus": lower index, i.e. up/left)."""
    from pinball_model.builder import segment_geometry

    d, rf = run["direction"], run["rf"]
    if d % 90:
        return None
    n_seg, (pb, _) = segment_geometry(64, rf)
    rec = run["rec"]
    ft, fi = rec.spikes["filter_map"]
    st, si = rec.spikes["segment_map"]
    # perpendicular coordinate of each spike (segment rows for horizontal motion, columns for vertical)
    horiz = d % 180 == 0
    f_perp = ((fi // 64) if horiz else (fi % 64)) + pb
    f_perp //= rf
    s_perp = (si // n_seg) if horiz else (si % n_seg)
    # track position, filter-map cells: ball centre (sim px 128) -> input px 63.5 (+offset) -> filter /2
    centre_f = (FIELD / 2.0 * 0.5 - 0.5 + run["offset_px"]) / 2.0
    main = int(np.floor((centre_f + 0.5 + pb) / rf))  # filter cell k spans [k - 0.5, k + 0.5)
    gt = run["gt"]
    inside = (gt["x"] >= 0) & (gt["x"] <= FIELD) & (gt["y"] >= 0) & (gt["y"] <= FIELD) & (gt["speed"] > 0)
    passages = int(np.sum(inside[1:] & ~inside[:-1]) + int(inside[0])) or 1
    out = {"main_row": main, "passages": passages, "centre_in_cell": rounded((centre_f + 0.5 + pb) / rf - main, 3)}
    for name, k in (("minus", main - 1), ("main", main), ("plus", main + 1)):
        out[f"filter_{name}"] = rounded(np.sum(f_perp == k) / n_seg / passages, 3)
        out[f"segment_{name}"] = rounded(np.sum(s_perp == k) / n_seg / passages, 3)
    return out


def run_rf_departure(cell: dict) -> dict:
    d, rf, dt = int(cell["direction"]), int(cell["rf"]), float(cell.get("dt_ms", 16.7))
    sw = float(cell.get("segment_weight", PAPER_SEGMENT_WEIGHT))
    run = _run(d, cell.get("profile"), rf, dt, cell.get("backend", "torch"), int(cell.get("n_evt", 500)),
               offset_px=int(cell.get("offset_px", 0)), segment_weight=sw)
    w = _package_windows(run)
    scored = w["in_view"] & (w["speed"] > 0) & (w["len_ms"] > 0)
    dec = coarse_directions(w["wta"], w["ds"])[scored]
    n = int(scored.sum())
    delta = (dec - d) % 360

    def share(mask):
        return rounded(100.0 * mask.sum() / n if n else float("nan"), 2)

    sp = np.round(w["speed"][scored] / 100.0) * 100.0
    per_speed = {f"{s:g}": [int((sp == s).sum()), int(((sp == s) & (dec == d)).sum())] for s in np.unique(sp)}
    return {"kind": "rf", "direction": d, "rf": rf, "dt_ms": dt, "offset_px": int(cell.get("offset_px", 0)),
            "segment_weight": sw, "n_scored": n, "accuracy": share(dec == d),
            "perpendicular": share((dec >= 0) & ((delta == 90) | (delta == 270))),
            "perp_plus90": share((dec >= 0) & (delta == 90)), "perp_minus90": share((dec >= 0) & (delta == 270)),
            "neighbour45": share((dec >= 0) & ((delta == 45) | (delta == 315))),
            "opposite": share((dec >= 0) & (delta == 180)), "other": share((dec >= 0) & ((delta == 135) | (delta == 225))),
            "silent": share(dec < 0),
            "confusion": {str(int(k)): int((dec == k).sum()) for k in [-1] + list(WTA_DIRECTIONS)},
            "per_speed": per_speed,
            "segment_spikes": int(len(run["rec"].times("segment_map"))),
            "ds_spikes": int(sum(len(run["rec"].times(ds_name(a))) for a in WTA_DIRECTIONS)),
            "profile_rows": _segment_profile(run)}


def run_cell(cell: dict) -> dict:
    return run_speed_departure(cell) if cell["kind"] == "speed" else run_rf_departure(cell)


def cells(quick: bool, backend: str) -> list[dict]:
    be = backend or "torch"
    if quick:
        prof = QUICK_PROFILE
        speed = [{"kind": "speed", "direction": 0, "rf": 3, "dt_ms": dt, "profile": prof, "backend": be}
                 for dt in (16.7, 100.0)]
        rf = [{"kind": "rf", "direction": 0, "rf": r, "dt_ms": 16.7, "offset_px": o, "profile": prof,
               "segment_weight": PAPER_SEGMENT_WEIGHT, "backend": be} for r in (3, 5) for o in (0, 2)]
        rf += [{"kind": "rf", "direction": 0, "rf": 5, "dt_ms": 16.7, "offset_px": 0, "profile": prof,
                "segment_weight": round(PAPER_SEGMENT_WEIGHT * 9 / 25, 4), "backend": be}]
        return speed + rf
    prof = FULL_PROFILE
    dirs = [0, 45, 90, 135]  # the other four mirror these
    speed = [{"kind": "speed", "direction": d, "rf": 3, "dt_ms": dt, "profile": prof, "backend": be}
             for dt in P.DT_MS for d in dirs]
    rf = [{"kind": "rf", "direction": d, "rf": r, "dt_ms": 16.7, "offset_px": o, "profile": prof,
           "segment_weight": PAPER_SEGMENT_WEIGHT, "backend": be} for r in (3, 5) for d in dirs for o in OFFSETS_PX]
    rf += [{"kind": "rf", "direction": d, "rf": 5, "dt_ms": 16.7, "offset_px": 0, "profile": prof,
            "segment_weight": round(PAPER_SEGMENT_WEIGHT * 9 / 25, 4), "backend": be} for d in dirs]
    rf += [{"kind": "rf", "direction": d, "rf": r, "dt_ms": 16.7, "offset_px": o, "profile": prof,
            "segment_weight": 0.75, "backend": be} for r in (3, 5) for d in dirs for o in OFFSETS_PX]
    return speed + rf


# ====================================================================== report
def _fmt(x, nd=3):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


VARIANT_LABEL = {
    "package": "package windows (ours now)",
    "package_le700": "package windows, speeds ≤ 700",
    "fixed_dt": "fixed ΔT bins",
    "fixed_dt_le700": "fixed ΔT bins, speeds ≤ 700",
    "fixed_100ms": "fixed 100 ms bins",
    "no_cap": "N_evt cap removed, package windows",
    "no_cap_fixed_dt": "N_evt cap removed, fixed ΔT bins",
    "original_timing": "camera timestamps, package windows",
    "original_timing_fixed_dt": "camera timestamps, fixed ΔT bins",
}


def _trend(vals: list[float]) -> str:
    if len(vals) < 2 or not all(np.isfinite(vals)):
        return "n/a"
    return "rises" if vals[-1] > vals[0] else "falls"


def r_by_definition(rows: list[dict]) -> tuple[list[float], list[str], dict]:
    """(ΔT values, the window definitions measured, {(ΔT, definition): mean over directions of r})."""
    dts = sorted({r["dt_ms"] for r in rows})
    names = [k for k in VARIANT_LABEL if k in rows[0]["variants"]]
    r_by = {(dt, k): finite_mean([r["variants"][k]["r"] for r in rows if r["dt_ms"] == dt])
            for dt in dts for k in names}
    return dts, names, r_by


def r_table(rf: int, dts: list[float], names: list[str], r_by: dict) -> list[dict]:
    """r per window definition and ΔT, with its trend, and the paper's row."""
    table = []
    for k in names:
        row = {"definition": VARIANT_LABEL[k]}
        for dt in dts:
            row[f"r ΔT {dt:g}"] = round(r_by[(dt, k)], 3)
        row["trend"] = _trend([r_by[(dt, k)] for dt in dts])
        table.append(row)
    table.append({"definition": f"paper (RF {rf}x{rf})", **{f"r ΔT {dt:g}": P.paper_speed("r", rf, dt) for dt in dts},
                  "trend": _trend([P.paper_speed("r", rf, dt) or float("nan") for dt in dts])})
    return table


def _speeds(rows: list[dict]) -> list[float]:
    return sorted({float(s) for r in rows for s in r["per_speed"]})


def per_speed_table(rows: list[dict], dts: list[float]) -> list[dict]:
    """Per ΔT and speed, over directions: package length, count-closed share, packages/s, MFR."""
    per = []
    for dt in dts:
        rs = [r for r in rows if r["dt_ms"] == dt]
        for s in _speeds(rows):
            vals = [r["per_speed"].get(f"{s:g}") for r in rs]
            vals = [v for v in vals if v]
            if not vals:
                continue
            per.append({"dt_ms": dt, "speed": s, "n_pk": int(sum(v["n_pk"] for v in vals)),
                        **{k: round(finite_mean([v[k] for v in vals]), 3) for k in
                           ("pk_ms", "count_closed", "pk_per_s", "mfr_pkg", "mfr_fixed", "std_z_pkg", "std_z_fixed")}})
    return per


def draw_windows_and_mfr(per: list[dict], dts: list[float], path: Path) -> None:
    """``per_speed_table``'s package length, winner MFR and packages per second against speed, one line per ΔT."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
    for dt in dts:
        pr = [p for p in per if p["dt_ms"] == dt]
        ss = [p["speed"] for p in pr]
        axes[0].plot(ss, [p["pk_ms"] for p in pr], "o-", ms=3, label=f"ΔT {dt:g} ms")
        axes[1].plot(ss, [p["mfr_pkg"] for p in pr], "o-", ms=3, label=f"package, ΔT {dt:g}")
        axes[1].plot(ss, [p["mfr_fixed"] for p in pr], "x--", ms=3, label=f"fixed ΔT bin, ΔT {dt:g}")
        axes[2].plot(ss, [p["pk_per_s"] for p in pr], "o-", ms=3, label=f"ΔT {dt:g} ms")
    for dt in dts:
        axes[0].axhline(dt, color="grey", lw=0.5, ls=":")
    axes[0].set_ylabel("package length (ms)")
    axes[1].set_ylabel("winner MFR (Hz/neuron)")
    axes[1].axvline(SATURATION_PX_S, color="grey", lw=0.5, ls=":")
    axes[2].set_ylabel("packages per second")
    for ax in axes:
        ax.set_xlabel("speed (px/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    save_figure(fig, path, 110)


def _report_speed(rows: list[dict], out_dir: Path) -> list[str]:
    if not rows:
        return []
    rf = rows[0]["rf"]
    dts, names, r_by = r_by_definition(rows)
    md_r = write_table(r_table(rf, dts, names, r_by), out_dir / "r_vs_dt",
                       ["definition"] + [f"r ΔT {dt:g}" for dt in dts] + ["trend"])
    speeds = _speeds(rows)
    per = per_speed_table(rows, dts)
    md_per = write_table(per, out_dir / "windows_and_mfr_vs_speed",
                         ["dt_ms", "speed", "n_pk", "pk_ms", "count_closed", "pk_per_s", "mfr_pkg", "mfr_fixed",
                          "std_z_pkg", "std_z_fixed"])
    draw_windows_and_mfr(per, dts, out_dir / "windows_and_mfr_vs_speed.png")
    # the answer, from the numbers
    def at(dt, s, k):
        hit = [p[k] for p in per if p["dt_ms"] == dt and p["speed"] == s]
        return hit[0] if hit else float("nan")

    binds = {}
    for dt in dts:
        hit = [p["speed"] for p in per if p["dt_ms"] == dt and p["speed"] > 0 and p["count_closed"] >= 0.5]
        binds[dt] = min(hit) if hit else None
    top = max(speeds)
    low = [s for s in speeds if 0 < s <= SATURATION_PX_S]
    sat = []
    for dt in dts:
        lo_slope = (at(dt, SATURATION_PX_S, "mfr_pkg") - at(dt, min(low), "mfr_pkg")) / max(SATURATION_PX_S - min(low), 1)
        hi_slope = (at(dt, top, "mfr_pkg") - at(dt, SATURATION_PX_S, "mfr_pkg")) / max(top - SATURATION_PX_S, 1)
        sat.append((dt, lo_slope, hi_slope))
    pk_trend = _trend([r_by[(dt, "package")] for dt in dts])
    fx_trend = _trend([r_by[(dt, "fixed_dt")] for dt in dts])
    le_trend = _trend([r_by[(dt, "package_le700")] for dt in dts])
    fast = {}
    for dt in dts:
        n_all = sum(p["n_pk"] for p in per if p["dt_ms"] == dt)
        fast[dt] = 100.0 * sum(p["n_pk"] for p in per if p["dt_ms"] == dt and p["speed"] > SATURATION_PX_S) / max(n_all, 1)
    dt0, dt1 = dts[0], dts[-1]
    bind_txt = "; ".join(f"ΔT {dt:g} ms: from {binds[dt]:g} px/s" if binds[dt] is not None else f"ΔT {dt:g} ms: never"
                         for dt in dts)
    answer = (
        f"**Answer (r vs ΔT).** With our package windows r {pk_trend} from {_fmt(r_by[(dt0, 'package')])} to "
        f"{_fmt(r_by[(dt1, 'package')])} between ΔT {dt0:g} and {dt1:g} ms; scored on the same network output in "
        f"fixed ΔT bins it {fx_trend} ({_fmt(r_by[(dt0, 'fixed_dt')])} → {_fmt(r_by[(dt1, 'fixed_dt')])}), and "
        f"restricted to speeds ≤ {SATURATION_PX_S:g} px/s the package-window r {le_trend} "
        f"({_fmt(r_by[(dt0, 'package_le700')])} → {_fmt(r_by[(dt1, 'package_le700')])}). The N_evt = 500 cap closes "
        f"most packages (count-closed share ≥ 50 %) {bind_txt}; at {top:g} px/s packages last "
        + ", ".join(f"{_fmt(at(dt, top, 'pk_ms'), 1)} ms (ΔT {dt:g})" for dt in dts)
        + ", so above the binding speed ΔT no longer sets the window. What ΔT still changes is the sample: the "
        f"share of scored windows at speeds above {SATURATION_PX_S:g} px/s is "
        + ", ".join(f"{_fmt(fast[dt], 1)} % (ΔT {dt:g})" for dt in dts)
        + " (slow windows lengthen to ΔT, fast ones stay count-closed), so the longer ΔT, the more the pooled "
        "regression is weighted towards the fast windows. "
        "There the winner MFR saturates: its slope (Hz per px/s) below/above "
        f"{SATURATION_PX_S:g} px/s is " + ", ".join(f"{_fmt(lo, 4)}/{_fmt(hi, 4)} (ΔT {dt:g})" for dt, lo, hi in sat)
        + f"; the ratio above/below is {_fmt(min(hi / lo for _, lo, hi in sat), 2)}–{_fmt(max(hi / lo for _, lo, hi in sat), 2)} "
        "over the ΔT values, i.e. the same at every ΔT: saturation lowers r everywhere but does not make it depend on "
        "ΔT (and the ≤ 700 px/s row keeps the package-window trend)"
        + f". Removing the cap (pure ΔT packages) gives package-window r "
        + ", ".join(f"{_fmt(r_by[(dt, 'no_cap')])}" for dt in dts)
        + f" ({_trend([r_by[(dt, 'no_cap')] for dt in dts])} with ΔT: a released package delivers all its events in "
        "one step, so long packages erase the within-package timing the TDEs need); camera timestamps instead of "
        "release stamping give " + ", ".join(f"{_fmt(r_by[(dt, 'original_timing')])}" for dt in dts)
        + f" ({_trend([r_by[(dt, 'original_timing')] for dt in dts])}). The paper accumulates spikes 'over each ΔT "
        "window' and credits its rising r to 'longer temporal integration', i.e. fixed ΔT bins; "
        + (f"that definition reproduces its trend here ({fx_trend}), so the falling trend is ours: our per-package "
           "window definition, not the network." if fx_trend == "rises" and pk_trend == "falls" else
           f"that definition does not change the trend here ({fx_trend}), so the window definition is not the cause."))
    return ["#### Speed estimation: r vs ΔT", "",
            f"RF {rf}x{rf}, directions {sorted({r['direction'] for r in rows})}, profile "
            f"{rows[0].get('profile', '')}; mean of the per-direction r (z-scored MFR vs speed, windows in view with "
            "constant speed, silent windows MFR 0). Every row but the last two pairs scores the same network run.", "",
            md_r, "", "Per speed (mean over directions): package length, share closed by the 500-event cap, packages "
            "per second, winner MFR per package window and per fixed ΔT bin, std of the z-scored MFR:", "",
            md_per, "", "![windows and MFR vs speed](windows_and_mfr_vs_speed.png)", "", answer, ""]


def _accuracy(base: list[dict], rf: int, o=None, d=None) -> float:
    """Mean accuracy of the RF-``rf`` rows, at offset ``o`` and direction ``d`` when given."""
    return finite_mean([r["accuracy"] for r in base if r["rf"] == rf and (o is None or r["offset_px"] == o)
                        and (d is None or r["direction"] == d)])


def _classes(dirs: list[int]) -> tuple[tuple[str, list[int]], ...]:
    return ("straight", [d for d in dirs if d % 90 == 0]), ("diagonal", [d for d in dirs if d % 90])


def offset_table(base: list[dict], rfs: list[int], offs: list[int], dt: float) -> list[dict]:
    """Accuracy per RF and lateral track offset, beside the paper's."""
    t1 = []
    for rf in rfs:
        row = {"rf": f"{rf}x{rf}", **{f"offset {o:+d}": round(_accuracy(base, rf, o), 2) for o in offs}}
        row["mean over offsets"] = round(_accuracy(base, rf), 2)
        by_offset = [_accuracy(base, rf, o) for o in offs]
        row["min–max"] = f"{min(by_offset):.1f}–{max(by_offset):.1f}"
        row["paper"] = P.DIRECTION_ACCURACY.get(dt, {}).get(rf)
        t1.append(row)
    return t1


CONFUSION_KEYS = ("accuracy", "perpendicular", "neighbour45", "opposite", "other", "silent")


def confusion_split_table(base: list[dict], rfs: list[int], dirs: list[int]) -> list[dict]:
    """Where the misses go, per RF x direction class (offset-averaged)."""
    t2 = []
    for rf in rfs:
        for cls, ds_ in _classes(dirs):
            rs = [r for r in base if r["rf"] == rf and r["direction"] in ds_]
            if rs:
                t2.append({"rf": f"{rf}x{rf}", "directions": cls,
                           **{k: round(finite_mean([r[k] for r in rs]), 2) for k in CONFUSION_KEYS}})
    return t2


def segment_rows_table(base: list[dict], rfs: list[int], offs: list[int]) -> list[dict]:
    """Segment drive per row (straight directions, per offset), and the asymmetries of drive and confusion."""
    t3 = []
    for rf in rfs:
        for o in offs:
            rs = [r for r in base if r["rf"] == rf and r["offset_px"] == o and r["profile_rows"]]
            if not rs:
                continue
            pr = [r["profile_rows"] for r in rs]
            fm, f0, fp = (finite_mean([p[f"filter_{k}"] for p in pr]) for k in ("minus", "main", "plus"))
            sm, s0, sp_ = (finite_mean([p[f"segment_{k}"] for p in pr]) for k in ("minus", "main", "plus"))
            asym = (fm - fp) / (fm + fp) if fm + fp > 0 else float("nan")
            # +90 from 0 deg is up (minus row), from 90 deg left (minus column); from 180 / 270 it points to "plus"
            cm_ = finite_mean([r["perp_plus90"] if r["direction"] in (0, 90) else r["perp_minus90"] for r in rs])
            cp_ = finite_mean([r["perp_minus90"] if r["direction"] in (0, 90) else r["perp_plus90"] for r in rs])
            casym = (cm_ - cp_) / (cm_ + cp_) if cm_ + cp_ > 0 else float("nan")
            t3.append({"rf": f"{rf}x{rf}", "offset_px": o,
                       "centre_in_cell": round(finite_mean([p["centre_in_cell"] for p in pr]), 2),
                       "filter_minus": round(fm, 1), "filter_main": round(f0, 1), "filter_plus": round(fp, 1),
                       "segment_minus": round(sm, 2), "segment_main": round(s0, 2), "segment_plus": round(sp_, 2),
                       "drive_asym": round(asym, 3), "perp_confusion_%": round(cm_ + cp_, 2),
                       "confusion_asym": round(casym, 3) if np.isfinite(casym) else None})
    return t3


def segment_weight_table(rows: list[dict], rfs: list[int]) -> list[dict]:
    """Per (RF, segment weight): accuracy at offset 0 and averaged over the offsets run, and the split."""
    t4 = []
    for rf_ in rfs:
        for sw in sorted({r["segment_weight"] for r in rows if r["rf"] == rf_}):
            rs = [r for r in rows if r["rf"] == rf_ and abs(r["segment_weight"] - sw) < 1e-9]
            r0 = [r for r in rs if r["offset_px"] == 0]
            t4.append({"rf": f"{rf_}x{rf_}", "segment_weight": sw, "directions": len({r["direction"] for r in rs}),
                       "offsets": len({r["offset_px"] for r in rs}),
                       "accuracy_offset0": round(finite_mean([r["accuracy"] for r in r0]), 2),
                       "accuracy_all_offsets": round(finite_mean([r["accuracy"] for r in rs]), 2),
                       "straight": round(finite_mean([r["accuracy"] for r in rs if r["direction"] % 90 == 0]), 2),
                       "diagonal": round(finite_mean([r["accuracy"] for r in rs if r["direction"] % 90]), 2),
                       "perpendicular": round(finite_mean([r["perpendicular"] for r in rs]), 2),
                       "neighbour45": round(finite_mean([r["neighbour45"] for r in rs]), 2),
                       "segment_spikes": int(finite_mean([r["segment_spikes"] for r in r0 or rs]))})
    return t4


def accuracy_vs_offset(base: list[dict], rfs: list[int], offs: list[int], dirs: list[int]) -> list[tuple]:
    """Per RF and direction class: (label, line style, the class's mean accuracy at each offset)."""
    return [(f"RF {rf}, {cls}", "o-" if cls == "straight" else "x--",
             [finite_mean([_accuracy(base, rf, o, d) for d in ds_]) for o in offs])
            for rf in rfs for cls, ds_ in _classes(dirs) if ds_]


def draw_accuracy_vs_offset(curves: list[tuple], offs: list[int], dt: float, path: Path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for label, style, ys in curves:
        ax.plot(offs, ys, style, label=label)
    ax.set_xlabel("lateral track offset (input px)")
    ax.set_ylabel(f"direction accuracy (%), ΔT {dt:g} ms")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(fig, path, 110)


def _report_rf(rows: list[dict], out_dir: Path) -> list[str]:
    if not rows:
        return []
    base = [r for r in rows if abs(r["segment_weight"] - PAPER_SEGMENT_WEIGHT) < 1e-9]
    rfs = sorted({r["rf"] for r in base})
    offs = sorted({r["offset_px"] for r in base})
    dirs = sorted({r["direction"] for r in base})
    dt = base[0]["dt_ms"]

    def acc(rf, o=None):
        return _accuracy(base, rf, o)

    md1 = write_table(offset_table(base, rfs, offs, dt), out_dir / "rf_accuracy_vs_offset",
                      ["rf"] + [f"offset {o:+d}" for o in offs] + ["mean over offsets", "min–max", "paper"])
    t2 = confusion_split_table(base, rfs, dirs)
    md2 = write_table(t2, out_dir / "rf_confusion_split", ["rf", "directions", *CONFUSION_KEYS])
    t3 = segment_rows_table(base, rfs, offs)
    md3 = write_table(t3, out_dir / "rf_segment_rows",
                      ["rf", "offset_px", "centre_in_cell", "filter_minus", "filter_main", "filter_plus",
                       "segment_minus", "segment_main", "segment_plus", "drive_asym", "perp_confusion_%",
                       "confusion_asym"])
    t4 = segment_weight_table(rows, rfs)
    md4 = write_table(t4, out_dir / "rf_segment_weight",
                      ["rf", "segment_weight", "directions", "offsets", "accuracy_offset0", "accuracy_all_offsets",
                       "straight", "diagonal", "perpendicular", "neighbour45", "segment_spikes"])
    draw_accuracy_vs_offset(accuracy_vs_offset(base, rfs, offs, dirs), offs, dt, out_dir / "rf_accuracy_vs_offset.png")
    # the answer, from the numbers
    big, small = max(rfs), min(rfs)
    st = {(rf, c): next((t for t in t2 if t["rf"] == f"{rf}x{rf}" and t["directions"] == c), None)
          for rf in rfs for c in ("straight", "diagonal")}
    rows3 = [t for t in t3 if t["rf"] == f"{big}x{big}" and t["confusion_asym"] is not None]
    corr = (float(np.corrcoef([t["drive_asym"] for t in rows3], [t["confusion_asym"] for t in rows3])[0, 1])
            if len(rows3) > 2 else float("nan"))
    sw_txt = "; ".join(f"RF {t['rf']}, w = {t['segment_weight']:g}: {t['accuracy_offset0']:.1f} % at offset 0, "
                       f"{t['accuracy_all_offsets']:.1f} % over {t['offsets']} offsets (straight {t['straight']:.1f}, "
                       f"diagonal {t['diagonal']:.1f})" for t in t4)
    full_w = {(t["rf"], t["segment_weight"]): t["accuracy_all_offsets"] for t in t4 if t["offsets"] == len(offs)}
    best_w = max((k for k in full_w if k[0] == f"{big}x{big}"), key=lambda k: full_w[k], default=None)
    w_cures = bool(best_w and abs(best_w[1] - PAPER_SEGMENT_WEIGHT) > 1e-9
                   and full_w[best_w] > full_w.get((f"{big}x{big}", PAPER_SEGMENT_WEIGHT), np.inf) + 1.0)
    small_same = (best_w is not None and (f"{small}x{small}", best_w[1]) in full_w
                  and full_w[(f"{small}x{small}", best_w[1])] > full_w.get((f"{small}x{small}", PAPER_SEGMENT_WEIGHT), np.inf))
    p_big = P.DIRECTION_ACCURACY.get(dt, {}).get(big)
    spread = {rf: max(acc(rf, o) for o in offs) - min(acc(rf, o) for o in offs) for rf in rfs}
    s_big, s_small = st[(big, "straight")], st[(small, "straight")]
    answer = [
        f"**Answer (RF {big}x{big}).** Averaged over {len(dirs)} directions and {len(offs)} lateral track offsets, "
        f"RF {big} scores {acc(big):.1f} % and RF {small} {acc(small):.1f} % (paper: "
        f"{P.DIRECTION_ACCURACY.get(dt, {}).get(big)} / {P.DIRECTION_ACCURACY.get(dt, {}).get(small)} %). "
        f"The RF {big} accuracy depends on where the track runs in the RF grid: it spans {spread[big]:.1f} pp over "
        f"the offsets, against {spread[small]:.1f} pp at RF {small}."]
    d_big, d_small = st[(big, "diagonal")], st[(small, "diagonal")]
    if d_big and d_small:
        answer.append(
            f" Diagonal directions: {d_small['accuracy']:.1f} → {d_big['accuracy']:.1f} %, their misses going into the "
            f"neighbouring straight populations ({d_small['neighbour45']:.1f} → {d_big['neighbour45']:.1f} % of windows).")
    if s_big and s_small:
        answer.append(
            f" Straight directions: {s_small['accuracy']:.1f} → {s_big['accuracy']:.1f} %, their misses going into the *perpendicular* populations ({s_small['perpendicular']:.1f} → {s_big['perpendicular']:.1f} "
            f"% of windows), not into neighbouring diagonals ({s_small['neighbour45']:.1f} → {s_big['neighbour45']:.1f} %) "
            f"or the opposite direction ({s_small['opposite']:.1f} → {s_big['opposite']:.1f} %).")
    answer.append(
        f" Mechanism: the ball (radius 15 sim px = 3.75 filter-map cells, diameter ≈ 7.5 cells) covers about "
        f"{7.5 / small:.1f} RF {small} cells but only {7.5 / big:.1f} RF {big} cells across the track, so at RF {big} "
        "the flanking rows get a partial, unequal drive (table above: filter-map spikes per flank cell per passage); "
        "the weakly driven flank fires later than the track row, and the TDE pairing the two reads that order as "
        "motion across the track. Correlation between the drive asymmetry and the sign of the perpendicular "
        f"confusion across RF {big} offsets: {_fmt(corr, 2)}"
        + (" (the confusion points to the more strongly driven flank)." if np.isfinite(corr) and corr > 0.5 else
           " (too weak to support that mechanism)." if np.isfinite(corr) else ".")
        + f" Segment weight ({sw_txt}; the paper's {PAPER_SEGMENT_WEIGHT:g} per filter cell is shared by all RFs): "
        + (f"w = {best_w[1]:g} lifts RF {big} to {full_w[best_w]:.1f} % over all offsets, so the segment drive is "
           "part of the cause; but it is not an RF-size scaling ("
           + ("the same weight lifts RF " + str(small) + " too, and 1/RF² scaling makes RF " + str(big) + " worse)"
              if small_same else "1/RF² scaling makes it worse)") + ": it trades straight against diagonal "
           "windows (low weight: diagonals collapse into the neighbouring straight populations)." if w_cures else
           "no tried weight beats it by more than 1 pp, so over- or under-drive of the segment cells is not the "
           "cause (scaling it by 9/25 = 1/RF² relative to RF 3 makes RF 5 worse).")
        + f" The remaining cause is geometric (ball size vs RF, and the track's phase in the RF grid, which the paper "
        f"does not report). Ours to fix is the measurement: every track runs through the field centre, one fixed "
        f"phase per RF; at offset 0 RF {big} scores {acc(big, 0):.1f} %, averaged over offsets {acc(big):.1f} % "
        f"(paper {p_big} %).")
    return ["#### Direction accuracy: RF 5x5 vs RF 3x3", "",
            f"ΔT {dt:g} ms, directions {dirs}, lateral offsets {offs} input px (2 px = one filter-map cell; "
            "the events are shifted across the track), package windows scored as `run_direction_cell`.", "",
            md1, "", "Where the misses go (offset-averaged, % of scored windows):", "", md2, "",
            "Straight directions: filter-map spikes (drive) and segment-map spikes per cell per passage in the "
            "track's segment row (`main`) and the rows either side (`minus`: up/left, `plus`: down/right); "
            "`drive_asym` = (minus − plus)/(minus + plus) of the drive, `confusion_asym` the same of the perpendicular "
            "confusions (towards minus vs towards plus):", "", md3, "",
            "Segment weight (the paper's 0.45 per filter cell, 1/RF² scaled 0.45 x 9/25, and 0.75):", "", md4, "",
            "![accuracy vs offset](rf_accuracy_vs_offset.png)", "", "".join(answer), ""]


def report(rows: list[dict], out_dir: Path) -> str:
    out_dir = report_folder(out_dir)
    speed = [r for r in rows if r.get("kind") == "speed"]
    rf = [r for r in rows if r.get("kind") == "rf"]
    return "\n".join(["### Where we depart from the paper, and why", ""] + _report_speed(speed, out_dir)
                     + _report_rf(rf, out_dir))


DEPARTURES = register(Experiment("departures", "Where we depart from the paper, and why", cells, run_cell, report,
                                 order=29))

__all__ = ["DEPARTURES", "run_cell", "run_speed_departure", "run_rf_departure", "cells", "report"]
