"""A DV network-stream peer for the live tests, run as its own process:

    python tests/dv_peer.py EVENTS.npy PORT [--stall-after-s S --stall-s T] [--garbage]

serves the events with ``events.live.serve_file`` (dv-processing's
``NetworkWriter``, the real protocol peer of ``NetworkReader``) at wall-clock
pace, its writer's threads at normal priority; with ``--stall-after-s`` it serves only the first S seconds, then holds
the connection open without sending for T seconds, then closes. With
``--garbage`` it is a plain TCP server that answers a client with junk bytes
instead of a DV stream. It leaves with ``os._exit``: the writer's destructor
blocks while a client is connected.
"""

import argparse
import os
import socket
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from events.live import serve_file  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("events")
    ap.add_argument("port", type=int)
    ap.add_argument("--stall-after-s", type=float)
    ap.add_argument("--stall-s", type=float, default=0.0)
    ap.add_argument("--garbage", action="store_true")
    args = ap.parse_args()
    if args.garbage:
        srv = socket.create_server(("127.0.0.1", args.port))
        conn, _ = srv.accept()
        conn.sendall(bytes(range(256)) * 8)
        time.sleep(1.0)
        os._exit(0)
    ev = np.load(args.events)
    if args.stall_after_s is not None:
        ev = ev[ev["t"] - ev["t"][0] < args.stall_after_s * 1e6]
    # the writer's threads at their normal priority: under SCHED_IDLE (serve_file's default, which keeps a stand-in
    # camera off the live loop's core) they get almost nothing while every core is busy, and a suite's other
    # worker can keep both busy: the game test's stream then sent nothing for 5 s and ended "stalled"
    serve_file(args.events, args.port, events=ev, sensor_size=(128, 128), log=lambda *a: None, idle_writer=False)
    time.sleep(args.stall_s)
    os._exit(0)


if __name__ == "__main__":
    main()
