"""``snn-pinball reproduce``: every experiment of the paper, one report."""

from __future__ import annotations

import time


def reproduce(args) -> int:
    from experiments.runner import available, run

    if args.list:
        for name, exp in available().items():
            print(f"{name:<22} {exp.title}")
        return 0
    names = [n for n in (args.only or "").split(",") if n]
    t0 = time.perf_counter()
    report = run(names, args.out, quick=args.quick, backend=args.backend, workers=args.workers,
                 cluster=args.cluster, progress=not args.no_progress)
    print(f"wrote {report} ({time.perf_counter() - t0:.0f} s)")
    return 0


def add_subcommand(sub) -> None:
    r = sub.add_parser("reproduce", help="run the paper's experiments and write one report (resumable)",
                       description="Runs every experiment's cells in parallel, writing each result as it "
                                   "finishes; a rerun into the same --out skips finished cells (and removes "
                                   "the temporary files an interrupted run left). Then writes OUT/report.md "
                                   "with tables (CSV + Markdown) and figures (PNG).")
    r.add_argument("--quick", action="store_true", help="a reduced grid and episode count (minutes)")
    r.add_argument("--out", default="reproduction", help="output folder (default: reproduction/)")
    r.add_argument("--backend", default="torch", help="backend for the network (default torch)")
    r.add_argument("--only", metavar="EXP1,EXP2", help="run only these experiments (see --list)")
    r.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    r.add_argument("--cluster", metavar="ADDRESS",
                   help="run the cells on an existing cluster: a Dask scheduler (tcp://HOST:8786) or Ray "
                        "(ray://HOST:10001, or 'ray' for a local Ray)")
    r.add_argument("--list", action="store_true", help="list the experiments and exit")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=reproduce)
