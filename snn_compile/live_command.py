"""``snn-pinball live``, ``serve-events`` and ``calibrate``: the physical demonstrator's loop.

    snn-pinball live --events SOURCE --actuator TARGET [--table TABLE.yaml] [--backend torch]
    snn-pinball serve-events FILE --port 7777 [--speed K]
    snn-pinball calibrate --events FILE --table TABLE.yaml --out calibration.png

SOURCE: ``dv://HOST:PORT`` (a DV network stream), ``camera`` (dv-processing),
``sim`` (PinballSim in real time, with ``--actuator sim``), or an event file
(replayed at wall-clock pace with ``--realtime``). TARGET: ``udp://HOST:PORT``,
``tcp://HOST:PORT``, ``serial:///dev/ttyUSB0?baud=115200``, ``sim`` or
``none``. See docs/live.md.
"""

from __future__ import annotations

import argparse
import sys

from closed_loop.loop import LOOPS
from events.packaging import packer_from_name


def _check_table(table, source):
    from snn_graph.errors import InputError

    if tuple(table.sensor) != tuple(source.sensor):
        raise InputError(f"the table {table.name!r} is for a {table.sensor[0]}x{table.sensor[1]} sensor, the "
                         f"stream's is {source.sensor[0]}x{source.sensor[1]}",
                         fix="give --table TABLE.yaml with this camera's sensor size and ROI (docs/live.md)")


def cmd_live(args) -> int:
    from backends import compile
    from closed_loop.actuators import make_actuator
    from closed_loop.live import LiveLoop, summary_lines
    from closed_loop.live_sources import open_source
    from snn_graph import load
    from pinball_model import PINBALL_YAML

    if args.write_table:
        from closed_loop.table_file import from_sim

        print("wrote", from_sim().save(args.write_table))
        return 0
    if not args.events:
        print("snn-pinball live: error: --events SOURCE is required (see --help)", file=sys.stderr)
        return 2
    from closed_loop.loop import loop_settings
    from closed_loop.table_file import from_sim, load_table

    actuator = make_actuator(args.actuator, hold_ms=args.hold_ms)
    program = compile(load(args.network or PINBALL_YAML), args.backend)
    table = load_table(args.table) if args.table else from_sim()
    packer = packer_from_name(args.packaging, args.n_evt, args.dt_max)
    tracked = {k: v for k, v in loop_settings(args.loop).items() if k in ("phi_source", "track_n", "rearm_px")}
    loop = LiveLoop(program, None, actuator, table, packer, behind=args.behind, stall_s=args.stall_s,
                    max_s=args.max_s, horizon=args.horizon, out=args.out, progress=not args.quiet and sys.stderr.isatty(),
                    grow=args.grow, **tracked)
    loop.warm_up()  # before the stream is opened: a live stream does not wait for compiled code
    source = open_source(args.events, realtime=args.realtime or args.events == "sim", speed=args.speed,
                         actuator=actuator, **({"n_episodes": args.episodes, "max_s": args.max_s or 60.0}
                                               if args.events == "sim" else {}))
    _check_table(table, source)
    loop.source = source
    report = loop.run()
    for line in summary_lines(report):
        print(line)
    if args.out:
        print(f"wrote {args.out}/live_report.md, live_report.json, live_packages.csv")
    return 0


def cmd_serve(args) -> int:
    from events.live import serve_file

    n = serve_file(args.file, args.port, host=args.host, speed=args.speed, wait_client_s=args.wait_s)
    sys.stdout.flush()
    # dv-processing's NetworkWriter blocks in its destructor while a client is still connected:
    # leave without running it (everything written has been sent)
    import os

    os._exit(0 if n else 1)


def cmd_calibrate(args) -> int:
    from closed_loop.table_file import load_table
    from events.files import read_events
    from experiments.frames import draw_table_check

    table = load_table(args.table)
    events = read_events(args.events)
    out = draw_table_check(table, events, args.out, window_ms=args.window_ms, at_ms=args.at_ms)
    print(f"wrote {out}: the ROI on the sensor (left) and the flippers and strike regions on the input (right)")
    return 0


