"""What an experiment of the paper is, and how its results are written.

An experiment is a grid of independent *cells* (one parameter setting each:
a direction, an RF size, a ΔT, a seed, ...). ``run_cell`` is a pure function
of its cell (a JSON-able dict) returning a JSON-able dict of results, so that
the runner can execute cells in any order, in parallel (local processes, or a
Dask / Ray cluster) and resume after an interruption by skipping cells whose
results are already on disk. ``report`` turns all rows into tables (CSV and
Markdown) and figures (PNG) in the experiment's folder and returns a Markdown
section in which every figure of ours stands next to the paper's.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from snn_graph.atomic import atomic_open, write_text

EXPERIMENTS: dict[str, "Experiment"] = {}
_PROGRAMS: dict = {}


def compiled(network: tuple, target: str, **options):
    """The network compiled for ``target``, once per worker process. ``network``:
    ``("pinball",)`` (pinball.yaml), ``("rf", rf_size, sigma_deg)`` (a builder variant of the paper's
    network) or ``("rf", rf_size, sigma_deg, name)`` (a variant of the named network: "paper",
    "lowlatency"; ``pinball_model.NETWORKS``)."""
    if len(network) == 4 and network[3] == "paper":
        network = network[:3]  # the paper's network keeps its key
    key = (network, target, tuple(sorted(options.items())))
    if key not in _PROGRAMS:
        from backends import compile
        from pinball_model import build_pinball, load_pinball, network_params

        if network == ("pinball",):
            graph = load_pinball()
        else:
            base = network_params(network[3]) if len(network) == 4 else None
            graph = build_pinball(base, rf_size=int(network[1]), sigma_deg=float(network[2]))
        _PROGRAMS[key] = compile(graph, target, **options)
    return _PROGRAMS[key]


@dataclass(frozen=True)
class Experiment:
    """One experiment: ``cells(quick, backend) -> [cell]``, ``run_cell(cell) -> row``,
    ``report(rows, out_dir) -> markdown``. ``run_cell`` must be a module-level
    function (it is pickled to worker processes)."""

    name: str
    title: str
    cells: Callable[[bool, str], list[dict]]
    run_cell: Callable[[dict], dict]
    report: Callable[[list[dict], Path], str]
    order: int = 50  # position in the report
    depends: tuple = field(default_factory=tuple)  # experiments whose results this one reads


def register(exp: Experiment) -> Experiment:
    EXPERIMENTS[exp.name] = exp
    return exp


def cell_key(cell: dict) -> str:
    """A stable identity for a cell (resume skips cells whose key is on disk)."""
    return json.dumps(cell, sort_keys=True, separators=(",", ":"))


def write_table(rows: list[dict], stem: Path, columns: list[str] | None = None,
                floatfmt: str = "{:.3g}") -> str:
    """Write ``stem``.csv and ``stem``.md; returns the Markdown table."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    columns = columns or (list(rows[0]) if rows else [])
    with atomic_open(stem.with_suffix(".csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in columns})

    def fmt(v):
        if isinstance(v, float):
            return floatfmt.format(v)
        return "" if v is None else str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    lines += ["| " + " | ".join(fmt(r.get(k)) for k in columns) + " |" for r in rows]
    md = "\n".join(lines)
    write_text(stem.with_suffix(".md"), md + "\n")
    return md
