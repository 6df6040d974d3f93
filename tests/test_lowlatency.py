"""The low-latency sP network and the retuned WTA (experiments/tune.py, docs/tuning.md)."""

import json

import numpy as np
import pytest

from experiments import tune
from experiments.package_windows import simulate_windows
from pinball_model import (LOW_LATENCY, PAPER, PINBALL_LOWLATENCY_YAML, PinballParams, build_pinball, load_network,
                           load_pinball)
from pinball_model.decode import WTA_DIRECTIONS
from snn_graph import load

SKIP_MS = 100.0  # windows before this: the network filling up
# 1000 px/s circle, cw, 1.5 s, lag in 1 ms steps: the paper's network trails by 98 ms (70 deg at zero lag),
# measured; the low-latency one by 24 ms (19 deg). The bound is the goal.
LAG_BOUND_MS = tune.MAX_LAG_MS
MAE0_BOUND_DEG = 25.0
AGREE_BOUND = 85.0  # % of windows where the ds_wta decision is the DS argmax
# the ds_wta parameters before the retuning (the paper network's original choice)
OLD_WTA = {"wta_weight": 0.05, "wta_inhibition": 0.5, "wta.tau_m": 10.0, "wta.tau_syn_E": 20.0, "wta.tau_syn_I": 20.0}


def _program(params):
    from backends import compile

    return compile(build_pinball(params), "torch")


def test_lowlatency_yaml_is_the_builder_preset():
    assert load(PINBALL_LOWLATENCY_YAML) == build_pinball(LOW_LATENCY)
    assert load_network("lowlatency") == build_pinball(LOW_LATENCY)
    assert load_network("paper") == load_pinball() == build_pinball(PAPER)
    # same architecture and neuron counts as the paper's network
    ll, paper = build_pinball(LOW_LATENCY), load_pinball()
    assert {n: p.shape for n, p in ll.populations.items()} == {n: p.shape for n, p in paper.populations.items()}
    assert [(p.pre, p.post, p.receptor, p.connector) for p in ll.projections] == \
        [(p.pre, p.post, p.receptor, p.connector) for p in paper.projections]
    assert LOW_LATENCY != PAPER
    with pytest.raises(Exception, match="unknown network"):
        load_network("fast")


def _circle_lag(params):
    w = simulate_windows({"trajectory": "circle", "rotation": "cw", "speed": 1000.0, "duration_s": 1.5}, 3, 16.7,
                         "torch", keep_raster=True, program=_program(params))
    return tune.angle_metrics(w)


def test_lowlatency_lag_on_a_circle_is_short_and_the_papers_is_not():
    ll, paper = _circle_lag(LOW_LATENCY), _circle_lag(PAPER)
    print("lowlatency", ll, "paper", paper)
    assert ll["lag_fine_ms"] <= LAG_BOUND_MS and ll["mae_deg"] <= MAE0_BOUND_DEG
    assert paper["lag_fine_ms"] > LAG_BOUND_MS and paper["mae_deg"] > MAE0_BOUND_DEG


def test_timing_scores_judge_the_dot_and_the_circles_in_1_ms_steps():
    """evaluate_timing's worst lag and silence cover the spinning dot as well as the circles, in 1 ms steps."""
    row = tune.evaluate_timing(PAPER, circle_s=1.0, screen=False, dot=True)
    runs = [f"circle{s:g}{r}" for s, r in tune.CIRCLES] + (["dot1000"] if "dot1000_lag_ms" in row else [])
    assert row["max_lag_ms"] == max(row[f"{k}_lag_fine_ms"] for k in runs)
    assert row["max_silent"] == max(row[f"{k}_silent"] for k in runs)
    if "dot1000_silent" in row:  # the paper network's readout is silent in ~40 % of the dot's windows only
        assert row["max_silent"] == row["dot1000_silent"] > max(row[f"circle{s:g}{r}_silent"] for s, r in tune.CIRCLES)
    assert all(abs(row[f"{k}_lag_fine_ms"] - row[f"{k}_lag_ms"]) < 5 for k in runs)
    assert row["feasible"] == (row["max_lag_ms"] <= tune.MAX_LAG_MS and row["max_silent"] <= tune.MAX_SILENT)


