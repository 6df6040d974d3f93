"""Speed of the simulation layer: simulated seconds per wall-clock second.

Interactive PinballSim (physics) + 60 Hz display (numpy rendering) + EVK4
event camera on the 128 x 128 ROI, headless, one core; with and without
flipper activity, and the minimal sim for comparison. Goal (issue 14): >= 60x real time.

    PYTHONPATH=. python benchmarks/sim_speed.py [--seconds 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sim.display import Display
from sim.minimal import MinimalSim
from sim.pinball import PinballSim
from sim.pipeline import record


def bench(label, make_sim, seconds, policy=None, display=None):
    sim = make_sim()
    t0 = time.perf_counter()
    ev, gt = record(sim, seconds, display or Display(60.0), policy=policy)
    wall = time.perf_counter() - t0
    print(f"{label:<44} {seconds / wall:6.1f}x real time  ({seconds:g} s in {wall:.2f} s, "
          f"{len(ev) / seconds / 1000:.0f} kev/s)")
    return seconds / wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=30.0)
    a = ap.parse_args()
    s = a.seconds
    record(PinballSim("binary", seed=0), 0.5, Display(60.0))  # load the compiled camera and renderer first
    rng = np.random.default_rng(0)
    presses = lambda info: (bool(rng.random() < 0.05), bool(rng.random() < 0.05))  # noqa: E731  ~3/s each
    bench("interactive binary, no presses", lambda: PinballSim("binary", seed=1), s)
    bench("interactive binary, ~3 presses/s per flipper", lambda: PinballSim("binary", seed=1), s, presses)
    bench("interactive solid, ~3 presses/s per flipper", lambda: PinballSim("solid", seed=1), s, presses)
    bench("minimal line 1000 px/s", lambda: MinimalSim("line", 45, speed=1000, duration_s=s), s)
    bench("minimal line 1000 px/s, ideal display", lambda: MinimalSim("line", 45, speed=1000, duration_s=s),
          min(s, 5.0), display=Display(None))


if __name__ == "__main__":
    main()
