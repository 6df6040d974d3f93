"""``snn-pinball loop``: the closed nPA loop from the command line.

    snn-pinball loop --backend torch --regime binary --episodes 100 [--size s5] [--out DIR]

compiles the sP network for the backend, plays, writes what
``experiments.game_report.write_game`` writes into DIR (tables, the game's
picture, report.md) and prints the hit rate beside the paper's 56.1 % (binary gate).
"""

from __future__ import annotations

from closed_loop.loop import DECODERS, HORIZONS, ClosedLoop
from closed_loop.policy import REGIMES, parse_size


def cmd_loop(args) -> int:
    from backends import compile
    from experiments.game_report import write_game
    from pinball_model import load_pinball

    program = compile(load_pinball(), args.backend) if args.decoder == "network" else None
    loop = ClosedLoop(program, regime=args.regime, seed=args.seed, size=args.size,
                      n_episodes=args.episodes, decoder=args.decoder, horizon=args.horizon,
                      phi_source=args.phi, speed_model=args.speed_model, progress=not args.quiet, trace=True,
                      max_sim_s=args.max_sim_s, max_episode_s=args.max_episode_s)
    m = loop.run()
    write_game(loop, m, args.out)
    paper = "  (paper: 56.1 %, 0.64 hits and 1.14 actions per episode)" if args.regime == "binary" else ""
    print(f"{m['episodes']} episodes on {m['backend']}, {args.regime} s{loop.size}: hit rate "
          f"{100 * m['hit_rate']:.1f} % ({m['hits']}/{m['actions']}), {m['hits_per_episode']:.2f} hits and "
          f"{m['actions_per_episode']:.2f} actions per episode{paper}")
    if args.regime == "solid":
        print(f"bounces {m['bounces']}, conversion rate {100 * m['conversion_rate']:.1f} %")
    print(f"wall time per package: program.step {m['step_ms_mean']:.1f} ms (p95 {m['step_ms_p95']:.1f}), "
          f"whole loop {m['loop_ms_per_package']:.1f} ms; simulated reaction {m['reaction_ms_mean']:.1f} ms")
    print(f"wrote {args.out}/report.md, loop_metrics.csv, loop_episodes.csv, loop_game.png")
    return 0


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

    ap = argparse.ArgumentParser(prog="python -m snn_compile.loop_command")
    add_subcommands(ap.add_subparsers(dest="cmd", required=True))
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
