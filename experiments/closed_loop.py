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


def run_cell(cell: dict) -> dict:
    """One closed-loop run; keys of ``cell`` are ``ClosedLoop`` arguments
    (``episodes`` -> ``n_episodes``; ``run`` is a label)."""
    from closed_loop.loop import ClosedLoop

    kw = {k: v for k, v in cell.items() if k not in ("run", "episodes", "backend")}
    program = compiled(("pinball",), cell["backend"]) if kw.get("decoder", "network") == "network" else None
    m = ClosedLoop(program, n_episodes=int(cell["episodes"]), **kw).run()
    m.pop("episode_table", None)
    return {**cell, **m}


# ------------------------------------------------------------------ binary gate
def binary_cells(quick: bool, backend: str) -> list[dict]:
    if quick:
        return [{"run": 0, "seed": 0, "episodes": 3, "backend": backend, "regime": "binary", "size": 5,
                 "max_sim_s": 30.0, "max_episode_s": 10.0}]
    return [{"run": r, "seed": r, "episodes": 100, "backend": backend, "regime": "binary", "size": 5}
            for r in range(10)]


def _mean(rows, k):
    vals = [r[k] for r in rows if isinstance(r.get(k), (int, float))]
    return sum(vals) / len(vals) if vals else 0.0


def binary_report(rows: list[dict], out_dir: Path) -> str:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = sorted(rows, key=lambda r: r.get("run", 0))
    ref = paper_reference()["binary_gate"]
    write_table(rows, out_dir / "binary_gate_runs", ["run", "seed", "backend"] + METRICS + TIMING)
    # totals over all runs (the paper averages its 10 runs of 100 episodes)
    tot = {k: sum(r[k] for r in rows) for k in ("hits", "misses", "actions", "episodes")}
    act, eps = tot["actions"], tot["episodes"]
    ours = {"hits_per_run": tot["hits"] / max(len(rows), 1), "actions_per_run": act / max(len(rows), 1),
            "hit_rate_pct": 100.0 * tot["hits"] / act if act else 0.0,
            "miss_rate_pct": 100.0 * tot["misses"] / act if act else 0.0,
            "hits_per_episode": tot["hits"] / eps if eps else 0.0,
            "actions_per_episode": act / eps if eps else 0.0}
    table = []
    for name, p in ref["players"].items():
        table.append({"who": f"player {name}", "hits": p["hits"], "actions": p["actions"],
                      "hit_rate_pct": p["hit_rate_pct"], "miss_rate_pct": p["miss_rate_pct"],
                      "hits_per_episode": p["hits"] / ref["episodes"],
                      "actions_per_episode": p["actions"] / ref["episodes"]})
    for label, key in (("human min", "human_min"), ("human max", "human_max"), ("human avg", "human_avg")):
        p = ref[key]
        table.append({"who": label, **{k: p[k] for k in ("hits", "actions", "hit_rate_pct", "miss_rate_pct")}})
    n = ref["npa"]
    table.append({"who": "nPA (paper, SpiNNaker)", **{k: n[k] for k in ("hits", "actions", "hit_rate_pct",
                                                                        "miss_rate_pct", "hits_per_episode",
                                                                        "actions_per_episode")}})
    backend = rows[0].get("backend", "?") if rows else "?"
    table.append({"who": f"nPA (ours, {backend}, {len(rows)} run(s), {eps} episodes)",
                  "hits": ours["hits_per_run"], "actions": ours["actions_per_run"],
                  "hit_rate_pct": ours["hit_rate_pct"], "miss_rate_pct": ours["miss_rate_pct"],
                  "hits_per_episode": ours["hits_per_episode"], "actions_per_episode": ours["actions_per_episode"]})
    md = write_table(table, out_dir / "binary_gate_vs_humans",
                     ["who", "hits", "actions", "hit_rate_pct", "miss_rate_pct", "hits_per_episode",
                      "actions_per_episode"])
    fig = out_dir / "binary_gate_economy.png"
    _economy_figure(table, rows, fig)
    lines = [
        "## Closed loop, binary-gate regime (paper Table tab:human_test, Figure fig:exp1Economy)", "",
        f"{len(rows)} run(s) on backend `{backend}`, {eps} episodes in all. Hits per run and actions per run "
        "are per 100 episodes in the paper; ours are per run of the episodes played.", "",
        *game_caveats(rows, n), md, "",
        f"Wall time per package (program.step): {_mean(rows, 'step_ms_mean'):.1f} ms mean, "
        f"loop {_mean(rows, 'loop_ms_per_package'):.1f} ms per package; reaction "
        f"{_mean(rows, 'reaction_ms_mean'):.1f} ms = measured mean package length + the configured network "
        "latency (summed synaptic delays; paper 21.7 ms).", "",
        f"![hits vs actions per episode]({fig.name})", "",
    ]
    return "\n".join(lines)


def game_caveats(rows: list[dict], paper_npa: dict) -> list[str]:
    """Where our game differs from the paper's, measured on these runs (empty when nothing to say)."""
    eps = sum(r.get("episodes", 0) for r in rows)
    if not eps:
        return []
    drains = sum(r.get("drains", 0) for r in rows)
    timeouts = eps - drains
    hpe = sum(r.get("hits", 0) for r in rows) / eps
    ratio = hpe / paper_npa["hits_per_episode"] if paper_npa.get("hits_per_episode") else float("nan")
    out = ["**Not like for like with the paper's game** (measured on these runs):", ""]
    out.append(f"- {timeouts} of {eps} balls ({100.0 * timeouts / eps:.0f} %) ended at the episode time limit "
               "instead of draining; the paper's balls drain.")
    if ratio > 2 or ratio < 0.5:
        out.append(f"- {hpe:.2f} hits per ball, {ratio:.1f}x the paper's {paper_npa['hits_per_episode']}: our "
                   "table (`sim.table.upstream_table`) returns a struck ball to the flippers through its inlanes, "
                   "and has no hit boost; in the authors' game a hit multiplies the reflected velocity by 55.5 "
                   "(capped at 1000 px/s) and the ball mostly drains through the 128 px centre gap. Hit rates "
                   "compare; hits and actions per ball do not.")
    return out + [""]


