"""Speed of the reference simulator on the full sP network (24,620 neurons).

Prints simulated ms per wall second for a ball crossing the input (8
directions at 500 px/s), for sensor-like noise, and for silence, all in one
process run so the figures compare. Not a test: these machines are shared.

    .venv/bin/python benchmarks/reference_speed.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from backends.reference import ReferenceProgram
from pinball_model import DIRECTIONS, load_pinball
from sim.synthetic import moving_disc, noise_events


def measure(program, events, duration, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        rec = program.run(events, duration)
        best = min(best, time.perf_counter() - t0)
    return best, sum(rec.counts().values())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the fastest counts (default 3)")
    args = ap.parse_args()
    graph = load_pinball()
    t0 = time.perf_counter()
    program = ReferenceProgram(graph, progress=False)
    build = time.perf_counter() - t0
    print(f"reference simulator, sP network {graph.n_neurons:,} neurons; {platform.processor() or platform.machine()}, "
          f"numpy {np.__version__}; build {build * 1000:.0f} ms")
    print(f"{'input':<28}{'sim ms':>8}{'wall s':>9}{'spikes':>9}{'sim ms / wall s':>17}{'x real time':>13}")
    cases = [(f"ball {a:>3} deg, 500 px/s", *moving_disc(a, 500)) for a in DIRECTIONS]
    cases.append(("noise 1 Hz/px (both pol.)", noise_events(1.0, 1000.0), 1000.0))
    cases.append(("no input", None, 1000.0))
    total_ms = total_wall = 0.0
    for name, events, duration in cases:
        wall, spikes = measure(program, events, duration, args.repeat)
        if name.startswith("ball"):
            total_ms += duration
            total_wall += wall
        print(f"{name:<28}{duration:>8.0f}{wall:>9.3f}{spikes:>9,}{duration / wall:>17.0f}{duration / 1000 / wall:>13.2f}")
    print(f"{'all ball runs':<28}{total_ms:>8.0f}{total_wall:>9.3f}{'':>9}{total_ms / total_wall:>17.0f}"
          f"{total_ms / 1000 / total_wall:>13.2f}")


if __name__ == "__main__":
    main()
