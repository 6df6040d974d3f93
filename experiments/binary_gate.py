"""Experiment ``binary_gate`` (paper, Table tab:human_test, Figure fig:exp1Economy): the closed loop in the
binary-gate regime, 10 runs x 100 episodes (one cell = one run, its own seed) on each table and network of
``experiments.games``, the paper's human players and nPA beside ours, hits vs actions per episode.
"""

from __future__ import annotations

from pathlib import Path


from .base import Experiment, register, write_table
from .games import (MAX_EPISODE_S, METRICS, NETWORKS, TABLES, TIMING, by_game, game_key, game_label, game_order,
                    paper_reference, run_cell)
from .metrics import return_pct, totals
from .reporting import finite_mean, pyplot, report_folder, save_figure

#: binary-gate runs of 100 balls per (table, network): the paper's 10 on its own game;
#: 1 on our inlane table, whose balls last ~10x longer (kept for comparison with earlier reports)
BINARY_RUNS = {"upstream": 10, "pinballsim": 1}
#: the loops (``closed_loop.loop.LOOPS``) the binary gate plays: the paper's on every (table, network); the
#: tracked loop (beyond the paper) on the paper's game with the low-latency network, the paper's 10 runs
TRACKED = ("upstream", "lowlatency")
VS_HUMANS_COLUMNS = ["who", "hits", "actions", "hit_rate_pct", "miss_rate_pct", "hits_per_episode",
                     "actions_per_episode", "return_pct"]
SPREAD_COLUMNS = ["table", "network", "loop", "runs", "hit_rate_pct", "hit_rate_range_pct", "hits_per_episode",
                  "hits_per_episode_range", "actions_per_episode", "actions_per_episode_range", "timeouts"]


def binary_cells(quick: bool, backend: str) -> list[dict]:
    if quick:
        return [{"run": 0, "seed": 0, "episodes": 3, "backend": backend, "regime": "binary", "size": 5,
                 "max_sim_s": 30.0, "max_episode_s": 10.0, "table": t, "network": "paper"} for t in TABLES]
    cells = [{"run": r, "seed": r, "episodes": 100, "backend": backend, "regime": "binary", "size": 5, "table": t,
              "network": n, "max_episode_s": MAX_EPISODE_S}
             for t in TABLES for n in NETWORKS for r in range(BINARY_RUNS[t])]
    t, n = TRACKED
    return cells + [{"run": r, "seed": r, "episodes": 100, "backend": backend, "regime": "binary", "table": t,
                     "network": n, "loop": "tracked", "max_episode_s": MAX_EPISODE_S}
                    for r in range(BINARY_RUNS[t])]


def _cap(rows: list[dict]) -> str:
    caps = sorted({float(r.get("max_episode_s", MAX_EPISODE_S)) for r in rows}) or [MAX_EPISODE_S]
    return "/".join(f"{c:g}" for c in caps)


def _spread(rows: list[dict], key: str) -> tuple[float, float]:
    vals = [r[key] for r in rows]
    return (min(vals), max(vals)) if vals else (float("nan"), float("nan"))


def vs_humans_table(ref: dict, groups, backend: str) -> list[dict]:
    """The paper's players, their range and average, the paper's nPA, then ours per (table, network, loop)."""
    table = []
    for name, p in ref["players"].items():
        table.append({"who": f"player {name}", "hits": p["hits"], "actions": p["actions"],
                      "hit_rate_pct": p["hit_rate_pct"], "miss_rate_pct": p["miss_rate_pct"],
                      "hits_per_episode": p["hits"] / ref["episodes"],
                      "actions_per_episode": p["actions"] / ref["episodes"],
                      "return_pct": return_pct(p["hits"], ref["episodes"])})
    for label, key in (("human min", "human_min"), ("human max", "human_max"), ("human avg", "human_avg")):
        p = ref[key]
        table.append({"who": label, **{k: p[k] for k in ("hits", "actions", "hit_rate_pct", "miss_rate_pct")}})
    n = ref["npa"]
    table.append({"who": "nPA (paper, SpiNNaker)", **{k: n[k] for k in ("hits", "actions", "hit_rate_pct",
                                                                        "miss_rate_pct", "hits_per_episode",
                                                                        "actions_per_episode")},
                  "return_pct": return_pct(n["hits"], ref["episodes"])})
    for (tname, net, loop), rs in groups:
        t = totals(rs)
        table.append({"who": f"nPA (ours, {backend}, {game_label(tname, net, loop)}, {t['runs']} run(s), "
                             f"{t['episodes']} episodes)", **{k: t[k] for k in ("hits", "actions", "hit_rate_pct",
                                                                              "miss_rate_pct", "hits_per_episode",
                                                                              "actions_per_episode",
                                                                              "return_pct")}})
    return table


