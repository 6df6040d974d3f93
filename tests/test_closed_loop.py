"""Closed nPA loop (closed_loop.loop), its experiments and its CLI."""

import argparse
import json

import numpy as np
import pytest

from closed_loop.loop import ClosedLoop, network_latency_ms, retime
from snn_graph.program import make_events

CONSISTENT = ("hits", "misses", "actions", "bounces", "episodes")


def _check_consistent(m, n):
    assert m["episodes"] == n == len(m["episode_table"])
    assert m["actions"] >= m["hits"] >= 0
    assert m["hits"] + m["misses"] == m["actions"]
    assert m["hits"] == sum(e["hits"] for e in m["episode_table"])
    if m["actions"]:
        assert m["hit_rate"] == pytest.approx(m["hits"] / m["actions"])
        assert m["hit_rate"] + m["miss_rate"] == pytest.approx(1.0)
    assert m["hits_per_episode"] == pytest.approx(m["hits"] / n)
    assert m["actions_per_episode"] == pytest.approx(m["actions"] / n)
    assert m["packages"] > 0 and m["sim_s"] > 0


def test_network_latency_is_the_papers_5_ms():
    from pinball_model import load_pinball

    assert network_latency_ms(load_pinball()) == 5.0  # 1 + 1 + 2 (facilitation) + 1


def test_retime_maps_a_package_into_the_program_window():
    ev = make_events([1, 2, 3, 4], [0, 0, 0, 0], [16700, 20000, 30000, 33399], [1, 1, 1, 1])
    out = retime(ev, 16700, 33400, step0=40, n_steps=17)
    t = out["t"]
    assert t.min() >= 40_000 and t.max() < 57_000
    assert np.all(np.diff(t) >= 0) and t[0] == 40_000
    assert list(out["x"]) == [1, 2, 3, 4]
    assert len(retime(ev[:0], 0, 10, 0, 1)) == 0


def test_oracle_loop_is_consistent_and_deterministic():
    loop = ClosedLoop(regime="binary", seed=3, n_episodes=2, decoder="oracle", max_episode_s=8.0)
    a = loop.run()
    _check_consistent(a, 2)
    assert a["actions"] > 0 and a["hit_rate"] > 0.5  # true state: the policy's ceiling
    b = loop.run()  # run() starts over: same seed, same game
    assert {k: b[k] for k in CONSISTENT} == {k: a[k] for k in CONSISTENT}


def test_solid_regime_counts_bounces():
    m = ClosedLoop(regime="solid", seed=0, n_episodes=2, decoder="oracle", size=1, max_episode_s=10.0).run()
    _check_consistent(m, 2)
    assert m["bounces"] > 0  # persistent flippers deflect the ball without a trigger
    assert 0.0 <= m["conversion_rate"] <= 1.0


def test_network_loop_on_torch_plays_and_is_deterministic():
    pytest.importorskip("numba")
    from backends import compile
    from pinball_model import load_pinball

    loop = ClosedLoop(compile(load_pinball(), "torch"), regime="binary", seed=0, n_episodes=1, max_episode_s=4.0)
    a = loop.run()
    _check_consistent(a, 1)
    assert a["decoder"] == "network" and a["latency_net_ms"] == 5.0
    assert a["step_ms_mean"] > 0 and a["seen_fraction"] > 0.2
    assert 10.0 < a["reaction_ms_mean"] <= 21.7 + 1e-9  # AECP package (<= 16.7 ms) + 5 ms
    b = loop.run()
    assert {k: b[k] for k in CONSISTENT + ("packages", "events")} == \
        {k: a[k] for k in CONSISTENT + ("packages", "events")}


def test_experiments_registered_cells_run_and_report(tmp_path):
    from experiments import EXPERIMENTS
    from experiments import closed_loop as cl
    from experiments.base import cell_key

    assert {"binary_gate", "solid_sweep"} <= set(EXPERIMENTS)
    full = cl.binary_cells(False, "torch")
    assert len(full) == 10 and {c["episodes"] for c in full} == {100} and len({c["seed"] for c in full}) == 10
    sweep = cl.solid_cells(False, "torch")
    assert [c["size"] for c in sweep] == list(range(1, 10)) and {c["episodes"] for c in sweep} == {30}
    assert [c["size"] for c in cl.solid_cells(True, "torch")] == [1, 5, 9]
    for c in full + sweep:
        json.dumps(c)
        cell_key(c)
    row = cl.run_cell({"run": 0, "seed": 2, "episodes": 1, "regime": "binary", "decoder": "oracle",
                       "max_episode_s": 5.0})
    json.dumps(row)
    assert row["episodes"] == 1 and row["run"] == 0 and "episode_table" not in row
    md = cl.binary_report([row, {**row, "run": 1}], tmp_path / "bg")
    for f in ("binary_gate_runs.csv", "binary_gate_vs_humans.csv", "binary_gate_vs_humans.md",
              "binary_gate_economy.png"):
        assert (tmp_path / "bg" / f).stat().st_size > 0, f
    assert "56.1" in md and "player 10" in md
    rows = [cl.run_cell({"size": s, "seed": 1, "episodes": 1, "regime": "solid", "decoder": "oracle",
                         "max_episode_s": 4.0}) for s in (1, 9)]
    md = cl.solid_report(rows, tmp_path / "ss")
    assert (tmp_path / "ss" / "solid_sweep.png").stat().st_size > 0
    assert "s1" in md and "s9" in md and (tmp_path / "ss" / "solid_sweep.csv").exists()


def test_paper_reference_table():
    from experiments.closed_loop import paper_reference

    ref = paper_reference()["binary_gate"]
    assert "tab:human_test" in ref["source"]
    hits = [p["hits"] for p in ref["players"].values()]
    acts = [p["actions"] for p in ref["players"].values()]
    assert len(hits) == 10 and sum(hits) / 10 == pytest.approx(ref["human_avg"]["hits"])
    assert sum(acts) / 10 == pytest.approx(ref["human_avg"]["actions"])
    assert ref["npa"]["hit_rate_pct"] == pytest.approx(100 * 64 / 114, abs=0.05)


def test_cli_loop_writes_metrics_and_picture(tmp_path, capsys):
    from snn_compile.loop_command import add_subcommands

    ap = argparse.ArgumentParser()
    add_subcommands(ap.add_subparsers(dest="cmd"))
    args = ap.parse_args(["loop", "--decoder", "oracle", "--episodes", "1", "--max-episode-s", "5", "--quiet",
                          "--out", str(tmp_path)])
    assert args.func(args) == 0
    assert "hit rate" in capsys.readouterr().out
    for f in ("loop_metrics.csv", "loop_metrics.md", "loop_metrics.json", "loop_episodes.csv", "loop_game.png"):
        assert (tmp_path / f).stat().st_size > 0, f
    with pytest.raises(SystemExit):
        ap.parse_args(["loop", "--size", "s12"])
