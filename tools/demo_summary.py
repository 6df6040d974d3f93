"""The demo's closed-loop summary: the like-for-like reproduction beside the project's best loop.

    python tools/demo_summary.py demo_game/paper demo_game/best [--snapshot docs/reproduction]

Each folder is an ``snn-pinball loop --out`` (its ``loop_metrics.json``): the paper's loop on the paper's
network, and the tracked loop on the low-latency network, both on the paper's game. Beside this demo's
few balls it prints the full runs of the reproduction snapshot (``binary_gate_vs_humans.csv``, 1000
balls each) and the paper's SpiNNaker figure, and writes the table to ``demo_game/summary.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: (label, how the snapshot's row names it)
ROWS = (("like for like: the paper's loop on the paper's network", "paper network, 10 run"),
        ("the project's best: tracked loop on the low-latency network", "lowlatency network, tracked loop"))


def snapshot_rates(folder: Path) -> tuple[dict, float | None]:
    """hit rate (%) and balls of our upstream-table rows in the snapshot, and the paper's nPA hit rate."""
    path = folder / "binary_gate" / "binary_gate_vs_humans.csv"
    if not path.is_file():
        return {}, None
    rows = list(csv.DictReader(path.open()))
    ours, paper = {}, None
    for r in rows:
        who = r["who"]
        if who.startswith("nPA (paper"):
            paper = float(r["hit_rate_pct"])
        for label, key in ROWS:
            if "upstream table" in who and key in who:
                ours[label] = (float(r["hit_rate_pct"]), who.split(", ")[-1].rstrip(")"))
    return ours, paper


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paper", type=Path, help="loop --out folder of the paper's loop on the paper's network")
    ap.add_argument("best", type=Path, help="loop --out folder of the tracked loop on the low-latency network")
    ap.add_argument("--snapshot", type=Path, default=ROOT / "docs" / "reproduction")
    args = ap.parse_args(argv)
    snap, paper = snapshot_rates(args.snapshot)
    lines = ["| closed loop, binary gate, the paper's game | this demo | the reproduction's full run | paper (SpiNNaker) |",
             "|---|---|---|---|"]
    for (label, _), folder in zip(ROWS, (args.paper, args.best)):
        m = json.loads((folder / "loop_metrics.json").read_text())
        demo = f"{100 * m['hit_rate']:.1f} % ({m['hits']}/{m['actions']}, {m['episodes']} balls)"
        full = f"{snap[label][0]:.1f} % ({snap[label][1]})" if label in snap else "not in the snapshot"
        ref = f"{paper:.1f} %" if paper is not None and folder == args.paper else ""
        lines.append(f"| {label} | {demo} | {full} | {ref} |")
    text = "\n".join(lines)
    print(text)
    out = args.paper.parent / "summary.md"
    sys.path.insert(0, str(ROOT))
    from snn_graph.cache import provenance

    out.write_text("# The demo's closed loop\n\nHit rate = hits / flipper actions. A few balls vary by tens of "
                   "points; the full runs are the figures to quote.\n\n" + text + f"\n\nWritten by {provenance()}.\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