def spread_table(groups) -> list[dict]:
    """Per (table, network, loop): the pooled rates and their range over runs, and the timeouts."""
    spread_rows = []
    for (tname, net, loop), rs in groups:
        t = totals(rs)
        lo, hi = _spread(rs, "hit_rate")
        hlo, hhi = _spread(rs, "hits_per_episode")
        alo, ahi = _spread(rs, "actions_per_episode")
        spread_rows.append({"table": tname, "network": net, "loop": loop, "runs": t["runs"],
                            "hit_rate_pct": t["hit_rate_pct"],
                            "hit_rate_range_pct": f"{100 * lo:.1f}-{100 * hi:.1f}",
                            "hits_per_episode": t["hits_per_episode"], "hits_per_episode_range": f"{hlo:.2f}-{hhi:.2f}",
                            "actions_per_episode": t["actions_per_episode"],
                            "actions_per_episode_range": f"{alo:.2f}-{ahi:.2f}",
                            "timeouts": sum(r["episodes"] - r.get("drains", r["episodes"]) for r in rs)})
    return spread_rows


def game_caveats(rows: list[dict], paper_npa: dict, table: str = "upstream") -> list[str]:
    """Where a game differs from the paper's, measured on these runs (empty when nothing to say)."""
    eps = sum(r.get("episodes", 0) for r in rows)
    if not eps:
        return []
    drains = sum(r.get("drains", 0) for r in rows)
    timeouts = eps - drains
    hpe = sum(r.get("hits", 0) for r in rows) / eps
    ratio = hpe / paper_npa["hits_per_episode"] if paper_npa.get("hits_per_episode") else float("nan")
    out = []
    if timeouts:
        out.append(f"- {timeouts} of {eps} balls ({100.0 * timeouts / eps:.0f} %) ended at the episode time limit "
                   "instead of draining; the paper's balls drain.")
    if table == "pinballsim" and (ratio > 2 or ratio < 0.5):
        out.append(f"- {hpe:.2f} hits per ball, {ratio:.1f}x the paper's {paper_npa['hits_per_episode']}: this "
                   "table returns a struck ball to the flippers through its inlanes and has no hit boost. Hit rates "
                   "compare; hits and actions per ball do not.")
    return out + [""] if out else []


