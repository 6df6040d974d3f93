"""``snn-pinball loop``: the closed nPA loop from the command line.

    snn-pinball loop --backend torch --regime binary --episodes 100 [--size s5] [--out DIR]

writes ``DIR/loop_metrics.{csv,md}`` (one row of totals), ``DIR/loop_episodes.csv``
(one row per episode), ``DIR/loop_metrics.json`` and ``DIR/loop_game.png`` (the
camera's view at a strike with both strike regions, the ball's true path, the
decoded positions and the predictions), and prints the hit rate beside the
paper's 56.1 % (binary gate).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from .loop import DECODERS, HORIZONS, ClosedLoop
from .policy import REGIMES, parse_size

ROW = ["backend", "regime", "size", "episodes", "hits", "misses", "actions", "bounces", "hit_rate", "miss_rate",
       "hits_per_episode", "actions_per_episode", "conversion_rate", "sim_s", "wall_s", "packages",
       "step_ms_mean", "step_ms_p95", "loop_ms_per_package", "reaction_ms_mean", "seen_fraction"]


def game_picture(loop: ClosedLoop, path, window_s: float = 0.5) -> None:
    """The camera's field of view at the first strike (else the first command,
    else the end) with strike regions, true path, decoded and predicted positions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from .policy import Capsule, Triangle
    from .render import View

    tr, sim = loop.trace, loop.sim
    x0, y0, size = sim.table.fov
    if tr.hits:
        ep, t0 = tr.hits[0][0], tr.hits[0][1]
    elif tr.commands:
        ep, t0 = tr.commands[0][0], tr.commands[0][2]
    else:
        ep, t0 = (tr.frames[-1][0], tr.frames[-1][1]) if tr.frames else (0, sim.t)
    fig, ax = plt.subplots(figsize=(6, 6))
    from .render import Renderer, Scene, FLIPPER

    # draw the table with resting flippers (the sim's scene history is short)
    r = Renderer(View(x0, y0, size, int(size)), sim.table)
    caps = []
    for g in (sim.table.left, sim.table.right):
        c = g.capsule(g.idle_deg)
        caps.append((c.ax, c.ay, c.bx, c.by, c.radius, FLIPPER))
    img = r.render(Scene(None, tuple(caps)))
    ax.imshow(img, cmap="gray", vmin=0, vmax=1, extent=(x0, x0 + size, y0 + size, y0))
    for k, reg in enumerate(loop.policy.regions):
        label = "strike region" if k == 0 else None
        if isinstance(reg, Triangle):
            ax.add_patch(Polygon(reg.vertices, closed=True, fc="tab:orange", alpha=0.35, ec="tab:orange",
                                 label=label))
        elif isinstance(reg, Capsule):
            import numpy as np

            th = np.linspace(0, 2 * np.pi, 64)
            (ax_, ay_), (bx_, by_) = reg.a, reg.b
            pts = [(ax_ + reg.r * np.cos(t), ay_ + reg.r * np.sin(t)) for t in th] + \
                  [(bx_ + reg.r * np.cos(t), by_ + reg.r * np.sin(t)) for t in th]
            from scipy.spatial import ConvexHull

            hull = ConvexHull(pts)
            ax.add_patch(Polygon([pts[i] for i in hull.vertices], closed=True, fc="tab:orange", alpha=0.35,
                                 ec="tab:orange", label=label))
    sel = [(t, x, y) for e, t, x, y in tr.frames if e == ep and t0 - window_s <= t <= t0 + window_s]
    if sel:
        ax.plot([s[1] for s in sel], [s[2] for s in sel], "-", c="tab:cyan", lw=1.5, label="true ball path")
    dec = [d for d in tr.decisions if d[0] == ep and t0 - window_s <= d[1] <= t0 + window_s]
    if dec:
        ax.plot([d[2] for d in dec], [d[3] for d in dec], ".", c="tab:blue", ms=5, label="decoded (x, y)")
        ax.plot([d[4] for d in dec], [d[5] for d in dec], "x", c="tab:red", ms=4, label="predicted (x', y')")
    cmd = [c for c in tr.commands if c[0] == ep and t0 - window_s <= c[2] <= t0 + window_s]
    if cmd:
        ax.plot([c[5] for c in cmd], [c[6] for c in cmd], "o", mfc="none", mec="yellow", ms=12,
                label="ball when a flipper fired")
    ax.set_xlim(x0, x0 + size)
    ax.set_ylim(y0 + size, y0)
    ax.set_title(f"{loop.regime} s{loop.size}, episode {ep}, t = {t0:.2f} s")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cmd_loop(args) -> int:
    from sim.experiments.base import write_table

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    loop = ClosedLoop(backend=args.backend, regime=args.regime, seed=args.seed, size=args.size,
                      n_episodes=args.episodes, decoder=args.decoder, horizon=args.horizon,
                      phi_source=args.phi, speed_model=args.speed_model, progress=not args.quiet, trace=True,
                      max_sim_s=args.max_sim_s, max_episode_s=args.max_episode_s)
    m = loop.run()
    episodes = m.pop("episode_table")
    table = write_table([m], out / "loop_metrics", ROW)
    (out / "loop_metrics.json").write_text(json.dumps(m, indent=1))
    if episodes:
        with open(out / "loop_episodes.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(episodes[0]))
            w.writeheader()
            w.writerows(episodes)
    game_picture(loop, out / "loop_game.png")
    paper = "  (paper: 56.1 %, 0.64 hits and 1.14 actions per episode)" if args.regime == "binary" else ""
    print(f"{m['episodes']} episodes on {m['backend']}, {args.regime} s{loop.size}: hit rate "
          f"{100 * m['hit_rate']:.1f} % ({m['hits']}/{m['actions']}), {m['hits_per_episode']:.2f} hits and "
          f"{m['actions_per_episode']:.2f} actions per episode{paper}")
    if args.regime == "solid":
        print(f"bounces {m['bounces']}, conversion rate {100 * m['conversion_rate']:.1f} %")
    print(f"wall time per package: program.step {m['step_ms_mean']:.1f} ms (p95 {m['step_ms_p95']:.1f}), "
          f"whole loop {m['loop_ms_per_package']:.1f} ms; simulated reaction {m['reaction_ms_mean']:.1f} ms")
    _small_report(out, m, loop, args, table)
    print(f"wrote {out}/report.md, loop_metrics.csv, loop_episodes.csv, loop_game.png")
    return 0


def _small_report(out: Path, m: dict, loop, args, table: str) -> None:
    """A one-page look at the game: the picture, the hit rate, the paper's figures beside ours."""
    lines = [f"# sP network playing pinball: {args.regime} flippers, {m['episodes']} balls on `{m['backend']}`", "",
             "![the game](loop_game.png)", "",
             f"Hit rate **{100 * m['hit_rate']:.1f} %** ({m['hits']} hits of {m['actions']} flipper actions); "
             f"{m['hits_per_episode']:.2f} hits and {m['actions_per_episode']:.2f} actions per ball.",
             ""]
    if args.regime == "binary":
        lines += ["The paper's closed loop on SpiNNaker (Table tab:human_test, 10 runs x 100 balls): hit rate "
                  "56.1 %, 0.64 hits and 1.14 actions per ball.", ""]
    lines += [f"Reaction (package + network delays, simulated): {m['reaction_ms_mean']:.1f} ms on average "
              "(paper: 21.7 ms); wall time per package: "
              f"{m['loop_ms_per_package']:.1f} ms for the whole loop.", "", table, ""]
    (out / "report.md").write_text("\n".join(lines))


def add_subcommands(sub) -> None:
    """Register ``loop`` on an argparse subparsers object."""
    p = sub.add_parser("loop", help="closed nPA loop: PinballSim -> camera -> AECP -> network -> policy -> flippers")
    p.add_argument("--backend", default="torch", help="reference, torch or brian2 (default torch)")
    p.add_argument("--regime", choices=REGIMES, default="binary")
    p.add_argument("--episodes", type=int, default=100, help="balls to play (default 100)")
    p.add_argument("--size", type=parse_size, default=5, help="strike-region size s1..s9 (default s5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--decoder", choices=DECODERS, default="network",
                   help="network (spikes) or oracle (true ball state: the policy's ceiling)")
    p.add_argument("--horizon", choices=HORIZONS, default="paper",
                   help="prediction horizon: paper = package + latency, apply = until the command acts")
    p.add_argument("--phi", choices=["readout", "displacement"], default="readout",
                   help="direction from the angle readout (paper) or from successive positions")
    p.add_argument("--speed-model", help="speed regression JSON (pinball_model.speed); default: displacement")
    p.add_argument("--max-sim-s", type=float, help="stop after this much game time")
    p.add_argument("--max-episode-s", type=float, default=60.0, help="end a ball after this long (default 60)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", default="loop_out", help="output folder (default loop_out)")
    p.set_defaults(func=cmd_loop)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m sim.loop_cli")
    add_subcommands(ap.add_subparsers(dest="cmd", required=True))
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