def _economy_figure(table, rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    humans = [t for t in table if t["who"].startswith("player")]
    ax.scatter([h["actions_per_episode"] for h in humans], [h["hits_per_episode"] for h in humans],
               c="tab:gray", label="human players (paper)")
    for h in humans:
        ax.annotate(h["who"].split()[-1], (h["actions_per_episode"], h["hits_per_episode"]), fontsize=7,
                    xytext=(3, 3), textcoords="offset points")
    npa = next(t for t in table if t["who"].startswith("nPA (paper"))
    ax.scatter([npa["actions_per_episode"]], [npa["hits_per_episode"]], marker="*", s=160, c="tab:red",
               label="nPA (paper)")
    if rows:
        ax.scatter([r["actions_per_episode"] for r in rows], [r["hits_per_episode"] for r in rows], marker="x",
                   c="tab:blue", label="nPA (ours), per run")
        ours = table[-1]
        ax.scatter([ours["actions_per_episode"]], [ours["hits_per_episode"]], marker="*", s=160, c="tab:blue",
                   label="nPA (ours), all runs")
    ax.set_xlabel("actions per episode")
    ax.set_ylabel("hits per episode")
    ax.set_title("Binary gate: accuracy-economy")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    savefig(fig, path, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------ solid sweep
def solid_cells(quick: bool, backend: str) -> list[dict]:
    if quick:
        return [{"size": s, "seed": 0, "episodes": 2, "backend": backend, "regime": "solid",
                 "max_sim_s": 20.0, "max_episode_s": 10.0}
                for s in (1, 5, 9)]
    return [{"size": s, "seed": 0, "episodes": 30, "backend": backend, "regime": "solid"} for s in range(1, 10)]


def solid_report(rows: list[dict], out_dir: Path) -> str:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = sorted(rows, key=lambda r: r["size"])
    for r in rows:
        r["s"] = f"s{r['size']}"
    md = write_table(rows, out_dir / "solid_sweep", ["s", "backend"] + METRICS + TIMING)
    ref = paper_reference()["solid"]
    fig = out_dir / "solid_sweep.png"
    _solid_figure(rows, ref, fig)
    backend = rows[0].get("backend", "?") if rows else "?"
    lines = [
        "## Closed loop, solid-flipper regime: strike-region sweep (paper Figure fig:exp2Economy)", "",
        f"Sizes s1..s9 (linear scale 2^((k-5)/4) of the swept triangle, s5 nominal) on backend `{backend}`, "
        f"{rows[0]['episodes'] if rows else 0} episodes each, cooldown 10 frames. The paper gives no human "
        "numbers for this regime, only its Figure: shaded bands are the hit-rate ranges its text names "
        "(avoid misclicks ~0.6, maximise score 0.2-0.35).", "", md, "",
        f"![action economy and precision-conversion]({fig.name})", "",
    ]
    return "\n".join(lines)


def _solid_figure(rows, ref, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    xs = [r["actions_per_episode"] for r in rows]
    a1.plot(xs, [r["hits_per_episode"] for r in rows], "o-", c="tab:blue", label="nPA (ours)")
    for r, x in zip(rows, xs):
        a1.annotate(r["s"], (x, r["hits_per_episode"]), fontsize=8, xytext=(3, 3), textcoords="offset points")
    a1.set_xlabel("actions per episode")
    a1.set_ylabel("hits per episode")
    a1.set_title("Action economy")
    a1.grid(alpha=0.3)
    a1.legend(fontsize=8)
    lo, hi = ref["groups"]["maximise_score"]["hit_rate_range"]
    a2.axhspan(lo, hi, color="tab:orange", alpha=0.2, label="maximise score (paper text)")
    a2.axhline(ref["groups"]["avoid_misclicks"]["hit_rate_approx"], color="tab:green", ls="--",
               label="most precise avoid-misclicks (paper text)")
    a2.plot([r["conversion_rate"] for r in rows], [r["hit_rate"] for r in rows], "o-", c="tab:blue",
            label="nPA (ours)")
    for r in rows:
        a2.annotate(r["s"], (r["conversion_rate"], r["hit_rate"]), fontsize=8, xytext=(3, 3),
                    textcoords="offset points")
    a2.set_xlabel("conversion rate  hits / (hits + bounces)")
    a2.set_ylabel("hit rate  hits / actions")
    a2.set_title("Precision-conversion")
    a2.set_ylim(0, 1.05)
    a2.grid(alpha=0.3)
    a2.legend(fontsize=7)
    fig.tight_layout()
    savefig(fig, path, dpi=120)
    plt.close(fig)


BINARY_GATE = register(Experiment("binary_gate", "Closed loop: binary gate vs human players", binary_cells, run_cell,
                                  binary_report, order=80))
SOLID_SWEEP = register(Experiment("solid_sweep", "Closed loop: solid flippers, strike-region sweep s1..s9",
                                  solid_cells, run_cell, solid_report, order=81))