def draw_economy(table: list[dict], groups, path: Path) -> None:
    """Hits vs actions per episode: the paper's players and nPA (from ``vs_humans_table``), each of our runs
    and their pooled totals per (table, network, loop)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.2, 4.6))
    humans = [t for t in table if t["who"].startswith("player")]
    ax.scatter([h["actions_per_episode"] for h in humans], [h["hits_per_episode"] for h in humans],
               c="tab:gray", label="human players (paper)")
    for h in humans:
        ax.annotate(h["who"].split()[-1], (h["actions_per_episode"], h["hits_per_episode"]), fontsize=7,
                    xytext=(3, 3), textcoords="offset points")
    npa = next(t for t in table if t["who"].startswith("nPA (paper"))
    ax.scatter([npa["actions_per_episode"]], [npa["hits_per_episode"]], marker="*", s=160, c="tab:red",
               label="nPA (paper)")
    colours = {("upstream", "paper", "paper"): "tab:blue", ("upstream", "lowlatency", "paper"): "tab:green",
               ("pinballsim", "paper", "paper"): "tab:purple", ("pinballsim", "lowlatency", "paper"): "tab:olive",
               ("upstream", "lowlatency", "tracked"): "tab:orange"}
    for key, rs in groups:
        c = colours.get(key, "tab:brown")
        ax.scatter([r["actions_per_episode"] for r in rs], [r["hits_per_episode"] for r in rs], marker="x", c=c,
                   alpha=0.6)
        t = totals(rs)
        ax.scatter([t["actions_per_episode"]], [t["hits_per_episode"]], marker="*", s=160, c=c,
                   label=f"nPA (ours), {game_label(*key)}")
    ax.set_xlabel("actions per episode")
    ax.set_ylabel("hits per episode")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_title("Binary gate: accuracy-economy (x: runs, *: all runs)")
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
    save_figure(fig, path, 120)


def binary_report(rows: list[dict], out_dir: Path) -> str:
    out_dir = report_folder(out_dir)
    rows = sorted(rows, key=lambda r: (game_order(*game_key(r)), r.get("run", 0)))
    ref = paper_reference()["binary_gate"]
    write_table(rows, out_dir / "binary_gate_runs", ["table", "network", "loop", "run", "seed", "backend"] + METRICS
                + ["drains", "relaunches"] + TIMING)
    backend = rows[0].get("backend", "?") if rows else "?"
    groups = by_game(rows)
    table = vs_humans_table(ref, groups, backend)
    md = write_table(table, out_dir / "binary_gate_vs_humans", VS_HUMANS_COLUMNS)
    md_spread = write_table(spread_table(groups), out_dir / "binary_gate_spread", SPREAD_COLUMNS)
    fig = out_dir / "binary_gate_economy.png"
    draw_economy(table, groups, fig)
    caveats = []
    for (tname, net, loop), rs in groups:
        c = game_caveats(rs, ref["npa"], tname)
        if c:
            caveats += [f"*{game_label(tname, net, loop)}:*", ""] + c
    eps = sum(r["episodes"] for r in rows)
    lines = [
        "## Closed loop, binary-gate regime (paper Table tab:human_test, Figure fig:exp1Economy)", "",
        f"{len(rows)} run(s) on backend `{backend}`, {eps} episodes in all, on the tables and networks below. "
        "The `upstream` table is the authors' game (`sim.table.upstream_table`: flat floor with the 128 px "
        "centre gap, hit boost x55.5 capped at 1000 px/s); `pinballsim` is this project's inlane table. "
        "Hits per run and actions per run are per 100 episodes in the paper; ours are per run of the episodes "
        f"played. A ball still in play after {_cap(rows)} s ends as a timeout (the paper states no limit; "
        "its balls drain). Every row plays the paper's loop (readout angle, speed from successive positions, "
        "horizon package + latency, s5, a strike on every entry) except the *tracked loop* rows, beyond the "
        "paper (`closed_loop.loop.LOOPS['tracked']`, found by `snn-pinball tune --stage loop`, docs/closed_loop.md): "
        "velocity from a least-squares track of the network's positions, one strike per approach, the horizon "
        "until the command acts. `return_pct` = hits / (hits + drains): of the ball's descents to the flippers, the "
        "share a hit sent back up, which does not grow with the time a ball may stay in play.", "", md, "",
        "Spread over runs (the paper's nPA: one average over its 10 runs; its players' hit rates span "
        f"{ref['human_min']['hit_rate_pct']}-{ref['human_max']['hit_rate_pct']} %):", "", md_spread, "",
        *caveats,
        f"Wall time per package (program.step): {finite_mean([r.get('step_ms_mean') for r in rows]):.1f} ms mean, "
        f"loop {finite_mean([r.get('loop_ms_per_package') for r in rows]):.1f} ms per package; reaction "
        f"{finite_mean([r.get('reaction_ms_mean') for r in rows]):.1f} ms = measured mean package length + the configured network "
        "latency (summed synaptic delays; paper 21.7 ms).", "",
        f"![hits vs actions per episode]({fig.name})", "",
    ]
    return "\n".join(lines)


BINARY_GATE = register(Experiment("binary_gate", "Closed loop: binary gate vs human players", binary_cells, run_cell,
                                  binary_report, order=80))

__all__ = ["BINARY_GATE", "binary_cells", "binary_report", "game_caveats", "spread_table", "vs_humans_table"]
