"""The networks the characterisation experiments run on, and a report over rows of several of them.

The full grids run every network of ``pinball_model.NETWORKS`` (the paper's and the low-latency one); the
quick grids the paper's only. ``per_network`` writes the paper network's section as an experiment's report
writes it, then each other network's in a folder and under a heading of its own.
"""

from __future__ import annotations

import re
from pathlib import Path

from pinball_model import NETWORKS

NETWORK_NAMES = tuple(NETWORKS)


def networks(quick: bool) -> tuple[str, ...]:
    """The networks every characterisation runs on: both in the full grid, the paper's in the quick one."""
    return ("paper",) if quick else NETWORK_NAMES


def per_network(report):
    """A report over rows of several networks: the paper network's section as ``report`` writes it into
    ``out_dir``, then each other network's, written into ``out_dir/<network>`` under its own heading."""

    def wrapped(rows: list[dict], out_dir: Path) -> str:
        by: dict[str, list] = {}
        for r in rows:
            by.setdefault(r.get("network", "paper"), []).append(r)
        parts = []
        for n in sorted(by, key=lambda k: (NETWORK_NAMES.index(k) if k in NETWORK_NAMES else 9, k)):
            if n == "paper":
                parts.append(report(by[n], Path(out_dir)))
                continue
            md = report(by[n], Path(out_dir) / n)
            md = re.sub(r"(!?\[[^\]]*\])\((?![a-z]+://|/|#)([^)\s]+)\)", rf"\1({n}/\2)", md)
            md = "\n".join("#" + line if line.startswith("#") else line for line in md.splitlines())
            parts.append(f"#### The same on the {n} network (`pinball_model/pinball_{n}.yaml`)\n\n{md}")
        return "\n\n".join(parts)

    wrapped.__name__ = getattr(report, "__name__", "report")
    return wrapped
