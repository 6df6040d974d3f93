"""``snn-pinball``: run the sP network of the paper on synthetic ball motion.

``snn-pinball demo`` sends a bright disc (radius 15 px) across the 128x128
input in each of the 8 directions and reports, for each run, the spike count
of every DS population, the winning direction and the angle readout.
"""

from __future__ import annotations

import argparse
import sys
import time

from snn_graph import load
from snn_graph.atomic import savefig

from . import TARGETS, compile
from .extras import VersionAction, run_command


def demo(args) -> int:
    from pinball_model import DIRECTIONS, PINBALL_YAML
    from pinball_model.decode import angle_error, ds_counts, readout_angle, readout_peaks, winning_direction
    from events.synthetic import moving_disc

    graph = load(args.network or PINBALL_YAML)
    program = compile(graph, args.target)
    directions = list(DIRECTIONS) if args.direction is None else [args.direction]
    print(f"sP network: {graph.n_neurons:,} neurons on target '{args.target}'.")
    print(f"A disc of radius {args.radius:g} px crosses the 128x128 input at {args.speed:g} px/s.\n")
    header = "true  " + "".join(f"{'ds_' + str(a):>8}" for a in DIRECTIONS) + "   winner  readout  (peak)   ok"
    print(header)
    rows, n_ok, sim_ms, wall = [], 0, 0.0, 0.0
    for angle in directions:
        events, duration = moving_disc(angle, args.speed, radius=args.radius)
        t0 = time.perf_counter()
        rec = program.run(events, duration)
        wall += time.perf_counter() - t0
        sim_ms += duration
        counts = ds_counts(rec)
        win = winning_direction(rec)
        est = readout_angle(rec)
        peaks = readout_peaks(rec)
        ok = win == angle and peaks and max(angle_error(p, angle) for p in peaks) <= 20
        n_ok += bool(ok)
        peak = f"{peaks[len(peaks) // 2]:.0f}" if peaks else "-"
        est_s = f"{est:6.1f}" if est is not None else "     -"
        print(f"{angle:>4}  " + "".join(f"{counts[a]:>8,}" for a in DIRECTIONS)
              + f"   {str(win):>6}  {est_s}   {peak:>5}   {'yes' if ok else 'NO'}")
        rows.append((angle, counts, rec))
    print(f"\n{n_ok}/{len(directions)} directions decoded correctly "
          f"(winning DS population = true direction, readout peak within 20 deg).")
    print(f"Simulated {sim_ms:,.0f} ms in {wall:.1f} s ({sim_ms / 1000 / max(wall, 1e-9):.1f}x real time).")
    if args.plot:
        _plot(rows, graph, args.plot, args.speed)
        print(f"wrote {args.plot}")
    return 0 if n_ok == len(directions) else 1


def _plot(rows, graph, path, speed):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from pinball_model import DIRECTIONS
    from pinball_model.decode import readout_counts

    fig, axes = plt.subplots(2, len(rows), figsize=(2.2 * len(rows), 4.4), squeeze=False)
    for k, (angle, counts, rec) in enumerate(rows):
        ax = axes[0, k]
        ax.bar(range(len(DIRECTIONS)), [counts[a] for a in DIRECTIONS],
               color=["tab:red" if a == angle else "tab:gray" for a in DIRECTIONS])
        ax.set_xticks(range(len(DIRECTIONS)), [str(a) for a in DIRECTIONS], rotation=90, fontsize=7)
        ax.set_title(f"true {angle} deg", fontsize=9)
        if k == 0:
            ax.set_ylabel("DS spikes")
        ax = axes[1, k]
        ax.plot(np.arange(36) * 10, readout_counts(rec), "k-")
        ax.axvline(angle, color="tab:red", lw=1)
        ax.set_xticks([0, 90, 180, 270], ["0", "90", "180", "270"], fontsize=7)
        if k == 0:
            ax.set_ylabel("readout spikes")
        ax.set_xlabel("readout angle (deg)", fontsize=7)
    fig.suptitle(f"sP network, disc at {speed:g} px/s: DS populations (top) and angle readout (bottom)")
    fig.tight_layout()
    savefig(fig, path, dpi=100)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="snn-pinball", description="The neuromorphic pinball study on snn-compile.")
    ap.add_argument("--version", action=VersionAction,
                    help="print the version and the source fingerprint of the code that computes results, and exit")
    sub = ap.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="direction selectivity of the sP network on a synthetic moving disc")
    d.add_argument("--speed", type=float, default=500.0, help="ball speed in px/s (default 500)")
    d.add_argument("--direction", type=int, choices=[0, 45, 90, 135, 180, 225, 270, 315],
                   help="one direction in deg (default: all 8)")
    d.add_argument("--radius", type=float, default=15.0, help="disc radius in px (default 15)")
    d.add_argument("--target", default="reference", choices=sorted(TARGETS), help="backend (default reference)")
    d.add_argument("--network", help="network YAML (default: pinball_model/pinball.yaml)")
    d.add_argument("--plot", metavar="FILE.png", help="save a figure of DS and readout activity")
    d.set_defaults(func=demo)
    from .sim_commands import add_subcommands as add_sim_subcommands

    add_sim_subcommands(sub)  # record, play, frames
    from .reproduce_command import add_subcommand as add_reproduce

    add_reproduce(sub)
    from .calibrate_command import add_subcommand as add_calibrate_speed

    add_calibrate_speed(sub)  # calibrate-speed
    from .tune_command import add_subcommand as add_tune

    add_tune(sub)  # tune: the low-latency network's parameter search
    from .loop_command import add_subcommands as add_loop

    add_loop(sub)  # loop: the closed loop on any backend
    from .live_command import add_subcommands as add_live

    add_live(sub)  # live, serve-events, calibrate: the physical demonstrator
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_command("snn-pinball", args.func, args)


if __name__ == "__main__":
    sys.exit(main())
