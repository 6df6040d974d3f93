"""The scores that the experiments' cells and reports and the tuners (``experiments.tune``,
``experiments.loop_tune``) share, so that a number means the same wherever it is printed or optimised.

- windows of one run (``experiments.package_windows``): direction accuracy (``direction_metrics``), angle errors
  and the readout's lag (``angle_metrics``), the WTA's onset delays (``wta_onsets``);
- statistics: ``regression_metrics`` (the paper's normalised speed-estimation scores), ``zscore``, ``ang_diff``;
- the network's delays along its paths (``path_delays``, ``shortest_delay_ms``);
- closed-loop games: ``totals`` over runs, ``return_pct``.
"""

from __future__ import annotations

import numpy as np

from snn_graph.connectors import wrap_deg

from pinball_model.decode import WTA_DIRECTIONS, coarse_directions, readout_angles, winning_directions

from .reporting import rounded

TRANSIENT_MS = 100.0  # angle readout: windows before this are the network filling up


# ------------------------------------------------------------------ statistics
def ang_diff(a, b):
    """Unsigned angular distance (deg), elementwise."""
    return np.abs(wrap_deg(np.asarray(a) - np.asarray(b)))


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


# ------------------------------------------------------------------ windows of one run
def direction_metrics(w: dict, d: int) -> dict:
    """Direction scores of one line run's windows ``w`` (true direction ``d``), as ``run_direction_cell``
    reports them: per package window the coarse direction (``ds_wta`` argmax, DS argmax where the WTA is
    silent) against ``d``; scored windows have the ball inside the field and speed > 0, and silent windows
    count as wrong.

    Keys: accuracy (%), accuracy_decided (% of non-silent windows), accuracy_ds (% by DS-population argmax
    alone), silent (%), n_windows, n_scored, per_speed {speed (nearest 100 px/s): [n, correct]}, confusion
    {decoded: n}, position_error_px (median |filter-map centroid - ball centre|, input px), window_ms (mean
    decision window), events_per_package."""
    dec = coarse_directions(w["wta"], w["ds"])
    ds_only = winning_directions(w["ds"])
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
    return {"accuracy": rounded(100.0 * ok.mean() if n else float("nan"), 2),
            "accuracy_decided": rounded(100.0 * ok[decided].mean() if decided.any() else float("nan"), 2),
            "accuracy_ds": rounded(100.0 * (ds_only[scored] == d).mean() if n else float("nan"), 2),
            "silent": rounded(100.0 * (1.0 - decided.mean()) if n else float("nan"), 2),
            "n_windows": int(len(dec)), "n_scored": n, "per_speed": per_speed, "confusion": conf,
            "position_error_px": rounded(np.median(perr) if len(perr) else float("nan"), 2),
            "window_ms": rounded(np.mean(w["w1"] - w["w0"]), 2),
            "events_per_package": rounded(np.mean(w["n_events"]), 1)}


def angle_metrics(w: dict, transient_ms: float = TRANSIENT_MS, max_lag_ms: int = 200) -> dict:
    """Angle errors of one run's package windows (``simulate_windows`` with ``keep_raster``, or any dict with
    ``readout``, ``wta``, ``ds``, ``p0``, ``p1``, ``w0``, ``w1``, ``gt_dir`` per window and ``gt_dir_ms``
    every ms), windows after ``transient_ms``: mae_deg, median_deg (the readout's population-vector angle
    against the true direction over the package, non-silent windows), silent (%), coarse_mae_deg (the
    coarse direction), lag_ms and mae_at_lag_deg (error against the true direction ``lag_ms`` earlier, the
    lag that minimises it in 5 ms steps up to ``max_lag_ms``: the estimate's delay), lag_fine_ms and
    mae_at_lag_fine_deg (the same in 1 ms steps), active_neurons (mean number of readout neurons firing per
    window: the breadth of the response), n_windows."""
    ang = readout_angles(w["readout"])
    use = (w["p0"] >= transient_ms) & (w["w1"] > w["w0"])
    have = use & np.isfinite(ang)
    err = ang_diff(ang[have], w["gt_dir"][have])
    coarse = coarse_directions(w["wta"], w["ds"])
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
    return {"mae_deg": rounded(err.mean() if len(err) else float("nan"), 2),
            "median_deg": rounded(np.median(err) if len(err) else float("nan"), 2),
            "silent": rounded(100.0 * (1 - have.sum() / max(use.sum(), 1)), 2),
            "coarse_mae_deg": rounded(cerr.mean() if len(cerr) else float("nan"), 2),
            "lag_ms": int(best[0]), "mae_at_lag_deg": rounded(best[1], 2),
            "lag_fine_ms": int(fine[0]), "mae_at_lag_fine_deg": rounded(fine[1], 2),
            "active_neurons": rounded(((w["readout"][use] > 0).sum(axis=1)).mean() if use.any() else float("nan"),
                                      2),
            "n_windows": int(use.sum())}


def wta_onsets(w: dict, wta_steps: np.ndarray, quiet_ms: int = 50, within_ms: int = 100) -> list[int]:
    """Release -> first ds_wta spike delays (ms) of one run's package windows ``w``: a package showing the
    moving ball (in view, speed > 0, >= 20 events), released into a WTA silent for ``quiet_ms``, answered
    within ``within_ms``. ``wta_steps``: the sorted steps of every ds_wta spike."""
    moving = w["in_view"] & (w["speed"] > 0) & (w["w1"] > w["w0"]) & (w["n_events"] >= 20)
    out = []
    for a in w["w0"][moving]:
        k = np.searchsorted(wta_steps, a)
        if (k == 0 or wta_steps[k - 1] < a - quiet_ms) and k < len(wta_steps) and wta_steps[k] < a + within_ms:
            out.append(int(wta_steps[k] - a))
    return out


# ------------------------------------------------------------------ the network's delays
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


# ------------------------------------------------------------------ closed-loop games
def return_pct(hits: float, drains: float) -> float:
    """Of the ball's descents to the flippers, the share a hit sent back up (%): each descent ends in a hit
    or a drain, so hits / (hits + drains). Unlike hits per ball it does not grow with how long a ball may
    stay in play; the paper's balls all drain (100 per 100 episodes)."""
    return 100.0 * hits / (hits + drains) if hits + drains else 0.0


def totals(rows: list[dict]) -> dict:
    """Hits, actions per run; hit, miss and return rates; hits and actions per episode, over ``rows``."""
    tot = {k: sum(r[k] for r in rows) for k in ("hits", "misses", "actions", "episodes")}
    act, eps, n = tot["actions"], tot["episodes"], max(len(rows), 1)
    drains = sum(r.get("drains", r["episodes"]) for r in rows)
    return {"hits": tot["hits"] / n, "actions": act / n, "return_pct": return_pct(tot["hits"], drains),
            "hit_rate_pct": 100.0 * tot["hits"] / act if act else 0.0,
            "miss_rate_pct": 100.0 * tot["misses"] / act if act else 0.0,
            "hits_per_episode": tot["hits"] / eps if eps else 0.0,
            "actions_per_episode": act / eps if eps else 0.0, "episodes": eps, "runs": len(rows)}
