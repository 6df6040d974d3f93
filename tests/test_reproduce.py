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
