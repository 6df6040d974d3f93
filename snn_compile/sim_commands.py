"""``snn-pinball`` subcommands of the simulation layer: record, play, frames."""

from __future__ import annotations

import os

from snn_graph.errors import InputError

from sim.camera import PRESETS
from sim.display import Display, parse_refresh


def _refresh(text):
    try:
        hz = parse_refresh(text)
    except ValueError:
        hz = -1.0
    if hz is not None and hz <= 0:
        raise InputError(f"--refresh {text!r} is not a refresh rate", fix="give a rate in Hz (60, 120, 240) or 'ideal'")
    return Display(hz)


def _out_dir_ok(path, flag):
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise InputError(f"{flag} {path}: directory {d} does not exist", fix="create it or choose another path")


def cmd_record(args) -> int:
    import numpy as np

    from sim.camera import EventCamera
    from sim.minimal import MinimalSim
    from sim.pinball import PinballSim
    from sim.pipeline import record, save_recording

    display = _refresh(args.refresh)
    if args.duration is not None and args.duration <= 0:
        raise InputError(f"--duration {args.duration} must be > 0 s", fix="e.g. --duration 5")
    _out_dir_ok(args.out, "--out")
    camera = EventCamera(args.camera, seed=args.seed)
    policy = None
    if args.sim == "minimal":
        speed = None if args.speed == "profile" else _speed(args.speed)
        sim = MinimalSim(args.trajectory, args.direction, args.rotation, speed=speed,
                         duration_s=args.duration if speed is not None else args.duration)
        duration = args.duration or sim.duration_s
    else:
        sim = PinballSim(args.regime, seed=args.seed)
        duration = args.duration or 10.0
        if args.trigger_rate > 0:  # random flipper presses, so the flippers move in the recording
            rng = np.random.default_rng(args.seed + 1)
            p = args.trigger_rate / sim.fps
            policy = lambda info: (bool(rng.random() < p), bool(rng.random() < p))  # noqa: E731
    events, gt = record(sim, duration, display, camera, policy=policy, progress=not args.quiet)
    meta = dict(sim=args.sim, refresh=display.label, camera=args.camera, seed=args.seed, duration_s=duration,
                roi=128)
    if args.sim == "minimal":
        meta.update(trajectory=args.trajectory, direction_deg=args.direction, rotation=args.rotation, speed=args.speed)
    else:
        meta.update(regime=args.regime)
    save_recording(args.out, events, gt, **meta)
    n_on = int((events["p"] == 1).sum())
    print(f"wrote {args.out}: {len(events):,} events ({n_on:,} ON) over {duration:g} s, "
          f"{len(gt):,} ground-truth rows ({display.label} display, camera {args.camera})")
    return 0


def _speed(text):
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"--speed {text!r} is neither a number nor 'profile'",
                         fix="give px/s (e.g. --speed 500) or --speed profile") from None
    if not 0 <= v <= 1000:
        raise InputError(f"--speed {v:g} px/s is outside 0..1000 px/s (the game's speed limit)",
                         fix="choose a speed in 0..1000")
    return v


def cmd_play(args) -> int:
    from sim.human import play

    if not args.human:
        raise InputError("play needs a player", fix="use --human to play yourself; the network plays with `snn-pinball loop`")
    if args.balls < 1:
        raise InputError(f"--balls {args.balls} must be >= 1", fix="e.g. --balls 100 (the paper's study)")
    _out_dir_ok(args.out, "--out")
    try:
        eps = play(args.regime, balls=args.balls, out_csv=args.out, seed=args.seed, max_frames=args.max_frames,
                   realtime=not args.fast, player=args.player, scale=args.scale)
    except Exception as e:  # pygame cannot open a window
        if type(e).__name__ == "error":
            raise InputError(f"cannot open the game window: {e}",
                             fix="run with a display, or SDL_VIDEODRIVER=dummy for a headless test") from None
        raise
    hits = sum(e.hits for e in eps)
    acts = sum(e.actions for e in eps)
    print(f"{len(eps)} balls, {hits} hits, {acts} actions"
          + (f", hit rate {hits / acts:.1%}" if acts else "") + f"; episode table in {args.out}")
    return 0


