"""Lava's cost beside the reference, in one run: start-up and per-step time on the sP network.

    .venv/bin/python benchmarks/lava_cost.py [--json benchmarks/results/lava.json]

Each target runs the 45 deg ball for 100 and for 1000 steps; the per-step cost is the
difference over 900 steps, the start-up what remains of the 100-step run.
"""

import argparse
import json
import time
from pathlib import Path

import snn_graph
from backends import compile
from events.synthetic import moving_disc

ROOT = Path(__file__).resolve().parents[1]


def timed(graph, target, events, ms):
    t0 = time.perf_counter()
    compile(graph, target).run(events[events["t"] < ms * 1000], ms)
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    g = snn_graph.load(ROOT / "pinball_model" / "pinball.yaml")
    ev, _ = moving_disc(45, 500)
    ev = ev.copy()
    ev["t"] %= 400_000  # the ball crosses again every 400 ms: activity throughout the 1000 steps
    ev = ev[ev["t"].argsort(kind="stable")]
    out = {}
    for target in ("reference", "lava"):
        short, long = timed(g, target, ev, 100.0), timed(g, target, ev, 1000.0)
        per_step = (long - short) / 900
        out[target] = {"100_steps_s": round(short, 3), "1000_steps_s": round(long, 3),
                       "per_step_ms": round(1000 * per_step, 3), "startup_s": round(short - 100 * per_step, 3)}
        print(f"{target:<10} 100 steps {short:6.2f} s  1000 steps {long:6.2f} s  "
              f"per step {1000 * per_step:6.2f} ms  start-up {short - 100 * per_step:5.2f} s")
    print(f"lava / reference per step: {out['lava']['per_step_ms'] / out['reference']['per_step_ms']:.1f}x")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
