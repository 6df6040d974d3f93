"""Closed-loop experiments of the paper: binary gate vs humans, solid-flipper sweep.

- ``binary_gate``: 10 runs x 100 episodes (one cell = one run, its own seed),
  the paper's Table tab:human_test beside ours, hits vs actions per episode.
- ``solid_sweep``: strike-region sizes s1..s9, 30 episodes each (one cell =
  one size, the same seed for all sizes: common random numbers), action
  economy and precision-conversion figures.

Human figures are the paper's, from ``paper_reference.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

from snn_graph.atomic import savefig

from .base import Experiment, compiled, register, write_table

REFERENCE = Path(__file__).with_name("paper_reference.json")
METRICS = ["hits", "misses", "actions", "bounces", "episodes", "hit_rate", "miss_rate", "hits_per_episode",
           "actions_per_episode", "conversion_rate"]
TIMING = ["sim_s", "wall_s", "packages", "step_ms_mean", "step_ms_p95", "loop_ms_per_package", "reaction_ms_mean",
          "command_delay_ms_mean", "seen_fraction", "geometric_hit_rate"]


def paper_reference() -> dict:
    return json.loads(REFERENCE.read_text())


def network_key(name: str) -> tuple:
    """``experiments.base.compiled``'s key of a named network ("paper": pinball.yaml)."""
    return ("pinball",) if name == "paper" else ("rf", 3, 30.0, name)


def run_cell(cell: dict) -> dict:
    """One closed-loop run; keys of ``cell`` are ``ClosedLoop`` arguments
    (``episodes`` -> ``n_episodes``; ``run`` is a label; ``network`` names
    the network, "paper" by default; ``table`` the table preset; ``loop``
    the decoder and policy settings, ``closed_loop.loop.LOOPS``, "paper" by
    default, which the cell's own keys override)."""
    from closed_loop.loop import ClosedLoop, loop_settings

    loop = cell.get("loop", "paper")
    kw = {**loop_settings(loop),
          **{k: v for k, v in cell.items() if k not in ("run", "episodes", "backend", "network", "loop")}}
    network = cell.get("network", "paper")
    program = (compiled(network_key(network), cell["backend"]) if kw.get("decoder", "network") == "network"
               else None)
    m = ClosedLoop(program, n_episodes=int(cell["episodes"]), **kw).run()
    m.pop("episode_table", None)
    return {**cell, "network": network, "loop": loop, **m}


#: (table, network) pairs every closed-loop experiment runs; the paper's game first
TABLES = ("upstream", "pinballsim")
NETWORKS = ("paper", "lowlatency")
#: binary-gate runs of 100 balls per (table, network): the paper's 10 on its own game;
#: 1 on our inlane table, whose balls last ~10x longer (kept for comparison with earlier reports)
BINARY_RUNS = {"upstream": 10, "pinballsim": 1}
#: the loops (``closed_loop.loop.LOOPS``) the binary gate plays: the paper's on every (table, network); the
#: tracked loop (beyond the paper) on the paper's game with the low-latency network, the paper's 10 runs
TRACKED = ("upstream", "lowlatency")
#: game time after which a ball still in play ends as a timeout. The paper states none, and its balls drain
#: after ~1.6 descents; ours are sent back up far more often, so without a limit a ball could stay in play
#: indefinitely. 20 s keeps the full reproduction within its time budget (the binary gate on both networks).
MAX_EPISODE_S = 20.0
#: solid-sweep balls per size: the paper's 30 on its game, 10 on our table (for comparison only)
SOLID_EPISODES = {"upstream": 30, "pinballsim": 10}


# ------------------------------------------------------------------ binary gate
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


def _mean(rows, k):
    vals = [r[k] for r in rows if isinstance(r.get(k), (int, float))]
    return sum(vals) / len(vals) if vals else 0.0


def _key(r: dict) -> tuple[str, str, str]:
    """(table, network, loop) of a row (missing keys: the defaults)."""
    return r.get("table", "upstream"), r.get("network", "paper"), r.get("loop", "paper")


