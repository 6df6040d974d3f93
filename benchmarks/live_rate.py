"""The live loop at a real sensor's rate: the Prophesee spinning dot (10.8 M events/s) replayed at ×k.

    .venv/bin/python benchmarks/live_rate.py [--repeats 5] [--speeds 0.077,0.3,1] [--out benchmarks/results/live_rate]

For each speed, the recording is replayed ``--repeats`` times through the live loop on the torch
backend, from the file at wall-clock pace (``--realtime``) and over the DV network protocol (the file
served by ``snn-pinball serve-events`` in its own process), with the paper's fixed AECP count (500,
``--no-grow``) and with packages that grow under load (``--grow``, the command's default). The packages
of all repeats are pooled: the share decided before their deadline, event -> decision p50/p99, merges.
Then the fastest speed that holds the deadline (>= 99 % on time, pooled) on the file, with and without
growth, searched over ``--search``; and where a package's time goes (crop, packaging, network step,
decode of spikes, policy), per package, at x1 with growth. Not a test: shared, noisy machines.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DOT = ROOT.parent / "shared" / "data" / "prophesee_gen3_spinning_dot_evt2.raw"
TABLE = ROOT / "tables" / "prophesee_spinning_dot.yaml"


class Timed:
    """Wraps a bound method; adds its wall time to ``acc[label]``."""

    def __init__(self, acc, label, fn):
        self.acc, self.label, self.fn = acc, label, fn

    def __call__(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return self.fn(*a, **k)
        finally:
            self.acc[self.label] += time.perf_counter() - t0


def one_run(program, table, source, grow: bool, stages=None) -> dict:
    from closed_loop.actuators import make_actuator
    from closed_loop.live import LiveLoop

    loop = LiveLoop(program, source, make_actuator("none"), table, grow=grow)
    if stages is not None:  # instance attributes shadow the methods: this loop only
        loop.warm_up()
        for obj, name, label in ((table, "to_input", "crop (table ROI)"), (loop.decoder, "decode", "decode of spikes"),
                                 (loop.policy, "act", "policy")):
            object.__setattr__(obj, name, Timed(stages, label, getattr(obj, name)))  # the table is frozen
        step = program.step
        program.step = Timed(stages, "network step", step)
        loop.warm_up = lambda: None
        import events.packaging as packaging

        feed = packaging.StreamPackager.feed
        packaging.StreamPackager.feed = lambda self, *a, **k: Timed(stages, "packaging (AECP)", feed)(self, *a, **k)
        try:
            return loop.run()
        finally:
            packaging.StreamPackager.feed = feed
            del program.step
            for obj, name in ((table, "to_input"), (loop.decoder, "decode"), (loop.policy, "act")):
                object.__delattr__(obj, name)
    return loop.run()


def pooled(reports: list[dict]) -> dict:
    with_deadline = sum(r["steps"] - 1 for r in reports)
    missed = sum(r["deadline_misses"] for r in reports)
    lat = np.concatenate([np.asarray(r["_latencies"]) for r in reports]) if reports else np.zeros(0)
    # without each replay's last package of events: over DV the stream does not say it ended (the server
    # hangs up 0.2 s later), so that package closes on AECP's 16.7 ms limit, not on its count
    inner = np.concatenate([np.asarray(r["_latencies"][:r["_last_events"]]) for r in reports]) if reports \
        else np.zeros(0)
    return {"runs": len(reports), "steps": sum(r["steps"] for r in reports), "with_deadline": with_deadline,
            "missed": missed, "on_time": 1.0 - missed / with_deadline if with_deadline else 1.0,
            "p50": float(np.percentile(lat, 50)) if len(lat) else None,
            "p99": float(np.percentile(lat, 99)) if len(lat) else None,
            "p99_but_last": float(np.percentile(inner, 99)) if len(inner) else None,
            "merged": sum(r["packages_merged"] for r in reports),
            "n_evt_max": max((r["package_growth"]["n_evt_max"] or 0) for r in reports),
            "events_in": sum(r["events_in"] for r in reports),
            "events_stepped": sum(r["events_stepped"] for r in reports)}


def replayed(program, table, sources, repeats, grow, **loop_kw) -> list[dict]:
    """The live loop over ``repeats`` sources of ``sources`` (a generator that opens each when asked, so
    each loop warms up before its source is opened: a DV server streams from the connection on), its
    report with the per-package latencies added."""
    from closed_loop.live import LiveLoop

    out = []
    try:
        for _ in range(repeats):
            loop = LiveLoop(program, None, _null(), table, grow=grow, **loop_kw)
            loop.warm_up()
            loop.source = next(sources)
            r = loop.run()
            r["_latencies"] = [x.latency_ms for x in loop.records]
            r["_last_events"] = max((x.index for x in loop.records if x.events), default=0)
            out.append(r)
    finally:
        sources.close()  # the last source's server stops
    return out


def file_runs(program, table, speed, grow, repeats):
    from events.live import FileSource

    return replayed(program, table, (FileSource(str(DOT), realtime=True, speed=speed) for _ in range(repeats)),
                    repeats, grow)


def served(speed, repeats):
    """The recording served over the DV network protocol (``snn-pinball serve-events``, its own process),
    once per repeat; each yields the source connected to it, the server stopped after."""
    exe = Path(sys.executable).parent / "snn-pinball"
    for _ in range(repeats):
        port = free_port()
        server = subprocess.Popen([str(exe), "serve-events", str(DOT), "--port", str(port), "--speed", str(speed)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            yield connect(port)
        finally:
            server.kill()
            server.wait()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connect(port: int):
    """A ``NetworkSource`` on a server just started on this machine: it needs a moment to listen."""
    from events.live import NetworkSource

    for _ in range(99):
        try:
            return NetworkSource("127.0.0.1", port)
        except Exception:  # noqa: BLE001 - not listening yet
            time.sleep(0.1)
    return NetworkSource("127.0.0.1", port)  # the last try says why it failed


def dv_runs(program, table, speed, grow, repeats):
    return replayed(program, table, served(speed, repeats), repeats, grow, stall_s=2.0)


def _speed(speed) -> str:
    return "none of them" if speed is None else f"x{speed:g}"


def _null():
    from closed_loop.actuators import make_actuator

    return make_actuator("none")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="replays per case, pooled (default 5)")
    ap.add_argument("--speeds", default="0.077,0.3,1", help="replay speeds of the table (default 0.077,0.3,1)")
    ap.add_argument("--search", default="0.05,0.077,0.1,0.15,0.2,0.3,0.5,0.7,1,1.5,2,3",
                    help="speeds searched for the fastest that holds the deadline")
    ap.add_argument("--no-dv", action="store_true", help="leave out the DV network runs")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "live_rate")
    args = ap.parse_args()
    import warnings

    warnings.simplefilter("ignore")
    from backends import compile
    from closed_loop.table_file import load_table
    from events.live import FileSource
    from pinball_model import PINBALL_YAML
    from snn_graph import load

    program = compile(load(PINBALL_YAML), "torch")
    table = load_table(TABLE)
    t0 = time.perf_counter()
    n_dec = len(FileSource(str(DOT), realtime=False).ev)
    decode_s = time.perf_counter() - t0
    rows, results = [], {}
    for speed in [float(x) for x in args.speeds.split(",")]:
        for via in ("file",) + (() if args.no_dv else ("dv",)):
            for grow in (False, True):
                runs = (file_runs if via == "file" else dv_runs)(program, table, speed, grow, args.repeats)
                p = pooled(runs)
                results[f"{via} x{speed:g} {'grow' if grow else 'fixed 500'}"] = p
                rows.append(f"| {via} | x{speed:g} | {'grow' if grow else 'fixed 500'} | {p['steps']} | "
                            f"{p['missed']} of {p['with_deadline']} | {100 * p['on_time']:.1f} % | "
                            f"{p['p50']:.2f} / {p['p99']:.2f} / {p['p99_but_last']:.2f} | {p['merged']} | {p['n_evt_max']} | "
                            f"{p['events_stepped']:,} of {p['events_in']:,} in |")
                print(rows[-1], flush=True)
    fastest = {}
    for grow in (False, True):
        best = None
        for speed in [float(x) for x in args.search.split(",")]:
            p = pooled(file_runs(program, table, speed, grow, args.repeats))
            if p["on_time"] >= 0.99:
                best = speed
            print(f"search {'grow' if grow else 'fixed'} x{speed:g}: {100 * p['on_time']:.1f} % on time", flush=True)
        fastest["grow" if grow else "fixed 500"] = best
    stages = defaultdict(float)
    reps = []
    for _ in range(args.repeats):
        r = one_run(program, table, FileSource(str(DOT), realtime=True, speed=1.0), True, stages)
        reps.append(r)
    n_pk = sum(r["steps"] for r in reps)
    lines = ["# The live loop at the sensor's rate: the Prophesee spinning dot", "",
             f"`benchmarks/live_rate.py --repeats {args.repeats}`, torch backend, 2 cores. The recording: "
             f"{n_dec:,} events in 50 ms (10.8 M events/s); reading and decoding the RAW file: "
             f"{decode_s * 1000:.0f} ms ({n_dec / decode_s / 1e6:.1f} M events/s). Packages of all repeats pooled.", "",
             "Each replay's last package holds the recording's last events; over DV, which does not say that the "
             "stream ended, it closes on AECP's 16.7 ms limit. The third latency figure leaves it out (and the empty packages after it).", "",
             "| source | speed | packaging | steps | deadline misses | on time | event -> decision p50 / p99 / "
             "p99 but each replay's last ms "
             "| merged | largest count | ON events stepped, of all in |", "|---|---|---|---|---|---|---|---|---|---|", *rows, "",
             "Fastest speed that holds the deadline (>= 99 % on time, pooled, from the file) over "
             f"{args.search}: fixed 500: {_speed(fastest['fixed 500'])}, grow: {_speed(fastest['grow'])}.", "",
             f"Where a package's time goes at x1 with growth ({n_pk} packages, mean per package):", "",
             "| stage | ms per package |", "|---|---|",
             *[f"| {k} | {1000 * v / max(n_pk, 1):.3f} |" for k, v in stages.items()], ""]
    text = "\n".join(lines)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.md").write_text(text)
    (args.out / "results.json").write_text(json.dumps({"cases": results, "fastest": fastest,
                                                        "stages_s": dict(stages), "packages": n_pk}, indent=1))
    print(text)


if __name__ == "__main__":
    main()
