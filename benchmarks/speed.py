"""Side-by-side speed of every available backend on the full sP network.

One process run, the same input for every backend: a ball (radius 15 px)
crossing the 128x128 input at 500 px/s, once in each of the 8 directions
(3.5 s of simulated time). Batched torch runs B streams at once, stream b
seeing direction b mod 8; their figure is aggregate (B x simulated time per
wall time), and each batched engine row is also set against one stream
running the same B streams one after another (the same work), beside the
most that splitting those streams over the cores allows. Torch runs on one
thread (one core) unless --threads says more.

    .venv/bin/python benchmarks/speed.py [--batches 1 2 16] [--threads 1] [--repeat 5] [--no-brian2] [--no-norse]
        [--cython] [--json OUT.json]

On the CPU the torch target runs its exact event-driven engine (``kernel="engine"``,
the default) and, for comparison in the same run, the fused window kernel it
replaced (``kernel="cpu"``). Batched engine streams run on threads (all cores).
The single-stream engine also runs the same input as the closed loop feeds it:
``step()`` once per 14 ms package, the packages cut before the timing (the
loop hands over a package's events).

The norse target (Norse cells stepped one step at a time from Python, float64 spike-identical)
runs one stream and a batch of the largest --batches size, in float64 and float32, timed once.

Brian2 runtime (numpy) runs the 8 inputs one after the other; Brian2
cpp_standalone runs them as one batch of 8 streams in one binary: timed as a
whole call with the compiled project cached (code generation, make, binary,
reading results back) and as the binary alone; the first build, which
compiles (~2 min here), is printed apart.

Figures are simulated ms per wall ms (x real time); ratios are against the
reference. Not a test: these machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings

import numpy as np

from backends.reference import ReferenceProgram
from pinball_model import DIRECTIONS, load_pinball
from events.synthetic import moving_disc


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def fastest(fn, repeat: int, min_s: float = 1.0) -> float:
    """The fastest of at least ``repeat`` timings of ``fn``, timed until ``min_s`` has passed too (a
    batch-2 row lasts ~5 ms: a few timings can all land on a moment the other core is busy)."""
    walls, t0 = [], time.perf_counter()
    while len(walls) < repeat or (time.perf_counter() - t0 < min_s and len(walls) < 1000):
        walls.append(timed(fn)[1])
    return min(walls)


def _split_limit(one, inputs, dur, B, repeat) -> float:
    """The most B streams split over the cores as the engine splits them (``stream_shares``) can gain on
    one stream, from each stream's time alone: the streams' total over the slowest share. Streams of
    unequal work cap it below the core count (B = 2 here: a 0 and a 45 degree ball)."""
    from backends.torch.program import stream_shares

    alone = [fastest(lambda e=e: one.run(e, dur), repeat, min_s=0.2) for e, _ in inputs]
    times = [alone[b % len(inputs)] for b in range(B)]
    return sum(times) / max(sum(times[b] for b in share) for share in stream_shares(B))


#: the closed loop's package length (AECP packages of the paper's game average 12-17 ms)
PACKAGE_MS = 14


def _packages(events, duration_ms, package_ms):
    """``events`` cut into consecutive packages of ``package_ms``: [(events, duration_ms), ...]."""
    cuts = np.searchsorted(events["t"], np.arange(0, int(duration_ms) + package_ms, package_ms) * 1000)
    return [(events[cuts[k]:cuts[k + 1]], float(min(package_ms, int(duration_ms) - t0)))
            for k, t0 in enumerate(range(0, int(duration_ms), package_ms))]


def _in_packages(prog, packages):
    """A run as the closed loop does it: reset, then one ``step()`` per package."""
    prog.reset()
    for events, n in packages:
        prog.step(events, n)


def _runner(prog, inputs, B):
    """(the timed call, simulated ms it covers, the streams): one stream runs the inputs one after another,
    B streams run as one batch, stream b seeing input b mod len(inputs)."""
    if B == 1:
        return (lambda: [prog.run(e, d) for e, d in inputs]), sum(d for _, d in inputs), None
    dur = max(d for _, d in inputs)
    streams = [inputs[b % len(inputs)][0] for b in range(B)]
    return (lambda: prog.run(streams, dur)), B * dur, streams


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 2, 16], help="torch batch sizes (default 1 2 16)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: one core)")
    ap.add_argument("--no-brian2", action="store_true", help="leave Brian2 out")
    ap.add_argument("--no-norse", action="store_true", help="leave the norse target out")
    ap.add_argument("--cython", action="store_true", help="also Brian2 runtime with cython (compiles for minutes)")
    ap.add_argument("--json", metavar="OUT.json", help="also write the rows as JSON, to compare across commits")
    ap.add_argument("--repeat", type=int, default=5,
                    help="time each torch engine row at least this many times, and for at least 1 s, and keep "
                         "the fastest (default 5; a row takes a few to tens of ms, so one timing is mostly the "
                         "machine's noise)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    graph = load_pinball()
    inputs = [moving_disc(a, 500) for a in DIRECTIONS]
    sim_ms = sum(d for _, d in inputs)
    rows = []
    # (batched row, its speed over one stream's on the same streams one after another, the best that
    # splitting those streams over the cores could give)
    same_work = []

    ref = ReferenceProgram(graph, progress=False)
    _, wall = timed(lambda: [ref.run(e, d) for e, d in inputs])
    rows.append(("reference (numpy float64)", 1, sim_ms, wall))
    fixed = ReferenceProgram(graph, progress=False, precision="fixed")
    _, wall = timed(lambda: [fixed.run(e, d) for e, d in inputs])
    rows.append(("reference, fixed point (sPyNNaker S16.15)", 1, sim_ms, wall))

    try:
        import torch
    except ImportError:  # the torch backend is optional
        torch = None
    if torch is not None:
        from backends.torch import TorchProgram

        torch.set_num_threads(args.threads)
        devices = [("cpu", "engine"), ("cpu", "cpu")] + ([("cuda", "torch")] if torch.cuda.is_available() else [])
        for device, kernel in devices:
            for dtype in ("float64", "float32"):
                for B in args.batches:
                    prog = TorchProgram(graph, dtype=dtype, device=device, batch=B, progress=False, kernel=kernel)
                    dur = max(d for _, d in inputs)
                    run, total, streams = _runner(prog, inputs, B)
                    run()  # warm-up (allocations, CUDA context)
                    if device == "cuda":
                        torch.cuda.synchronize()
                    wall = fastest(run, args.repeat) if kernel == "engine" else timed(run)[1]
                    name = {"engine": " engine", "cpu": " window kernel (before)", "torch": ""}[kernel]
                    label = f"torch {device}{name} {dtype}" + ("" if B == 1 else f", batch {B} (aggregate)")
                    rows.append((label, B, total, wall))
                    if B > 1 and kernel == "engine":  # against one stream running the same streams in turn
                        one = TorchProgram(graph, dtype=dtype, device=device, progress=False, kernel=kernel)
                        turn = lambda: [one.run(e, dur) for e in streams]  # noqa: E731
                        turn()
                        alone = fastest(turn, args.repeat)
                        same_work.append((label, alone / wall, _split_limit(one, inputs, dur, B, args.repeat)))
                    if B == 1 and kernel == "engine":  # the closed loop's way: step() per 14 ms package
                        cut = [_packages(e, d, PACKAGE_MS) for e, d in inputs]
                        pk = lambda: [_in_packages(prog, c) for c in cut]  # noqa: E731
                        pk()
                        wall = fastest(pk, args.repeat)
                        rows.append((f"{label}, step() per {PACKAGE_MS} ms package", 1, sim_ms, wall))

    if torch is not None and not args.no_norse:
        try:
            from backends.norse import NorseProgram
        except ImportError:  # the norse target is optional
            NorseProgram = None
        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
        for device in devices if NorseProgram is not None else []:
            for dtype in ("float64", "float32"):
                for B in sorted({1, max(args.batches)}):
                    prog = NorseProgram(graph, dtype=dtype, device=device, batch=B, progress=False)
                    run, total, _ = _runner(prog, inputs, B)
                    _, wall = timed(run)  # one timing: a row lasts seconds
                    rows.append((f"norse {device} {dtype}" + ("" if B == 1 else f", batch {B} (aggregate)"), B,
                                 total, wall))

    if not args.no_brian2:
        try:
            from backends.brian2 import Brian2Program
        except ImportError:
            Brian2Program = None
        if Brian2Program is not None:
            for codegen in ["numpy"] + (["cython"] if args.cython else []):
                prog = Brian2Program(graph, codegen=codegen)
                if codegen == "cython":
                    prog.run(*inputs[0])  # compile outside the timing
                _, wall = timed(lambda: [prog.run(e, d) for e, d in inputs])
                rows.append((f"brian2 runtime {codegen}", 1, sim_ms, wall))
            prog = Brian2Program(graph, device="cpp_standalone", batch=len(inputs))
            dur = max(d for _, d in inputs)
            _, cold = timed(lambda: prog.run([e for e, _ in inputs], dur))  # compiles unless cached
            _, wall = timed(lambda: prog.run([e for e, _ in inputs], dur))
            print(f"(brian2 cpp_standalone first build: {cold:.1f} s)")
            rows.append((f"brian2 cpp_standalone, batch {len(inputs)}, whole call", len(inputs), len(inputs) * dur, wall))
            rows.append((f"brian2 cpp_standalone, batch {len(inputs)}, binary only", len(inputs), len(inputs) * dur,
                         prog.last_run_seconds))

    print(f"sP network, {graph.n_neurons:,} neurons; ball at 500 px/s in 8 directions; "
          f"{platform.machine()}, numpy {np.__version__}"
          + (f", torch {torch.__version__} ({args.threads} thread)" if torch is not None else ""))
    base = rows[0][2] / rows[0][3]
    print(f"{'backend':<56}{'sim ms':>9}{'wall s':>9}{'x real time':>13}{'vs reference':>14}")
    for label, _, total, wall in rows:
        speed = total / wall
        print(f"{label:<56}{total:>9.0f}{wall:>9.2f}{speed / 1000:>13.2f}{speed / base:>13.2f}x")
    for label, ratio, limit in same_work:
        print(f"{label}: {ratio:.2f}x one stream running the same {label.split('batch ')[1].split(' ')[0]} "
              f"streams one after another (the split over the cores allows at most {limit:.2f}x)")
    if args.json:
        import json

        out = {"machine": platform.machine(), "numpy": np.__version__, "threads": args.threads,
               "rows": [{"backend": label, "streams": B, "sim_ms": total, "wall_s": wall,
                         "x_real_time": total / wall / 1000, "vs_reference": total / wall / base}
                        for label, B, total, wall in rows],
               "batch_vs_one_stream_same_work": {label: r for label, r, _ in same_work},
               "batch_split_limit": {label: lim for label, _, lim in same_work}}
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
