"""A cold Brian2 C++ standalone build of the pinball network, by make's job count, side by side in one run.

    .venv/bin/python benchmarks/brian2_make_jobs.py [--jobs 0 2 4] [--batch 9] [--out benchmarks/results/brian2_make_jobs.md]

Each build starts from an empty build cache (SNN_COMPILE_BUILD_CACHE, a fresh folder), so every code
object is compiled; job count 0 is make's unlimited ``-j`` (Brian2's default). The build runs 20 ms of
the 45 deg ball and the spikes of every build are checked equal. The order of the builds is
interleaved over ``--repeats`` rounds so that a change in the machine's load falls on all of them.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def build(graph, batch: int, jobs: int, events) -> tuple[float, dict]:
    from backends.brian2 import Brian2Program

    with tempfile.TemporaryDirectory(prefix="b2jobs_") as cache:
        os.environ["SNN_COMPILE_BUILD_CACHE"] = cache
        os.environ["SNN_COMPILE_MAKE_JOBS"] = str(jobs)
        t0 = time.perf_counter()
        recs = Brian2Program(graph, device="cpp_standalone", batch=batch).run([events] * batch, 20.0)
        wall = time.perf_counter() - t0
    return wall, {k: (v[0].tolist(), v[1].tolist()) for k, v in recs[0].spikes.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, nargs="+", default=[0, 2, 4], help="make job counts (0: unlimited)")
    ap.add_argument("--batch", type=int, default=9, help="streams per build (the test suite's: 9)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--out", type=Path, help="write the table here (Markdown)")
    args = ap.parse_args(argv)
    from events.synthetic import moving_disc
    from pinball_model import load_pinball

    graph = load_pinball()
    ev, _ = moving_disc(45, 20)
    ev = ev[ev["t"] < 20_000]
    times: dict[int, list[float]] = {j: [] for j in args.jobs}
    first = None
    for _ in range(args.repeats):
        for j in args.jobs:
            wall, spikes = build(graph, args.batch, j, ev)
            first = first or spikes
            assert spikes == first, f"-j {j} spiked differently"
            times[j].append(wall)
            print(f"make -j {j or '(unlimited)'}: {wall:.1f} s", flush=True)
    lines = [f"# Brian2 standalone, cold build of the pinball network (batch {args.batch}), by make's jobs",
             "", f"{len(os.sched_getaffinity(0))} CPUs, Python {platform.python_version()}; "
             f"`benchmarks/brian2_make_jobs.py --jobs {' '.join(map(str, args.jobs))} --repeats {args.repeats}`; "
             "build + 20 ms run, wall s", "", "| make jobs | wall s (each round) |", "|---|---|"]
    lines += [f"| {j or 'unlimited (`-j`)'} | {', '.join(f'{t:.1f}' for t in ts)} |" for j, ts in times.items()]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