def _groups(rows: list[dict]) -> list[tuple[tuple[str, str, str], list[dict]]]:
    """Rows by (table, network, loop), in TABLES x NETWORKS x loop order."""
    out: dict = {}
    for r in rows:
        out.setdefault(_key(r), []).append(r)
    return sorted(out.items(), key=lambda kv: _order(*kv[0]))


def _order(table: str, network: str, loop: str = "paper") -> tuple:
    """TABLES x NETWORKS order, the paper's loop first (unknown names last)."""
    return (TABLES.index(table) if table in TABLES else 9, NETWORKS.index(network) if network in NETWORKS else 9,
            loop != "paper", table, network, loop)


def _label(table: str, network: str, loop: str) -> str:
    return f"{table} table, {network} network" + ("" if loop == "paper" else f", {loop} loop")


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


def _cap(rows: list[dict]) -> str:
    caps = sorted({float(r.get("max_episode_s", MAX_EPISODE_S)) for r in rows}) or [MAX_EPISODE_S]
    return "/".join(f"{c:g}" for c in caps)


def _spread(rows: list[dict], key: str) -> tuple[float, float]:
    vals = [r[key] for r in rows]
    return (min(vals), max(vals)) if vals else (float("nan"), float("nan"))


def binary_report(rows: list[dict], out_dir: Path) -> str:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = sorted(rows, key=lambda r: (_order(*_key(r)), r.get("run", 0)))
    ref = paper_reference()["binary_gate"]
    write_table(rows, out_dir / "binary_gate_runs", ["table", "network", "loop", "run", "seed", "backend"] + METRICS
                + ["drains", "relaunches"] + TIMING)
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
    backend = rows[0].get("backend", "?") if rows else "?"
    groups = _groups(rows)
    spread_rows = []
    for (tname, net, loop), rs in groups:
        t = totals(rs)
        table.append({"who": f"nPA (ours, {backend}, {_label(tname, net, loop)}, {t['runs']} run(s), "
                             f"{t['episodes']} episodes)", **{k: t[k] for k in ("hits", "actions", "hit_rate_pct",
                                                                              "miss_rate_pct", "hits_per_episode",
                                                                              "actions_per_episode",
                                                                              "return_pct")}})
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
    md = write_table(table, out_dir / "binary_gate_vs_humans",
                     ["who", "hits", "actions", "hit_rate_pct", "miss_rate_pct", "hits_per_episode",
                      "actions_per_episode", "return_pct"])
    md_spread = write_table(spread_rows, out_dir / "binary_gate_spread",
                            ["table", "network", "loop", "runs", "hit_rate_pct", "hit_rate_range_pct",
                             "hits_per_episode",
                             "hits_per_episode_range", "actions_per_episode", "actions_per_episode_range",
                             "timeouts"])
    fig = out_dir / "binary_gate_economy.png"
    _economy_figure(table, groups, fig)
    caveats = []
    for (tname, net, loop), rs in groups:
        c = game_caveats(rs, n, tname)
        if c:
            caveats += [f"*{_label(tname, net, loop)}:*", ""] + c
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
        f"Wall time per package (program.step): {_mean(rows, 'step_ms_mean'):.1f} ms mean, "
        f"loop {_mean(rows, 'loop_ms_per_package'):.1f} ms per package; reaction "
        f"{_mean(rows, 'reaction_ms_mean'):.1f} ms = measured mean package length + the configured network "
        "latency (summed synaptic delays; paper 21.7 ms).", "",
        f"![hits vs actions per episode]({fig.name})", "",
    ]
    return "\n".join(lines)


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