def test_ds_wins_counts_the_right_winners_only():
    acc = {"passed": 20, "total": 24, "failures": [{"direction": 0, "winner": 0}, {"direction": 45, "winner": 90},
                                                   {"direction": 90, "winner": 90}, {"direction": 135, "winner": 0}]}
    assert tune.ds_wins(acc) == {"ds_wins": 22, "ds_cases": 24, "acceptance_passed": 20}


def _agreement(params, speed, directions=(45, 135, 225, 315)):
    """% of windows (ball in view and moving) where the ds_wta decision equals the DS populations' argmax,
    on a short line per direction at ``speed``."""
    prog = _program(params)
    dirs = np.array(WTA_DIRECTIONS)
    agree, n = 0, 0
    for d in directions:
        w = simulate_windows({"trajectory": "line", "direction_deg": float(d), "speed": speed, "duration_s": 1.5},
                             3, 16.7, "torch", program=prog)
        ok = (w["in_view"] & (w["speed"] > 0) & (w["w1"] > w["w0"]) & (w["ds"].max(axis=1) > 0)
              & (w["p0"] >= SKIP_MS))
        wta = np.where(w["wta"].max(axis=1) > 0, dirs[np.argmax(w["wta"], axis=1)], -1)  # silent WTA: a miss
        agree += int((wta[ok] == dirs[np.argmax(w["ds"], axis=1)][ok]).sum())
        n += int(ok.sum())
    return 100.0 * agree / max(n, 1)


# where the old WTA parameters break on each network (measured on diagonal lines, windows after 100 ms,
# agreement new / old): paper at 1000 px/s 95 / 78 %, low-latency at 500 px/s 90 / 12 %
@pytest.mark.parametrize("name, params, speed", [("paper", PAPER, 1000.0), ("lowlatency", LOW_LATENCY, 500.0)])
def test_wta_agrees_with_the_ds_argmax_on_diagonals(name, params, speed):
    new = _agreement(params, speed)
    old = _agreement(tune.apply(params, OLD_WTA), speed)
    print(name, "agreement new", new, "old", old)
    assert new >= AGREE_BOUND > old


def test_wta_simulation_is_the_networks():
    """The WTA-only re-simulation (what the WTA search scores) reproduces the full network's ds_wta spikes."""
    traces = tune.record_ds(PAPER, [45], {"step": 500.0, "top": 1000.0, "hold_s": 0.3, "cycles": 1})
    counts = tune.simulate_wta(traces, [{}, {"wta_weight": 0.0}])
    assert traces[0]["wta"].sum() > 0
    assert np.array_equal(counts[0, 0], traces[0]["wta"])
    assert counts[1, 0].sum() == 0


def test_tune_quick_writes_its_results(tmp_path, capsys):
    from snn_compile.pinball_cli import main

    yaml_out = tmp_path / "ll.yaml"
    assert main(["tune", "--quick", "--no-progress", "-o", str(tmp_path), "--write-yaml", str(yaml_out)]) == 0
    res = json.loads((tmp_path / "result.json").read_text())
    assert len(res["timing_grid"]) >= 1 and "wta_winner" in res and res["params_code"].startswith("LOW_LATENCY")
    timing = (tmp_path / "timing.csv").read_text().splitlines()
    assert len(timing) == 1 + len(tune.grid(tune.TIMING_GRID_QUICK))
    assert len((tmp_path / "wta.csv").read_text().splitlines()) == 1 + len(tune.grid(tune.WTA_GRID_QUICK))
    g = load(yaml_out)
    assert g.n_neurons == 24620
    assert main(["tune", "--quick", "--base", "nonsense", "-o", str(tmp_path)]) == 2
    assert "unknown network" in capsys.readouterr().err


def test_lowlatency_preset_is_the_documented_search_winner():
    """LOW_LATENCY is what snn-pinball tune chose (docs/tuning/result_lowlatency.json), not hand-edited."""
    from dataclasses import asdict
    from pathlib import Path

    res = json.loads((Path(__file__).resolve().parents[1] / "docs" / "tuning" / "result_lowlatency.json").read_text())
    assert res["params"] == json.loads(json.dumps(asdict(LOW_LATENCY)))
    assert res["timing_winner"]["feasible"] and res["confirmed"]["accuracy"] >= tune.MIN_WTA_ACCURACY
    win = res["timing_winner"]
    assert win["max_lag_ms"] <= tune.MAX_LAG_MS and win["dot1000_lag_fine_ms"] <= tune.MAX_LAG_MS
    assert win["ds_wins"] == win["ds_cases"] == 24
