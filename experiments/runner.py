"""Run experiments' cells in parallel, resumably, and assemble one report.

``run(names, out_dir, quick, backend, workers, cluster)``:

- every cell's result is appended to ``out_dir/<experiment>/cells.jsonl`` as
  soon as it finishes (one JSON line: ``{"key", "cell", "result", "seconds"}``),
  so an interrupted run loses at most the cells in flight, and a rerun skips
  every cell whose key is already there *and* whose ``fingerprint`` (a hash of
  the project's result-computing sources, ``snn_graph.cache.source_fingerprint``)
  is the current one: a cell computed by other code is recomputed, never mixed in;
- cells run in parallel: local processes by default (one per core), or on an
  existing Dask distributed cluster (``cluster="tcp://host:8786"``) or Ray
  cluster (``cluster="ray://host:10001"`` or ``"ray"`` for a local one) — the
  same cells, no code change;
- then each experiment's ``report`` writes its tables and figures and the
  sections are joined into ``out_dir/report.md``, whose header and sections say
  how complete each grid is ("6 of 10 cells"), computed from what is on disk.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from snn_graph.atomic import remove_stale, write_text
from snn_graph.cache import provenance, source_fingerprint

from .base import EXPERIMENTS, cell_key


#: the modules that register experiments, one per experiment, each named after it
EXPERIMENT_MODULES = ("equivalence", "direction_accuracy", "speed_estimation", "angle_readout", "network_tables",
                      "departures", "binary_gate", "solid_sweep")


def _load_all():
    """Import every module that registers experiments."""
    import importlib

    for mod in EXPERIMENT_MODULES:
        try:
            importlib.import_module(f"experiments.{mod}")
        except ModuleNotFoundError as e:  # a module not written yet must not hide the others
            if e.name != f"experiments.{mod}":
                raise


def available() -> dict:
    _load_all()
    return dict(sorted(EXPERIMENTS.items(), key=lambda kv: (kv[1].order, kv[0])))


def _done(path: Path, repair: bool = False) -> dict[str, dict]:
    """Finished cells on disk, whatever code computed them; ``repair`` rewrites the file without a line an
    interruption cut."""
    out = {}
    if path.exists():
        text = path.read_text()
        for line in text.splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:  # a line cut by an interruption
                continue
            if isinstance(rec, dict) and "key" in rec and "result" in rec:
                out[rec["key"]] = rec
        if repair and (text and not text.endswith("\n") or len(out) != len(text.splitlines())):
            write_text(path, "".join(json.dumps(r) + "\n" for r in out.values()))
    return out


def _run_one(name: str, cell: dict) -> tuple[dict, float]:
    _load_all()
    t0 = time.perf_counter()
    result = EXPERIMENTS[name].run_cell(cell)
    return result, time.perf_counter() - t0


def _one_thread_per_worker():
    """Cells run side by side, one per core: keep each to one thread (numba, torch, BLAS)."""
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    import sys

    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


class _Local:
    def __init__(self, workers: int):
        self.workers = workers
        self.pool = ProcessPoolExecutor(workers, initializer=_one_thread_per_worker) if workers > 1 else None

    def submit(self, name, cell):
        if self.pool is None:
            return _Immediate(_run_one, name, cell)
        return self.pool.submit(_run_one, name, cell)

    def as_completed(self, futures):
        if self.pool is None:
            return iter(futures)
        return as_completed(futures)

    def close(self):
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)


class _Immediate:
    """A cell run in this process when it is asked for (workers = 1)."""

    def __init__(self, fn, *args):
        self.fn, self.args = fn, args

    def result(self):
        return self.fn(*self.args)


class _Dask:
    def __init__(self, address: str):
        from distributed import Client

        self.client = Client(address)

    def submit(self, name, cell):
        return self.client.submit(_run_one, name, cell, pure=False)

    def as_completed(self, futures):
        from distributed import as_completed as dask_completed

        return dask_completed(futures)

    def close(self):
        self.client.close()


class _Ray:
    def __init__(self, address: str):
        try:
            import ray
        except ImportError:
            from snn_graph.errors import GraphError

            raise GraphError("a Ray cluster was asked for but ray is not installed",
                             fix="pip install 'ray[default]' in this environment, or use a Dask cluster "
                                 "(--cluster tcp://HOST:8786) or local processes (no --cluster)") from None
        self.ray = ray
        ray.init(address=None if address == "ray" else address, ignore_reinit_error=True)
        self.remote = ray.remote(_run_one)

    def submit(self, name, cell):
        return self.remote.remote(name, cell)

    def as_completed(self, futures):
        pending = list(futures)
        while pending:
            ready, pending = self.ray.wait(pending, num_returns=1)
            yield from ready

    def close(self):
        pass


def executor(workers: int | None = None, cluster: str | None = None):
    if cluster:
        if cluster == "ray" or cluster.startswith("ray://"):
            return _Ray(cluster)
        return _Dask(cluster)
    return _Local(workers or os.cpu_count() or 1)


def _result(fut, ex):
    if isinstance(ex, _Ray):
        return ex.ray.get(fut)
    return fut.result()


def run(names, out_dir, quick: bool = False, backend: str = "torch", workers: int | None = None,
        cluster: str | None = None, progress: bool = True, log=print) -> Path:
    """Run the named experiments (all if empty) into ``out_dir``; returns the report's path."""
    from snn_graph.errors import GraphError

    exps = available()
    names = list(names) or list(exps)
    for n in names:
        if n not in exps:
            raise GraphError(f"unknown experiment {n!r}", fix=f"known: {', '.join(exps)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    litter = remove_stale(out)
    if litter:
        log(f"removed {len(litter)} temporary file(s) that an interrupted run left in {out}")
    fp = source_fingerprint()
    todo, done, stale = [], {}, 0
    for n in names:
        path = out / n / "cells.jsonl"
        path.parent.mkdir(parents=True, exist_ok=True)
        on_disk = _done(path, repair=True)
        done[n] = {k: r for k, r in on_disk.items() if r.get("fingerprint") == fp}
        for cell in exps[n].cells(quick, backend):
            if cell_key(cell) not in done[n]:
                todo.append((n, cell))
                stale += cell_key(cell) in on_disk
    n_done = sum(len(v) for v in done.values())
    log(f"{len(todo)} cells to run, {n_done} already done in {out}" + (" (resuming)" if n_done else "")
        + (f"; {stale} of them were computed by other code (source fingerprint is now {fp}) and are recomputed"
           if stale else ""))
    if todo:
        ex = executor(workers, cluster)
        futures = {}
        try:
            for n, cell in todo:
                futures[ex.submit(n, cell)] = (n, cell)
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(todo), unit="cell", desc="reproduce")
            for fut in ex.as_completed(list(futures)):
                n, cell = futures[fut]
                result, seconds = _result(fut, ex)
                rec = {"key": cell_key(cell), "cell": cell, "result": result, "seconds": round(seconds, 3),
                       "fingerprint": fp}
                with open(out / n / "cells.jsonl", "a") as f:  # written as it finishes
                    f.write(json.dumps(rec) + "\n")
                done[n][rec["key"]] = rec
                if bar is not None:
                    bar.set_postfix_str(n)
                    bar.update()
            if bar is not None:
                bar.close()
        finally:
            ex.close()
    return write_report(names, out, quick, backend)


