"""``snn-pinball loop``: the closed nPA loop from the command line.

    snn-pinball loop --backend torch --regime binary --episodes 100 [--size s5] [--table upstream]
                     [--network paper|lowlatency] [--loop paper|tracked] [--out DIR]
                     [--video OUT.gif|OUT.mp4 [--video-s 20]]

compiles the sP network for the backend, plays, writes what
``experiments.game_report.write_game`` writes into DIR (tables, the game's
picture, report.md) and prints the hit rate beside the paper's 56.1 % (binary gate).
With ``--video`` it also writes a video of the game's first ``--video-s`` seconds
(``experiments.video``: table, events, decoded and predicted ball, strike regions,
flipper commands, DS and readout activity). ``--loop`` picks the decoder's and policy's
settings (``closed_loop.loop.LOOPS``: the paper's, or the tracked loop found by
``snn-pinball tune --stage loop``); ``--phi``, ``--horizon``, ``--size``, ``--rearm-px`` and
``--track-n`` override single settings of it.
"""

from __future__ import annotations

from closed_loop.decoder import PHI_SOURCES
from closed_loop.loop import DECODERS, HORIZONS, LOOPS, ClosedLoop, loop_settings
from closed_loop.policy import REGIMES, parse_size
from experiments.games import MAX_EPISODE_S
from pinball_model import NETWORKS
from sim.table import TABLES


def cmd_loop(args) -> int:
    from backends import compile
    from experiments.game_report import write_game
    from pinball_model import load_network

    video = None
    if args.video:  # checked before the game is played
        from experiments.video import check_video

        video = check_video(args.video, args.video_s, args.video_fps)
    settings = loop_settings(args.loop)
    for key, value in (("phi_source", args.phi), ("horizon", args.horizon), ("size", args.size),
                       ("rearm_px", args.rearm_px), ("track_n", args.track_n)):
        if value is not None:
            settings[key] = value
    program = compile(load_network(args.network), args.backend) if args.decoder == "network" else None
    loop = ClosedLoop(program, regime=args.regime, seed=args.seed, table=args.table,
                      n_episodes=args.episodes, decoder=args.decoder, speed_model=args.speed_model,
                      progress=not args.quiet, trace=True, max_sim_s=args.max_sim_s,
                      max_episode_s=args.max_episode_s, **settings)
    if video is not None:
        from closed_loop.loop import Trace

        loop.trace = Trace(video_s=args.video_s)  # keeps what the video draws, for its first video_s seconds
    m = loop.run()
    if video is not None:
        from experiments.video import write_video

        info = write_video(loop, video, fps=args.video_fps, progress=not args.quiet)
    write_game(loop, m, args.out, video=video)
    paper = "  (paper: 56.1 %, 0.64 hits and 1.14 actions per episode)" if args.regime == "binary" else ""
    print(f"{m['episodes']} episodes on {m['backend']} ({args.table} table, {args.network} network), "
          f"{args.loop} loop, {args.regime} s{loop.size}: hit rate "
          f"{100 * m['hit_rate']:.1f} % ({m['hits']}/{m['actions']}), {m['hits_per_episode']:.2f} hits and "
          f"{m['actions_per_episode']:.2f} actions per episode{paper}")
    if args.regime == "solid":
        print(f"bounces {m['bounces']}, conversion rate {100 * m['conversion_rate']:.1f} %")
    print(f"wall time per package: program.step {m['step_ms_mean']:.1f} ms (p95 {m['step_ms_p95']:.1f}), "
          f"whole loop {m['loop_ms_per_package']:.1f} ms; simulated reaction {m['reaction_ms_mean']:.1f} ms")
    print(f"wrote {args.out}/report.md, loop_metrics.csv, loop_episodes.csv, loop_game.png")
    if video is not None:
        print(f"wrote {video}: {info.n_frames} frames at {info.fps:g} fps, "
              f"{info.n_frames / info.fps:.1f} s of game")
    return 0


def add_subcommands(sub) -> None:
    """Register ``loop`` on an argparse subparsers object."""
    p = sub.add_parser("loop", help="closed nPA loop: PinballSim -> camera -> AECP -> network -> policy -> flippers")
    p.add_argument("--backend", default="torch", help="reference, torch or brian2 (default torch)")
    p.add_argument("--regime", choices=REGIMES, default="binary")
    p.add_argument("--table", choices=list(TABLES), default="upstream",
                   help="upstream = the authors' game, the paper's (default); pinballsim = our inlane table")
    p.add_argument("--network", choices=list(NETWORKS), default="paper",
                   help="paper = pinball.yaml (default); lowlatency = pinball_lowlatency.yaml")
    p.add_argument("--episodes", type=int, default=100, help="balls to play (default 100)")
    p.add_argument("--loop", choices=list(LOOPS), default="paper",
                   help="decoder and policy settings: paper = the paper's loop (default); tracked = velocity "
                        "from a least-squares track, one strike per approach, horizon until the command acts "
                        "(found by snn-pinball tune --stage loop)")
    p.add_argument("--size", type=parse_size, default=None,
                   help="strike-region size s1..s9 (default: the loop's, s5 for paper)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--decoder", choices=DECODERS, default="network",
                   help="network (spikes) or oracle (true ball state: the policy's ceiling)")
    p.add_argument("--horizon", choices=HORIZONS, default=None,
                   help="prediction horizon: paper = package + latency, apply = until the command acts "
                        "(default: the loop's)")
    p.add_argument("--phi", choices=list(PHI_SOURCES), default=None,
                   help="direction from the angle readout (paper), from successive positions, or (track) "
                        "direction and speed from a least-squares line through the last --track-n positions "
                        "(default: the loop's)")
    p.add_argument("--track-n", type=int, default=None, help="positions in the track fit (default: the loop's)")
    p.add_argument("--rearm-px", type=float, default=None,
                   help="a flipper that fired re-arms once the decoded ball is this far outside its strike "
                        "region; 0 = fire on every entry, the paper's (default: the loop's)")
    p.add_argument("--speed-model", help="speed regression JSON (pinball_model.speed); default: displacement")
    p.add_argument("--max-sim-s", type=float, help="stop after this much game time")
    p.add_argument("--max-episode-s", type=float, default=MAX_EPISODE_S,
                   help=f"end a ball still in play after this long, as the experiments do (default {MAX_EPISODE_S:g})")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", default="loop_out", help="output folder (default loop_out)")
    p.add_argument("--video", metavar="OUT.gif|OUT.mp4",
                   help="also write a video of the game: the camera's view with its events, the strike regions, "
                        "the decoded and predicted ball and the flipper commands, beside the DS populations' "
                        "and the angle readout's spikes (.mp4 needs ffmpeg: imageio-ffmpeg or one on PATH)")
    p.add_argument("--video-s", type=float, default=20.0, metavar="SECONDS",
                   help="seconds of game, from the start, in the video (default 20; memory grows with it)")
    p.add_argument("--video-fps", type=float, default=30.0,
                   help="video frame rate, the game's 60 fps subsampled (default 30)")
    p.set_defaults(func=cmd_loop)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m snn_compile.loop_command")
    add_subcommands(ap.add_subparsers(dest="cmd", required=True))
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
