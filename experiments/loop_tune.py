"""Search for the closed loop's decoder and strike-policy settings beyond the paper (``LOOPS["tracked"]``).

``snn-pinball tune --stage loop`` runs it. The paper's loop takes the ball's direction from the angle
readout and its speed from two successive positions, predicts ``package + latency`` ahead and fires on
every entry of the prediction into the nominal strike region. On the paper's game that wastes most
actions (``docs/closed_loop.md``): the two-point velocity near the flippers is worse than no velocity at
all, and after a hit the lagging estimate sends the flipper up again at a ball that has already left.

The search is a declared grid (``LOOP_GRID``: every combination; no randomness, so a rerun gives the same
table) over the decoder's track length (``phi_source="track"``, ``track_n`` positions), the policy's
re-arming distance (``rearm_px``), the strike-region size and the prediction horizon, each candidate
playing the binary gate on the paper's game (``TUNE_SEEDS``: seeds the reproduction does not use, so its
runs are a held-out check). Winner: the largest hit rate among candidates with at least
``MIN_HITS_PER_BALL`` hits per ball (issue 15's goal), ties by hits per ball. The winner then plays the
reproduction's 10 runs x 100 balls (seeds 0..9) on the chosen network: ``validation`` in the result
(``--no-validate`` skips it: ``snn-pinball reproduce`` plays the same runs in its binary gate).
"""

from __future__ import annotations

import json
from pathlib import Path

from closed_loop.loop import LOOPS
from snn_graph.atomic import write_text
from snn_graph.cache import provenance

from .base import write_table
from .games import MAX_EPISODE_S
from .metrics import totals

LOOP_GRID: dict[str, list] = {
    "phi_source": ["track"],
    "track_n": [4, 5],
    "rearm_px": [0.0, 20.0, 40.0],
    "size": [4, 5],
    "horizon": ["paper", "apply"],
}
LOOP_GRID_QUICK: dict[str, list] = {"phi_source": ["track"], "track_n": [4], "rearm_px": [0.0, 20.0],
                                    "size": [5], "horizon": ["apply"]}
#: the paper's loop, scored beside the grid
PAPER_LOOP = LOOPS["paper"]
TUNE_SEEDS = (100,)
TUNE_BALLS = 30
MIN_HITS_PER_BALL = 0.8
VALIDATION_RUNS, VALIDATION_BALLS = 10, 100
COLUMNS = ["phi_source", "track_n", "rearm_px", "size", "horizon", "balls", "hit_rate_pct", "hits_per_episode",
           "actions_per_episode", "return_pct", "drains", "feasible"]


def candidates(spec: dict[str, list]) -> list[dict]:
    from .tune import grid

    return [PAPER_LOOP] + [c for c in grid(spec) if c != PAPER_LOOP]


def cells_for(settings: dict, seeds, balls: int, network: str, backend: str, max_episode_s: float) -> list[dict]:
    return [{"run": i, "seed": int(s), "episodes": int(balls), "backend": backend, "regime": "binary",
             "table": "upstream", "network": network, "max_episode_s": float(max_episode_s), **settings}
            for i, s in enumerate(seeds)]


def _play(cells: list[dict], workers: int, progress: bool, desc: str) -> list[dict]:
    """Every cell through the reproduction's binary-gate ``run_cell``, ``workers`` processes."""
    from .runner import _result, executor

    ex = executor(workers)
    try:
        futs = [ex.submit("binary_gate", c) for c in cells]
        it = ex.as_completed(futs)
        if progress:
            from tqdm import tqdm

            it = tqdm(it, total=len(futs), desc=desc, unit="run")
        out = [_result(f, ex)[0] for f in it]
    finally:
        ex.close()
    return out


def _row(settings: dict, rows: list[dict]) -> dict:
    t = totals(rows)
    drains = sum(r.get("drains", r["episodes"]) for r in rows)
    return {**settings, "balls": t["episodes"], "hit_rate_pct": t["hit_rate_pct"],
            "hits_per_episode": t["hits_per_episode"], "actions_per_episode": t["actions_per_episode"],
            "return_pct": t["return_pct"], "drains": drains,
            "feasible": t["hits_per_episode"] >= MIN_HITS_PER_BALL}


def _key(settings: dict) -> tuple:
    return tuple(settings[k] for k in LOOP_GRID)


def winner(rows: list[dict]) -> dict:
    """The feasible row with the largest hit rate (ties: more hits per ball); none feasible: the largest
    hit rate."""
    pool = [r for r in rows if r["feasible"]] or rows
    return max(pool, key=lambda r: (r["hit_rate_pct"], r["hits_per_episode"]))


def run_loop_search(out_dir: Path, quick: bool = False, network: str = "lowlatency", backend: str = "torch",
                    workers: int = 2, validate: bool = True, progress: bool = True) -> dict:
    """The grid on ``TUNE_SEEDS``, then the winner on the reproduction's seeds; writes ``loop.csv``/``.md``,
    ``loop_validation.csv``/``.md`` and ``result_loop.json`` into ``out_dir``."""
    out_dir = Path(out_dir)
    spec = LOOP_GRID_QUICK if quick else LOOP_GRID
    balls, cap = (2, 5.0) if quick else (TUNE_BALLS, MAX_EPISODE_S)
    cands = candidates(spec)
    cells = [c for s in cands for c in cells_for(s, TUNE_SEEDS, balls, network, backend, cap)]
    played = _play(cells, workers, progress, "loop search")
    by = {}
    for r in played:
        by.setdefault(_key(r), []).append(r)
    rows = [_row(s, by[_key(s)]) for s in cands]
    write_table(rows, out_dir / "loop", COLUMNS)
    best = winner(rows)
    settings = {k: best[k] for k in LOOP_GRID}
    res = {"network": network, "table": "upstream", "tune_seeds": list(TUNE_SEEDS), "balls_per_seed": balls,
           "max_episode_s": cap, "grid": spec, "rows": rows, "winner": settings,
           "paper_loop": rows[0]}
    _write(out_dir, res)  # the search's result stands before (and without) the validation
    if validate:
        runs, vballs = (1, 2) if quick else (VALIDATION_RUNS, VALIDATION_BALLS)
        vcells = cells_for(settings, range(runs), vballs, network, backend, cap)
        vrows = sorted(_play(vcells, workers, progress, "loop validation"), key=lambda r: r["seed"])
        per_run = [{"seed": r["seed"], "balls": r["episodes"], "hits": r["hits"], "actions": r["actions"],
                    "drains": r.get("drains", r["episodes"]), "hit_rate_pct": 100.0 * r["hit_rate"],
                    "hits_per_episode": r["hits_per_episode"], "actions_per_episode": r["actions_per_episode"]}
                   for r in vrows]
        write_table(per_run, out_dir / "loop_validation")
        res["validation"] = {"runs": per_run, "totals": totals(vrows)}
        _write(out_dir, res)
    return res


def _write(out_dir: Path, res: dict) -> None:
    write_text(Path(out_dir) / "result_loop.json", json.dumps({**res, "written_by": provenance()}, indent=1,
                                                             default=float) + "\n")