def _relink(md: str, out: Path, name: str) -> str:
    """Links to files an experiment wrote in its folder, made relative to the report."""
    import re

    def fix(m):
        target = m.group(2)
        if re.match(r"^[a-z]+://|^/|^#", target) or (out / target).exists() or not (out / name / target).exists():
            return m.group(0)
        return f"{m.group(1)}({name}/{target})"

    return re.sub(r"(!?\[[^\]]*\])\(([^)\s]+)\)", fix, md)


def completeness(on_disk: dict, keys: set, fingerprint: str) -> tuple[list[dict], int]:
    """The grid's records computed by the current code, and how many more on disk came from other code."""
    mine = [r for k, r in on_disk.items() if k in keys]
    current = [r for r in mine if r.get("fingerprint") == fingerprint]
    return current, len(mine) - len(current)


def _completeness_note(done: int, total: int, other: int) -> str:
    if done == total:
        return ""
    note = f"**Incomplete: {done} of {total} cells** of this grid are in these results"
    if other:
        note += f" ({other} more on disk were computed by other code and are left out)"
    return note + "; rerun `snn-pinball reproduce` into the same folder to finish it.\n\n"


def write_report(names, out: Path, quick: bool, backend: str) -> Path:
    exps = available()
    fp = source_fingerprint()
    sections, status = [], []
    wall = 0.0
    all_rows: dict[str, list[dict]] = {}
    for n in sorted(names, key=lambda k: (exps[k].order, k)):
        exp = exps[n]
        grid = [cell_key(c) for c in exp.cells(quick, backend)]
        keys = set(grid)
        recs, other = completeness(_done(out / n / "cells.jsonl"), keys, fp)  # one read of the journal
        # rows in the grid's order, not the order cells finished in: sums and means over them then come out
        # the same to the last bit however many workers ran, or in how many sessions (a resumed run)
        order = {k: i for i, k in enumerate(grid)}
        recs = sorted(recs, key=lambda r: order[r["key"]])
        rows = [dict(r["cell"], **r["result"]) for r in recs]
        all_rows[n] = rows
        wall += sum(r["seconds"] for r in recs)
        done, total = len(recs), len(keys)
        status.append((exp.title, done, total))
        body = exp.report(rows, out / n)
        body = _relink(body, out, n)
        # an experiment's own headings sit below the section's
        body = "\n".join("#" + line if line.startswith("#") else line for line in body.splitlines())
        sections.append(f"## {exp.title}\n\n{_completeness_note(done, total, other)}{body.strip()}\n")
    if {"binary_gate", "direction_accuracy", "angle_readout"} & set(all_rows):
        from .beyond import beyond_section

        sections.append(beyond_section(all_rows))
    grid_name = "quick grid" if quick else "full grid"
    missing = [f"{title} {d} of {t}" for title, d, t in status if d < t]
    if missing:
        rest = "; every other experiment complete" if len(missing) < len(status) else ""
        state = f"{grid_name}, **incomplete** (cells done of the grid: {'; '.join(missing)}{rest})"
    else:
        state = f"{grid_name}, complete ({sum(t for _, _, t in status)} of {sum(t for _, _, t in status)} cells)"
    head = (f"# Reproduction of \"Can Spiking Neural Networks play pinball?\"\n\n"
            f"Backend `{backend}`, {state}; {wall / 60:.1f} CPU-minutes of cells; source fingerprint `{fp}`; "
            f"{provenance()}. "
            f"Every table is also a CSV beside its Markdown; the paper's figures are quoted with their source.\n")
    return write_text(out / "report.md", head + "\n" + "\n".join(sections))