def cmd_frames(args) -> int:
    from experiments.frames import cti_vs_aecp_figure

    speeds = []
    for s in args.speeds.split(","):
        speeds.append(_speed(s.strip()))
    if args.n_evt < 1 or args.dt <= 0 or args.show < 1:
        raise InputError("--n-evt, --dt and --show must be positive", fix="e.g. --n-evt 500 --dt 20 --show 200")
    _out_dir_ok(args.out, "--out")
    display = _refresh(args.refresh)
    m = cti_vs_aecp_figure(args.out, speeds, dt_ms=args.dt, n_evt=args.n_evt, dt_max_ms=args.dt_max,
                           n_show=args.show, refresh_hz=display.refresh_hz, camera=args.camera, seed=args.seed,
                           frames_dir=args.frames_dir)
    print("speed   CTI: dT ms  clusters  extent px   AECP: dT ms  clusters  extent px")
    for v in speeds:
        c, a = m[("CTI", v)], m[("AECP", v)]
        print(f"{v:>5g}   {c['duration_ms']:>9.1f}  {c['clusters']:>8}  {c['extent_px']:>9.1f}   "
              f"{a['duration_ms']:>10.1f}  {a['clusters']:>8}  {a['extent_px']:>9.1f}")
    print(f"wrote {args.out}" + (f" and pseudo-frames in {args.frames_dir}" if args.frames_dir else ""))
    return 0


def add_subcommands(sub) -> None:
    """Register record, play and frames on an argparse subparsers object."""
    r = sub.add_parser("record", help="record events + ground truth of PinballSim seen by the event camera")
    r.add_argument("--sim", choices=["minimal", "interactive"], default="minimal")
    r.add_argument("--trajectory", choices=["line", "circle"], default="line", help="minimal sim (default line)")
    r.add_argument("--direction", type=float, default=0.0, help="line direction in deg, 0 = right, 90 = up")
    r.add_argument("--rotation", choices=["cw", "ccw"], default="ccw", help="circle direction (default ccw)")
    r.add_argument("--speed", default="profile",
                   help="px/s, or 'profile' for the paper's 0..1000 px/s staircase (default)")
    r.add_argument("--regime", choices=["binary", "solid"], default="binary", help="interactive sim flippers")
    r.add_argument("--trigger-rate", type=float, default=0.0,
                   help="interactive sim: random flipper presses per second per flipper (default 0)")
    r.add_argument("--duration", type=float, help="seconds (default: the profile's 60 s, or 10 s)")
    r.add_argument("--refresh", default="60", help="display refresh: 60, 120, 240 or ideal (default 60)")
    r.add_argument("--camera", choices=sorted(PRESETS), default="evk4", help="pixel-model preset (default evk4)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--out", default="events.npz", help="output .npz (events + ground truth)")
    r.set_defaults(func=cmd_record)

    p = sub.add_parser("play", help="play PinballSim with the keyboard and save the episode table (CSV)")
    p.add_argument("--human", action="store_true", help="a human player (keyboard: left/right arrows)")
    p.add_argument("--regime", choices=["binary", "solid"], default="binary")
    p.add_argument("--balls", type=int, default=100, help="episodes to play (default 100, as the paper)")
    p.add_argument("--max-frames", type=int, help="stop after this many frames")
    p.add_argument("--player", default="", help="player name written to the CSV")
    p.add_argument("--scale", type=float, default=1.5, help="window scale (default 1.5)")
    p.add_argument("--fast", action="store_true", help="do not wait for the 60 Hz frame clock")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="human_episodes.csv", help="episode table (CSV)")
    p.set_defaults(func=cmd_play)

    f = sub.add_parser("frames", help="pseudo-frames: CTI vs AECP at several ball speeds (PNG)")
    f.add_argument("--speeds", default="100,200,400,1000", help="px/s, comma separated")
    f.add_argument("--dt", type=float, default=20.0, help="CTI window in ms (default 20)")
    f.add_argument("--n-evt", type=int, default=500, help="AECP event count (default 500)")
    f.add_argument("--dt-max", type=float, default=16.7, help="AECP time limit in ms (default 16.7)")
    f.add_argument("--show", type=int, default=200, help="positive events drawn per pseudo-frame (default 200)")
    f.add_argument("--refresh", default="60", help="display refresh: 60, 120, 240 or ideal")
    f.add_argument("--camera", choices=sorted(PRESETS), default="evk4")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--frames-dir", help="also write each pseudo-frame as a PNG here")
    f.add_argument("--out", default="cti_vs_aecp.png", help="figure (PNG)")
    f.set_defaults(func=cmd_frames)
