"""What every experiment's cells and reports use to turn numbers into rows, tables and figures: rounding for
JSON rows, means that skip missing values, grouping rows by their keys, and matplotlib drawing off-screen.
(Writing a table as CSV and Markdown: ``experiments.base.write_table``.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def report_folder(out_dir) -> Path:
    """``out_dir`` as a ``Path``, created with its parents (an experiment's report writes into it)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return out_dir


def pyplot():
    """``matplotlib.pyplot`` on the off-screen Agg backend (figures are written, never shown)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi: int) -> None:
    """Lay ``fig`` out, write it to ``path`` (atomically) and close it."""
    from snn_graph.atomic import savefig

    fig.tight_layout()
    savefig(fig, path, dpi=dpi)
    pyplot().close(fig)


def rounded(x, nd: int):
    """``x`` rounded to ``nd`` decimals as a plain float for a JSON row; None for None, nan and inf."""
    return None if x is None or not np.isfinite(float(x)) else round(float(x), nd)


def finite_mean(vals) -> float:
    """Mean of the values that are present and finite; nan when none is."""
    vals = [v for v in vals if v is not None and np.isfinite(v)]
    return float(np.mean(vals)) if vals else float("nan")


def group_by(rows: list[dict], keys) -> dict[tuple, list[dict]]:
    """Rows by the tuple of their values at ``keys``, each group in the rows' order."""
    out: dict = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    return out
