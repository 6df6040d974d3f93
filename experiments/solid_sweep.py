"""Experiment ``solid_sweep`` (paper, Figure fig:exp2Economy): the closed loop with solid flippers over the
strike-region sizes s1..s9, 30 episodes each on the paper's game (one cell = one size, the same seed for all
sizes: common random numbers), on each table and network of ``experiments.games``: action economy and
precision-conversion figures beside the hit-rate ranges the paper's text names.
"""

from __future__ import annotations

from pathlib import Path


from .base import Experiment, register, write_table
from .games import MAX_EPISODE_S, METRICS, NETWORKS, TABLES, TIMING, by_game, paper_reference, run_cell
from .reporting import pyplot, report_folder, save_figure

#: solid-sweep balls per size: the paper's 30 on its game, 10 on our table (for comparison only)
SOLID_EPISODES = {"upstream": 30, "pinballsim": 10}


def solid_cells(quick: bool, backend: str) -> list[dict]:
    if quick:
        return [{"size": s, "seed": 0, "episodes": 2, "backend": backend, "regime": "solid",
                 "max_sim_s": 20.0, "max_episode_s": 10.0, "table": "upstream", "network": "paper"}
                for s in (1, 5, 9)]
    return [{"size": s, "seed": 0, "episodes": SOLID_EPISODES[t], "backend": backend, "regime": "solid", "table": t,
             "network": n, "max_episode_s": MAX_EPISODE_S} for t in TABLES for n in NETWORKS for s in range(1, 10)]


def sweep_groups(rows: list[dict]) -> list[tuple[tuple[str, str], list[dict]]]:
    """Rows per (table, network), each by size, labelled ``s1``..``s9`` (``s``); missing keys: the defaults."""
    for r in rows:
        r["s"] = f"s{r['size']}"
        r.setdefault("table", "upstream")
        r.setdefault("network", "paper")
    return [(k[:2], sorted(rs, key=lambda r: r["size"])) for k, rs in by_game(rows)]


def draw_sweep(groups, ref: dict, path: Path) -> None:
    """Action economy (hits vs actions per episode) and precision-conversion (hit rate vs conversion rate),
    one line per (table, network), the paper's hit-rate bands shaded."""
    plt = pyplot()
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
    save_figure(fig, path, 120)


def solid_report(rows: list[dict], out_dir: Path) -> str:
    out_dir = report_folder(out_dir)
    groups = sweep_groups(rows)
    rows = [r for _, rs in groups for r in rs]
    md = write_table(rows, out_dir / "solid_sweep", ["table", "network", "s", "backend"] + METRICS + TIMING)
    fig = out_dir / "solid_sweep.png"
    draw_sweep(groups, paper_reference()["solid"], fig)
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


SOLID_SWEEP = register(Experiment("solid_sweep", "Closed loop: solid flippers, strike-region sweep s1..s9",
                                  solid_cells, run_cell, solid_report, order=81))

__all__ = ["SOLID_SWEEP", "solid_cells", "solid_report", "sweep_groups"]