def _economy_figure(table, groups, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
                   label=f"nPA (ours), {_label(*key)}")
    ax.set_xlabel("actions per episode")
    ax.set_ylabel("hits per episode")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_title("Binary gate: accuracy-economy (x: runs, *: all runs)")
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    savefig(fig, path, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------ solid sweep
def solid_cells(quick: bool, backend: str) -> list[dict]:
    if quick:
        return [{"size": s, "seed": 0, "episodes": 2, "backend": backend, "regime": "solid",
                 "max_sim_s": 20.0, "max_episode_s": 10.0, "table": "upstream", "network": "paper"}
                for s in (1, 5, 9)]
    return [{"size": s, "seed": 0, "episodes": SOLID_EPISODES[t], "backend": backend, "regime": "solid", "table": t,
             "network": n, "max_episode_s": MAX_EPISODE_S} for t in TABLES for n in NETWORKS for s in range(1, 10)]


def solid_report(rows: list[dict], out_dir: Path) -> str:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for r in rows:
        r["s"] = f"s{r['size']}"
        r.setdefault("table", "upstream")
        r.setdefault("network", "paper")
    groups = [(k[:2], sorted(rs, key=lambda r: r["size"])) for k, rs in _groups(rows)]
    rows = [r for _, rs in groups for r in rs]
    md = write_table(rows, out_dir / "solid_sweep", ["table", "network", "s", "backend"] + METRICS + TIMING)
    ref = paper_reference()["solid"]
    fig = out_dir / "solid_sweep.png"
    _solid_figure(groups, ref, fig)
    backend = rows[0].get("backend", "?") if rows else "?"
    lines = [
        "## Closed loop, solid-flipper regime: strike-region sweep (paper Figure fig:exp2Economy)", "",
        f"Sizes s1..s9 (linear scale 2^((k-5)/4) of the swept triangle, s5 nominal) on backend `{backend}`, "
        f"{rows[0]['episodes'] if rows else 0} episodes each, cooldown 10 frames, on each table and network. "
        "The paper gives no human numbers for this regime, only its Figure: shaded bands are the hit-rate ranges "
        "its text names (avoid misclicks ~0.6, maximise score 0.2-0.35).", "", md, "",
        f"![action economy and precision-conversion]({fig.name})", "",
    ]
    return "\n".join(lines)


def _solid_figure(groups, ref, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    lo, hi = ref["groups"]["maximise_score"]["hit_rate_range"]
    a2.axhspan(lo, hi, color="tab:orange", alpha=0.2, label="maximise score (paper text)")
    a2.axhline(ref["groups"]["avoid_misclicks"]["hit_rate_approx"], color="tab:green", ls="--",
               label="most precise avoid-misclicks (paper text)")
    for (tname, net), rows in groups:
        label = f"nPA (ours), {tname}, {net}"
        xs = [r["actions_per_episode"] for r in rows]
        a1.plot(xs, [r["hits_per_episode"] for r in rows], "o-", label=label)
        for r, x in zip(rows, xs):
            a1.annotate(r["s"], (x, r["hits_per_episode"]), fontsize=6, xytext=(3, 3), textcoords="offset points")
        a2.plot([r["conversion_rate"] for r in rows], [r["hit_rate"] for r in rows], "o-", label=label)
    a1.set_xlabel("actions per episode")
    a1.set_ylabel("hits per episode")
    a1.set_title("Action economy")
    a1.grid(alpha=0.3)
    a1.legend(fontsize=7)
    a2.set_xlabel("conversion rate  hits / (hits + bounces)")
    a2.set_ylabel("hit rate  hits / actions")
    a2.set_title("Precision-conversion")
    a2.set_ylim(0, 1.05)
    a2.grid(alpha=0.3)
    a2.legend(fontsize=6)
    fig.tight_layout()
    savefig(fig, path, dpi=120)
    plt.close(fig)


BINARY_GATE = register(Experiment("binary_gate", "Closed loop: binary gate vs human players", binary_cells, run_cell,
                                  binary_report, order=80))
SOLID_SWEEP = register(Experiment("solid_sweep", "Closed loop: solid flippers, strike-region sweep s1..s9",
                                  solid_cells, run_cell, solid_report, order=81))
