"""No interruption loses work, and the numbers do not depend on how they were computed.

- ``snn-pinball reproduce --quick`` killed with SIGKILL (it and its workers) at five random moments in a
  row, then resumed, ends with the results and the report of an uninterrupted run, and leaves no
  temporary file behind;
- the same grid run serially and with ``--workers 2`` gives identical results and report.

Wall-clock measures (a cell's seconds, step and loop times, real-time factors) are the only things
allowed to differ: they are masked before comparing.
"""

from __future__ import annotations

import csv
import io
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TIMING = re.compile(r"wall|realtime|step_ms|loop_ms|seconds|cpu|per_s$", re.I)


def _quick_cells() -> int:
    from experiments.runner import available

    return sum(len(e.cells(True, "torch")) for e in available().values())


QUICK_CELLS = _quick_cells()  # every experiment's quick grid (35 cells: the journals must hold them all)


def reproduce(out: Path, workers: int) -> subprocess.Popen:
    """One ``reproduce --quick`` into ``out``, with caches of its own beside it (shared by the resumes of one
    folder, as a user's are, never between the runs compared)."""
    env = dict(os.environ, SNN_PINBALL_CACHE=str(out.parent / f"{out.name}-windows"),
               SNN_COMPILE_CACHE=str(out.parent / f"{out.name}-cache"))
    exe = Path(sys.executable).parent / "snn-pinball"
    return subprocess.Popen([str(exe), "reproduce", "--quick", "--out", str(out), "--workers", str(workers),
                             "--no-progress"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)  # its own process group: the kill takes the workers too


def finished(out: Path, workers: int) -> Path:
    p = reproduce(out, workers)
    _, err = p.communicate(timeout=600)
    assert p.returncode == 0, err.decode()[-2000:]
    return out


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    return finished(tmp_path_factory.mktemp("serial") / "r", 1)


@pytest.fixture(scope="module")
def parallel(tmp_path_factory):
    return finished(tmp_path_factory.mktemp("parallel") / "r", 2)


def _strip(x):
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if not TIMING.search(k)}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def results(out: Path) -> dict:
    """Every experiment's journal: cell key -> result, wall-clock fields left out."""
    got = {}
    for journal in sorted(out.glob("*/cells.jsonl")):
        for line in journal.read_text().splitlines():
            rec = json.loads(line)  # every line whole: a kill never leaves a cut one behind
            got[(journal.parent.name, rec["key"])] = _strip(rec["result"])
    return got


def _mask_tables(text: str) -> str:
    """A report or CSV with the numbers of its wall-clock columns (and the CPU-minutes total) masked."""
    text = re.sub(r"[\d.]+ CPU-minutes", "~ CPU-minutes", text)
    text = re.sub(r"Wall time per package[^;]*;", "Wall time per package ~;", text)  # the one line of prose
    out, masked = [], None
    for line in text.splitlines():
        if line.startswith("|"):
            cells = line.strip("|").split("|")
            if masked is None:  # a table's header row
                masked = {i for i, c in enumerate(cells) if TIMING.search(c.strip())}
            elif not set(line) <= set("|-: "):
                cells = ["~" if i in masked else c for i, c in enumerate(cells)]
            out.append("|".join(cells))
        else:
            masked = None
            out.append(line)
    return "\n".join(out)


def tables(out: Path) -> dict:
    got = {"report.md": _mask_tables((out / "report.md").read_text())}
    for f in sorted(out.glob("*/*.csv")):
        rows = list(csv.DictReader(io.StringIO(f.read_text())))
        got[f.relative_to(out).as_posix()] = [{k: v for k, v in r.items() if not TIMING.search(k)} for r in rows]
    return got


def test_serial_and_two_workers_give_identical_results_and_report(serial, parallel):
    a, b = results(serial), results(parallel)
    assert len(a) == QUICK_CELLS and a == b
    ta, tb = tables(serial), tables(parallel)
    assert ta.keys() == tb.keys() and len(ta) > 10
    for k in ta:
        assert ta[k] == tb[k], k


def test_reproduce_killed_five_times_then_resumed_ends_as_an_uninterrupted_run(parallel, tmp_path):
    out = tmp_path / "killed"
    rng = random.Random(7)
    kills = 0
    for _ in range(12):  # at most: a run that finishes before its kill does not count
        p = reproduce(out, 2)
        time.sleep(rng.uniform(1.5, 7.0))
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            kills += 1
        p.wait(60)
        if kills == 5:
            break
        if p.returncode == 0:  # finished: start again from an emptier state for the remaining kills
            for journal in out.glob("*/cells.jsonl"):
                lines = journal.read_text().splitlines()
                journal.write_text("".join(x + "\n" for x in lines[: len(lines) // 2]))
    assert kills == 5
    done_before = len(results(out)) if out.exists() else 0
    finished(out, 2)
    assert results(out) == results(parallel)
    ta, tb = tables(out), tables(parallel)
    for k in tb:
        assert ta[k] == tb[k], k
    leftovers = [p.name for p in out.rglob("*") if ".tmp" in p.name]
    assert not leftovers, f"temporary files left by the kills: {leftovers}"
    print(f"\n5 kills; {done_before} of {QUICK_CELLS} cells were on disk before the final resume")


def _by_cell(out: Path, experiment: str) -> dict:
    """An experiment's results keyed by the cell without its backend."""
    got = {}
    for line in (out / experiment / "cells.jsonl").read_text().splitlines():
        rec = json.loads(line)
        cell = {k: v for k, v in rec["cell"].items() if k != "backend"}
        got[json.dumps(cell, sort_keys=True)] = {k: v for k, v in _strip(rec["result"]).items() if k != "backend"}
    return got


@pytest.mark.parametrize("backend, experiments", [
    ("reference", ["direction_accuracy", "speed_estimation", "angle_readout"]),
    ("brian2", ["direction_accuracy"]),
])
def test_every_exact_backend_gives_the_experiments_the_same_numbers(parallel, tmp_path, backend, experiments):
    """The characterisation experiments' numbers (direction, speed and angle decoding of every cell) on the
    reference and Brian2 backends equal torch's to the last bit: the backends are spike-identical, so the
    experiments built on them must be too."""
    out = tmp_path / backend
    env = dict(os.environ, SNN_PINBALL_CACHE=str(tmp_path / "windows"), SNN_COMPILE_CACHE=str(tmp_path / "cache"))
    exe = Path(sys.executable).parent / "snn-pinball"
    done = subprocess.run([str(exe), "reproduce", "--quick", "--out", str(out), "--backend", backend, "--only",
                           ",".join(experiments), "--no-progress"], env=env, capture_output=True, timeout=900)
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    for exp in experiments:
        mine, torch_ = _by_cell(out, exp), _by_cell(parallel, exp)
        assert mine.keys() == torch_.keys() and len(mine) >= 4, exp
        for cell in mine:
            assert mine[cell] == torch_[cell], (exp, cell)


def test_a_resumed_reproduce_removes_only_the_temporaries_of_dead_writers(tmp_path):
    from snn_graph.atomic import remove_stale

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / "binary_gate").mkdir()
    stale = tmp_path / "binary_gate" / f".binary_gate_economy.tmp-{dead.pid}.png"
    live = tmp_path / f".report.tmp-{os.getpid()}.md"
    keep = [tmp_path / "binary_gate" / "binary_gate_economy.png", tmp_path / ".notes.md"]
    for f in [stale, live] + keep:
        f.write_text("x")
    assert remove_stale(tmp_path) == [stale]
    assert not stale.exists() and live.exists() and all(f.exists() for f in keep)
    assert remove_stale(tmp_path / "missing") == []
