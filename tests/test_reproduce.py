"""The experiment runner: resumable, parallel on local processes and on a Dask cluster."""

import json

import pytest

from experiments.runner import run
from snn_compile.pinball_cli import main as pinball


def _lines(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_reproduce_writes_results_as_cells_finish_and_resumes(tmp_path, capsys):
    out = tmp_path / "rep"
    report = run(["equivalence"], out, quick=True, workers=1, progress=False)
    recs = _lines(out / "equivalence" / "cells.jsonl")
    assert len(recs) == 2 and {r["cell"]["variant"] for r in recs} == {"torch", "reference:fixed"}
    torch_run = next(r for r in recs if r["cell"]["variant"] == "torch")
    assert torch_run["result"]["identical"] is True  # an exact backend
    text = report.read_text()
    assert "## Backend equivalence" in text and "| torch | 45 | 500 | True |" in text
    assert (out / "equivalence" / "equivalence.csv").read_text().count("\n") == 3
    # an interrupted run: drop one finished cell and cut a line in half; the rerun redoes only that one
    lines = (out / "equivalence" / "cells.jsonl").read_text().splitlines()
    (out / "equivalence" / "cells.jsonl").write_text(lines[0] + "\n" + lines[1][:20])
    messages = []
    run(["equivalence"], out, quick=True, workers=1, progress=False, log=messages.append)
    assert messages[0].startswith("1 cells to run, 1 already done")
    assert len([r for r in _lines_ok(out / "equivalence" / "cells.jsonl")]) == 2


def _lines_ok(path):
    out = []
    for x in path.read_text().splitlines():
        try:
            out.append(json.loads(x))
        except json.JSONDecodeError:
            pass
    return out


def test_a_sweep_runs_on_a_local_dask_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        report = run(["equivalence"], tmp_path / "dask", quick=True, cluster=cluster.scheduler_address,
                     progress=False)
        with distributed.Client(cluster.scheduler_address) as client:
            assert len(client.scheduler_info()["workers"]) == 2
    recs = _lines(tmp_path / "dask" / "equivalence" / "cells.jsonl")
    assert len(recs) == 2 and all("identical" in r["result"] for r in recs)
    assert "## Backend equivalence" in report.read_text()


def test_unknown_experiment_is_a_clear_error(tmp_path, capsys):
    assert pinball(["reproduce", "--only", "nonsense", "--out", str(tmp_path)]) == 2
    assert "unknown experiment 'nonsense'" in capsys.readouterr().err


def test_reproduce_quick_writes_every_section_with_non_empty_figures(tmp_path, monkeypatch):
    """`snn-pinball reproduce --quick` end to end: every experiment's section, its tables
    (CSV + Markdown) and every figure the report links, non-empty."""
    import re

    from experiments.runner import available

    monkeypatch.setenv("SNN_PINBALL_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "quick"
    assert pinball(["reproduce", "--quick", "--out", str(out), "--no-progress"]) == 0
    text = (out / "report.md").read_text()
    for name, exp in available().items():
        assert f"## {exp.title}" in text, name
        assert list((out / name).glob("*.csv")) and list((out / name).glob("*.md")), name
        recs = _lines(out / name / "cells.jsonl")
        assert len(recs) == len(exp.cells(True, "torch")), name
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(figures) >= 6
    for f in figures:
        png = out / f
        assert png.is_file() and png.stat().st_size > 5000, f  # a real picture, not an empty canvas
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "56.1" in text and "68.5" in text  # the paper's figures stand beside ours


# ------------------------------------------------------------------ fingerprints and completeness
RUNS: list = []


def _counting_cell(cell):
    RUNS.append(cell["i"])
    return {"square": cell["i"] ** 2}


def _tiny_experiment(n_cells):
    from experiments.base import Experiment

    return Experiment("tiny", "Tiny grid", lambda quick, backend: [{"i": i} for i in range(n_cells)],
                      _counting_cell, lambda rows, out: f"{len(rows)} rows: {sorted(r['square'] for r in rows)}")


@pytest.fixture
def tiny(monkeypatch, tmp_path):
    """A three-cell experiment whose code fingerprint is that of a copy of ``experiments/`` under tmp_path."""
    import shutil

    import experiments.runner as runner
    from snn_graph.cache import PROJECT, source_fingerprint

    from experiments.base import EXPERIMENTS

    runner.available()  # registers the real experiments first
    monkeypatch.setitem(EXPERIMENTS, "tiny", _tiny_experiment(3))
    src = tmp_path / "src"
    shutil.copytree(PROJECT / "experiments", src / "experiments", ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(runner, "source_fingerprint", lambda: source_fingerprint(("experiments",), root=src))
    RUNS.clear()
    return src


def test_source_fingerprint_follows_every_source_byte(tmp_path):
    import shutil

    from snn_graph.cache import PROJECT, source_fingerprint

    shutil.copytree(PROJECT / "snn_graph", tmp_path / "snn_graph", ignore=shutil.ignore_patterns("__pycache__"))
    a = source_fingerprint(("snn_graph",), root=tmp_path)
    assert a == source_fingerprint(("snn_graph",), root=tmp_path) and len(a) == 16
    f = tmp_path / "snn_graph" / "models.py"
    f.write_text(f.read_text().replace("FLUSH_THRESHOLD = 2.0**-15", "FLUSH_THRESHOLD = 2.0**-14"))
    assert source_fingerprint(("snn_graph",), root=tmp_path) != a
    (tmp_path / "snn_graph" / "__pycache__").mkdir(exist_ok=True)  # bytecode is not source
    (tmp_path / "snn_graph" / "__pycache__" / "x.json").write_text("{}")
    b = source_fingerprint(("snn_graph",), root=tmp_path)
    (tmp_path / "snn_graph" / "__pycache__" / "x.json").write_text("[]")
    assert source_fingerprint(("snn_graph",), root=tmp_path) == b


def test_a_source_change_recomputes_cached_cells(tiny, tmp_path):
    out = tmp_path / "rep"
    run(["tiny"], out, workers=1, progress=False, log=lambda m: None)
    assert sorted(RUNS) == [0, 1, 2]
    messages = []
    run(["tiny"], out, workers=1, progress=False, log=messages.append)  # same code: all resumed
    assert sorted(RUNS) == [0, 1, 2] and messages[0].startswith("0 cells to run, 3 already done")
    f = tiny / "experiments" / "base.py"
    f.write_text(f.read_text() + "\n# a changed line of code\n")
    report = run(["tiny"], out, workers=1, progress=False, log=messages.append)
    assert sorted(RUNS) == [0, 0, 1, 1, 2, 2]  # every cell recomputed by the new code
    assert "3 of them were computed by other code" in messages[-1]
    assert "complete (3 of 3 cells)" in report.read_text()
    assert len(_lines(out / "tiny" / "cells.jsonl")) == 6  # an append-only journal: the newest line of a key wins
    run(["tiny"], out, workers=1, progress=False, log=messages.append)
    recs = _lines(out / "tiny" / "cells.jsonl")  # the next run's repair keeps only those
    assert len(recs) == 3 and len({r["fingerprint"] for r in recs}) == 1 and sorted(RUNS) == [0, 0, 1, 1, 2, 2]


def test_the_report_computes_its_own_completeness(tiny, tmp_path, monkeypatch):
    import experiments.runner as runner
    from experiments.base import EXPERIMENTS

    out = tmp_path / "rep"
    run(["tiny"], out, workers=1, progress=False, log=lambda m: None)
    monkeypatch.setitem(EXPERIMENTS, "tiny", _tiny_experiment(5))  # a bigger grid, same cells
    text = runner.write_report(["tiny"], out, quick=False, backend="torch").read_text()
    assert "full grid, **incomplete**" in text and "Tiny grid 3 of 5" in text
    assert "**Incomplete: 3 of 5 cells**" in text and "complete (" not in text
    assert "3 rows: [0, 1, 4]" in text
    # a cell from other code is not counted, and the report says it is left out
    lines = (out / "tiny" / "cells.jsonl").read_text().splitlines()
    rec = json.loads(lines[0])
    rec["fingerprint"] = "0" * 16
    (out / "tiny" / "cells.jsonl").write_text("\n".join([json.dumps(rec)] + lines[1:]) + "\n")
    text = runner.write_report(["tiny"], out, quick=False, backend="torch").read_text()
    assert "Tiny grid 2 of 5" in text and "1 more on disk were computed by other code" in text
    assert "2 rows: [1, 4]" in text
