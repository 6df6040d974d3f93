"""``snn-pinball tune``: the documented parameter search for the low-latency sP network (and its WTA).

Runs ``experiments.tune.run_search``: a declared grid over the timing parameters (segment-map and TDE
synaptic time constants, angle-readout time constants and gain), scored on circles at 500 / 1000 px/s
and the Prophesee spinning dot, then a grid over the ds_wta parameters on recorded DS spikes, then a
full-pipeline confirmation. Writes ``timing.csv``/``.md``, ``wta.csv``/``.md`` and ``result.json`` into
``--out``; ``--write-yaml`` also writes the winner as a network YAML.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def cmd_tune(args) -> int:
    from experiments import tune
    from pinball_model import PINBALL_LOWLATENCY_YAML, network_params
    from snn_graph import GraphError
    from snn_graph.atomic import write_text

    try:
        base = network_params(args.base)
    except GraphError as e:
        print(f"snn-pinball tune: error: {e}", file=sys.stderr)
        return 2
    if args.stage == "loop":
        return _loop(args)
    stages = ("timing", "wta") if args.stage == "all" else (args.stage,)
    res = tune.run_search(args.out, quick=args.quick, base=base, stages=stages, progress=not args.no_progress)
    print(f"wrote {args.out / 'result.json'}")
    name = "LOW_LATENCY" if args.base == "lowlatency" or "timing" in stages else "PAPER"
    print(f"winner, as a change of the paper's parameters (pinball_model/builder.py, {name}):")
    print("  " + tune.params_code(res["best"], name))
    if args.write_yaml is not None:
        path = args.write_yaml or PINBALL_LOWLATENCY_YAML
        write_text(path, tune.lowlatency_yaml(res["best"]))
        print(f"wrote {path}")
    return 0


def _loop(args) -> int:
    from closed_loop.loop import loop_settings
    from experiments.loop_tune import run_loop_search

    net = "lowlatency" if args.base == "paper" else args.base
    res = run_loop_search(args.out, quick=args.quick, network=net, workers=args.workers,
                          validate=not args.no_validate, progress=not args.no_progress)
    w = res["winner"]
    print(f"wrote {args.out / 'result_loop.json'}, loop.md" + ("" if args.no_validate else ", loop_validation.md"))
    print("winner (closed_loop.loop.LOOPS['tracked']): " + ", ".join(f"{k}={v!r}" for k, v in w.items()))
    if "validation" in res:
        t = res["validation"]["totals"]
        print(f"validation, {t['runs']} runs x {t['episodes'] // max(t['runs'], 1)} balls ({net} network, the "
              f"paper's game): hit rate {t['hit_rate_pct']:.1f} %, {t['hits_per_episode']:.2f} hits and "
              f"{t['actions_per_episode']:.2f} actions per ball")
    if w != loop_settings("tracked"):
        print("note: LOOPS['tracked'] differs from this winner; update closed_loop/loop.py from result_loop.json")
    return 0


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register ``tune`` on an argparse ``subparsers`` object."""
    p = subparsers.add_parser("tune", help="search the low-latency network's timing and WTA parameters "
                                           "(grid, scored on circles and the spinning dot)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="a tiny grid on short runs (seconds; for tests)")
    p.add_argument("--stage", choices=("all", "timing", "wta", "loop"), default="all",
                   help="which search to run (default all: timing, then WTA on its winner; loop: the closed "
                        "loop's decoder and policy settings on the paper's game, then 10 x 100 balls with "
                        "the winner)")
    p.add_argument("--workers", type=int, default=2, help="processes for --stage loop (default 2)")
    p.add_argument("--no-validate", action="store_true",
                   help="--stage loop: skip the 10 x 100-ball validation of the winner")
    p.add_argument("--base", default="paper", help="parameters the search starts from: paper (default) or "
                                                    "lowlatency")
    p.add_argument("-o", "--out", type=Path, default=Path("results") / "tune",
                   help="folder for the score tables and result.json (default results/tune)")
    p.add_argument("--write-yaml", nargs="?", const="", type=lambda s: Path(s) if s else "", metavar="FILE",
                   help="also write the winner's network YAML (default file: pinball_model/"
                        "pinball_lowlatency.yaml)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_tune)
    return p