def add_subcommands(sub) -> None:
    p = sub.add_parser("live", help="the live loop: live events -> network -> policy -> real flippers",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--events", help="dv://HOST:PORT, camera, sim, or an event file")
    p.add_argument("--actuator", default="none",
                   help="udp://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyUSB0?baud=115200, sim or none (default)")
    p.add_argument("--table", help="TABLE.yaml: ROI, flippers, strike regions (default: the simulated table's)")
    p.add_argument("--backend", default="torch", help="snn-compile target with step() (default torch)")
    p.add_argument("--network", help="network YAML (default: pinball_model/pinball.yaml)")
    p.add_argument("--realtime", action="store_true", help="replay a file at wall-clock pace (x --speed)")
    p.add_argument("--speed", type=float, default=1.0, help="replay pace: k times wall-clock speed (default 1)")
    p.add_argument("--packaging", choices=["aecp", "cti"], default="aecp", help="event packaging (default aecp)")
    p.add_argument("--n-evt", type=int, default=500, help="AECP events per package (default 500)")
    p.add_argument("--grow", action=argparse.BooleanOptionalAction, default=True,
                   help="under load, let an AECP package's count grow by powers of two (up to 64 x --n-evt) so "
                        "that a package lasts twice the step it costs; the report says how far (default on; "
                        "--no-grow keeps --n-evt)")
    p.add_argument("--dt-max", type=float, default=16.7, help="AECP/CTI window in ms (default 16.7)")
    p.add_argument("--behind", choices=["merge", "drop"], default="merge",
                   help="when packages queue up: merge them into one step (default) or step only the newest")
    p.add_argument("--horizon", choices=["measured", "paper"], default="measured",
                   help="prediction horizon: package + network latency + the time already spent (default), "
                        "or the paper's package + network latency")
    p.add_argument("--loop", choices=list(LOOPS), default="paper",
                   help="decoder and re-arming of closed_loop.loop.LOOPS: paper (default) or tracked (velocity "
                        "from a least-squares track, one strike per approach); the table file keeps its "
                        "strike-region size")
    p.add_argument("--hold-ms", type=float, default=100.0, help="how long the board holds a flipper up (default 100)")
    p.add_argument("--stall-s", type=float, default=5.0,
                   help="end when the stream is silent this long while the loop waits on it (default 5; "
                        "stepping the network does not count)")
    p.add_argument("--max-s", type=float, help="end after this much wall time")
    p.add_argument("--episodes", type=int, default=3, help="--events sim: balls to play (default 3)")
    p.add_argument("--out", help="folder for live_report.md/.json and live_packages.csv")
    p.add_argument("--write-table", metavar="FILE", help="write the simulated table's TABLE.yaml and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_live)

    s = sub.add_parser("serve-events", help="publish an event file as a DV network stream (a camera stand-in)")
    s.add_argument("file", help="an event file (any format snn-compile reads)")
    s.add_argument("--port", type=int, default=7777, help="TCP port (default 7777)")
    s.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    s.add_argument("--speed", type=float, default=1.0, help="k times wall-clock pace (default 1)")
    s.add_argument("--wait-s", type=float, default=30.0, help="how long to wait for a client (default 30)")
    s.set_defaults(func=cmd_serve)

    c = sub.add_parser("calibrate", help="draw a TABLE.yaml's ROI, flippers and strike regions over a recording")
    c.add_argument("--events", required=True, help="an event file of the physical table")
    c.add_argument("--table", required=True, help="TABLE.yaml to check")
    c.add_argument("--out", default="calibration.png", help="picture to write (default calibration.png)")
    c.add_argument("--window-ms", type=float, default=50.0, help="events accumulated into the pseudo-frame")
    c.add_argument("--at-ms", type=float, help="where the window starts (default: the busiest window)")
    c.set_defaults(func=cmd_calibrate)
