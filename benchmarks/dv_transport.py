"""Where a DV network packet's time goes: the spinning dot served over the DV protocol, timed at both ends.

    .venv/bin/python benchmarks/dv_transport.py [--runs 8] [--server-nice 0 19] [--idle-writer off on]
        [--out benchmarks/results/dv_transport.md]

The server (``events.live.serve_file`` in its own process, as ``snn-pinball serve-events`` runs it) logs
when it wrote each 1 ms chunk and how long the write took; the live loop (torch backend, packages that
grow, the paper's policy) reads the stream with ``NetworkSource`` and logs when it read each chunk. Both
ends read the one monotonic clock of this machine, so per run: the server's lateness against its own
first write, write -> read per chunk, the most batches the guard held for a busy loop, and the loop's
deadline misses and latencies. ``--server-nice`` runs the server at each of the given niceness values,
interleaved run by run (dv-processing's writer spins a core for as long as it exists; niced, it gives way
to the loop when both want the CPU). ``--idle-writer`` runs the writer's own threads under SCHED_IDLE
(``serve_file(idle_writer=True)``, its default) or not, each in turn with each niceness. Not a test:
shared, noisy machines.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SERVER = """
import json, os, sys, time
sys.path.insert(0, {root!r})
import dv_processing as dv
os.nice(int(sys.argv[4]))
log = []


class Timed(dv.io.NetworkWriter):
    def writeEvents(self, store):
        t = time.monotonic()
        super().writeEvents(store)
        log.append((t, time.monotonic(), int(store.getHighestTime())))


dv.io.NetworkWriter = Timed
from events.live import serve_file
serve_file(sys.argv[1], int(sys.argv[2]), log=lambda *a: None, idle_writer=sys.argv[5] == "on")
json.dump(log, open(sys.argv[3], "w"))
os._exit(0)
"""


def one_run(program, table, server_py: Path, out: Path, nice: int = 0, idle: str = "on") -> dict:
    from benchmarks.live_rate import DOT, _null, connect, free_port
    from closed_loop.live import LiveLoop

    port = free_port()
    server = subprocess.Popen([sys.executable, str(server_py), str(DOT), str(port), str(out), str(nice), idle])
    loop = LiveLoop(program, None, _null(), table, grow=True, stall_s=2.0)
    loop.warm_up()  # before connecting: the server streams from then on
    src = connect(port)
    reads = []

    class Logged:
        """The source, each chunk's read time and the guard's backlog noted."""

        def __getattr__(self, name):
            return getattr(src, name)

        def __iter__(self):
            return self

        def __next__(self):
            c = next(src)
            if len(c.events):
                reads.append((c.arrival_s, int(c.events["t"][-1]), len(src._kept)))
            return c

        def close(self):
            src.close()

    loop.source = Logged()
    report = loop.run()
    server.wait(10)
    writes = json.loads(out.read_text())
    written = {t: w for _, w, t in writes}
    t_first, cam_first = writes[0][0], writes[0][2]
    lat = np.array([r.latency_ms for r in loop.records])
    return {"nice": nice, "idle": idle, "packages": len(loop.records), "misses": report["deadline_misses"],
            "with_deadline": report["steps"] - 1, "latency_p50_ms": float(np.median(lat)),
            "write_ms_p50": float(np.median([(b - a) * 1e3 for a, b, _ in writes])),
            "server_late_max_ms": float(max((a - t_first - (t - cam_first) / 1e6) * 1e3 for a, _, t in writes)),
            "write_to_read_ms": [(r - written[t]) * 1e3 for r, t, _ in reads if t in written],
            "guard_held_max": max((k for _, _, k in reads), default=0)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--read-ms", type=float, help="NetworkSource.read_s in ms (default: the source's own; "
                    "2 asks as seldom as it did before, once per empty chunk)")
    ap.add_argument("--server-nice", type=int, nargs="+", default=[0], help="the server's niceness, each in turn")
    ap.add_argument("--idle-writer", choices=("off", "on"), nargs="+", default=["on"],
                    help="the writer's threads under SCHED_IDLE or not, each in turn")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "dv_transport.md")
    args = ap.parse_args()
    import warnings

    warnings.simplefilter("ignore")
    from backends import compile
    from benchmarks.live_rate import DOT, TABLE, _null
    from closed_loop.live import LiveLoop
    from closed_loop.table_file import load_table
    from events.live import FileSource, NetworkSource
    from pinball_model import PINBALL_YAML
    from snn_graph import load

    if args.read_ms is not None:
        NetworkSource.read_s = args.read_ms / 1000.0
    program = compile(load(PINBALL_YAML), "torch")
    table = load_table(TABLE)
    for _ in range(2):  # caches and compiled code warm, as benchmarks/live_rate.py has them by its DV rows
        LiveLoop(program, FileSource(str(DOT), realtime=True), _null(), table, grow=True).run()
    tmp = Path(tempfile.mkdtemp())
    server_py = tmp / "server.py"
    server_py.write_text(SERVER.format(root=str(ROOT)))
    runs = []
    cases = [(nice, idle) for nice in args.server_nice for idle in args.idle_writer]
    for k in range(args.runs * len(cases)):
        nice, idle = cases[k % len(cases)]
        r = one_run(program, table, server_py, tmp / f"writes{k}.json", nice, idle)
        runs.append(r)
        w = np.array(r["write_to_read_ms"])
        print(f"run {k} (server nice {nice}, idle writer {idle}): {r['misses']} of {r['with_deadline']} missed, latency p50 {r['latency_p50_ms']:.2f} ms | "
              f"write p50 {r['write_ms_p50']:.3f} ms, server late <= {r['server_late_max_ms']:.1f} ms | "
              f"write -> read p50 {np.median(w):.2f} max {w.max():.1f} ms | guard held <= {r['guard_held_max']}",
              flush=True)
    pooled = []
    for nice, idle in cases:
        mine = [r for r in runs if (r["nice"], r["idle"]) == (nice, idle)]
        missed = sum(r["misses"] for r in mine)
        due = sum(r["with_deadline"] for r in mine)
        pooled.append(f"server nice {nice}, idle writer {idle}: {missed} of {due} packages missed "
                      f"({100 * (1 - missed / due):.1f} % on time)")
    lines = ["# A DV packet's time, at both ends: the spinning dot at x1", "",
             f"`benchmarks/dv_transport.py --runs {args.runs}"
             f"{'' if args.read_ms is None else f' --read-ms {args.read_ms:g}'}"
             f"{'' if args.server_nice == [0] else ' --server-nice ' + ' '.join(map(str, args.server_nice))}"
             f"{'' if args.idle_writer == ['on'] else ' --idle-writer ' + ' '.join(args.idle_writer)}`: torch "
             f"backend, growing packages, the server in its own process, read poll {NetworkSource.read_s * 1e3:g} ms. "
             f"Pooled: {'; '.join(pooled)}.", "",
             "| run | server nice | idle writer | missed | latency p50 ms | server write p50 ms | server late, max ms | write -> read p50 / max ms "
             "| batches the guard held, max |", "|---|---|---|---|---|---|---|---|---|"]
    for k, r in enumerate(runs):
        w = np.array(r["write_to_read_ms"])
        lines.append(f"| {k} | {r['nice']} | {r['idle']} | {r['misses']} of {r['with_deadline']} | {r['latency_p50_ms']:.2f} | {r['write_ms_p50']:.3f} | "
                     f"{r['server_late_max_ms']:.1f} | {np.median(w):.2f} / {w.max():.1f} | {r['guard_held_max']} |")
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
