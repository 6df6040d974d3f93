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


def test_configured_latency_is_the_papers_5_ms():
    """A configuration check, not a measurement: the summed synaptic delays of pinball.yaml's longest
    input -> readout path. The measured onset (package release -> first ds_wta spike) is in
    tests/test_experiments_characterisation.py."""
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


#: The network's measured binary-gate hit rate on torch: 6 runs x 100 balls, docs/reproduction/report.md.
MEASURED_HIT_RATE = 0.464


def _random_player(seed, frames, p_press, max_episode_s):
    """Chance: the same game pressing each flipper at random frames, as often as the network acted."""
    from sim.pinball import PinballSim

    rng = np.random.default_rng(seed)
    sim = PinballSim("binary", seed=seed, max_episode_s=max_episode_s, log_ground_truth=False)
    sim.reset()
    for _ in range(frames):
        sim.step(bool(rng.random() < p_press), bool(rng.random() < p_press))
    return sim.metrics()


def test_network_loop_on_torch_plays_better_than_chance_near_its_level_and_is_deterministic():
    pytest.importorskip("numba")
    from backends import compile
    from pinball_model import load_pinball

    loop = ClosedLoop(compile(load_pinball(), "torch"), regime="binary", seed=0, n_episodes=3, max_episode_s=15.0)
    a = loop.run()
    _check_consistent(a, 3)
    assert a["decoder"] == "network" and a["latency_net_ms"] == 5.0
    assert a["step_ms_mean"] > 0 and a["seen_fraction"] > 0.2
    assert 10.0 < a["reaction_ms_mean"] <= 21.7 + 1e-9  # AECP package (<= 16.7 ms) + 5 ms
    # it plays: 32 actions, 18 hits on this seed (56 %); a random player acting as often hits 1 of 29
    n = a["actions"]
    assert n >= 15 and a["hits"] >= 8
    chance = _random_player(0, int(round(a["sim_s"] * 60)), n / (a["sim_s"] * 60) / 2, 15.0)
    assert chance["actions"] >= 10 and chance["hit_rate"] < 0.15
    assert a["hit_rate"] > chance["hit_rate"] + 0.25
    # and near its measured level: within 3 binomial standard deviations for n actions
    sigma = np.sqrt(MEASURED_HIT_RATE * (1 - MEASURED_HIT_RATE) / n)
    assert abs(a["hit_rate"] - MEASURED_HIT_RATE) < 3 * sigma, (a["hit_rate"], sigma)
    b = loop.run()
    assert {k: b[k] for k in CONSISTENT + ("packages", "events")} == \
        {k: a[k] for k in CONSISTENT + ("packages", "events")}


def test_experiments_registered_cells_run_and_report(tmp_path):
    from experiments import EXPERIMENTS
    from experiments import binary_gate, games, solid_sweep
    from experiments.base import cell_key

    assert {"binary_gate", "solid_sweep"} <= set(EXPERIMENTS)
    full = binary_gate.binary_cells(False, "torch")
    paper_game = [c for c in full if c["table"] == "upstream"]
    assert {c["network"] for c in paper_game} == {"paper", "lowlatency"}
    for net, loop in (("paper", "paper"), ("lowlatency", "paper"), ("lowlatency", "tracked")):
        # the paper's 10 runs of 100 balls on its own game, on each network; the tracked loop on the low-latency one
        runs = [c for c in paper_game if c["network"] == net and c.get("loop", "paper") == loop]
        assert len(runs) == 10 and {c["episodes"] for c in runs} == {100} and len({c["seed"] for c in runs}) == 10
    assert {(c["table"], c["network"]) for c in full} == {(t, n) for t in games.TABLES for n in games.NETWORKS}
    assert {c.get("loop", "paper") for c in full if c["table"] == "pinballsim"} == {"paper"}
    sweep = solid_sweep.solid_cells(False, "torch")
    one = [c for c in sweep if (c["table"], c["network"]) == ("upstream", "paper")]
    assert [c["size"] for c in one] == list(range(1, 10)) and {c["episodes"] for c in one} == {30}
    assert len(sweep) == 9 * len(games.TABLES) * len(games.NETWORKS)
    assert [c["size"] for c in solid_sweep.solid_cells(True, "torch")] == [1, 5, 9]
    for c in full + sweep:
        json.dumps(c)
        cell_key(c)
    row = games.run_cell({"run": 0, "seed": 2, "episodes": 1, "regime": "binary", "decoder": "oracle",
                          "max_episode_s": 5.0})
    json.dumps(row)
    assert row["episodes"] == 1 and row["run"] == 0 and "episode_table" not in row
    assert row["table"] == "upstream" and row["network"] == "paper"  # the paper's game is the default
    other = {**row, "run": 0, "table": "pinballsim", "hits": 0, "actions": 4, "episodes": 1,
             "hits_per_episode": 0.0, "actions_per_episode": 4.0, "hit_rate": 0.0}
    tracked = games.run_cell({"run": 0, "seed": 2, "episodes": 1, "regime": "binary", "decoder": "oracle",
                              "max_episode_s": 5.0, "loop": "tracked"})
    assert tracked["loop"] == "tracked" and row["loop"] == "paper"
    assert tracked["horizon"] == "apply" and tracked["size"] == 4  # the preset's settings reached ClosedLoop
    md = binary_gate.binary_report([row, {**row, "run": 1}, other, tracked], tmp_path / "bg")
    for f in ("binary_gate_runs.csv", "binary_gate_vs_humans.csv", "binary_gate_vs_humans.md",
              "binary_gate_spread.csv", "binary_gate_economy.png"):
        assert (tmp_path / "bg" / f).stat().st_size > 0, f
    assert "56.1" in md and "player 10" in md
    # one summary row per (table, network), each from its own runs only
    assert "upstream table, paper network, 2 run(s), 2 episodes" in md
    assert "pinballsim table, paper network, 1 run(s), 1 episodes" in md
    assert "upstream table, paper network, tracked loop, 1 run(s), 1 episodes" in md
    from experiments.metrics import return_pct

    assert return_pct(64, 100) == pytest.approx(39.02, abs=0.01)  # the paper's nPA: 0.64 hits per ball, all drain
    assert return_pct(0, 0) == 0.0
    spread = (tmp_path / "bg" / "binary_gate_spread.csv").read_text().splitlines()
    assert len(spread) == 4 and spread[1].startswith("upstream,paper,paper,2,")
    assert spread[2].startswith("upstream,paper,tracked,1,") and spread[3].startswith("pinballsim,")
    rows = [games.run_cell({"size": s, "seed": 1, "episodes": 1, "regime": "solid", "decoder": "oracle",
                            "max_episode_s": 4.0}) for s in (1, 9)]
    md = solid_sweep.solid_report(rows, tmp_path / "ss")
    assert (tmp_path / "ss" / "solid_sweep.png").stat().st_size > 0
    assert "s1" in md and "s9" in md and (tmp_path / "ss" / "solid_sweep.csv").exists()


def test_paper_reference_table():
    from experiments.games import paper_reference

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


def test_binary_gate_caveats_are_computed_from_the_runs():
    from experiments.binary_gate import game_caveats
    from experiments.games import paper_reference

    npa = paper_reference()["binary_gate"]["npa"]
    rows = [{"episodes": 100, "drains": 76, "hits": 1430}, {"episodes": 50, "drains": 50, "hits": 700}]
    text = "\n".join(game_caveats(rows, npa, "pinballsim"))
    assert "24 of 150 balls (16 %) ended at the episode time limit" in text
    assert f"14.20 hits per ball, {14.2 / npa['hits_per_episode']:.1f}x the paper's" in text
    assert "hits per ball" not in "\n".join(game_caveats(rows, npa, "upstream"))  # the paper's own game
    close = game_caveats([{"episodes": 100, "drains": 100, "hits": 70}], npa, "pinballsim")
    assert close == []  # every ball drained, within 2x of the paper: nothing to say
    assert game_caveats([], npa) == []
