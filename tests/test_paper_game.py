"""The reproduction on both networks and both tables: the closed loop's table and network choice,
the per-network characterisation sections and the "Beyond the paper" summary."""

from __future__ import annotations

import argparse
import json

import pytest

from experiments.beyond import beyond_section, parameter_changes
from experiments.networks import per_network


def test_loop_cli_plays_the_chosen_table(tmp_path, capsys):
    from snn_compile.loop_command import add_subcommands

    ap = argparse.ArgumentParser()
    add_subcommands(ap.add_subparsers(dest="cmd"))
    args = ap.parse_args(["loop", "--decoder", "oracle", "--episodes", "1", "--max-episode-s", "3", "--quiet",
                          "--table", "pinballsim", "--out", str(tmp_path)])
    assert args.func(args) == 0
    assert "(pinballsim table, paper network)" in capsys.readouterr().out
    assert json.loads((tmp_path / "loop_metrics.json").read_text())["table"] == "pinballsim"
    assert ap.parse_args(["loop"]).table == "upstream" and ap.parse_args(["loop"]).network == "paper"
    with pytest.raises(SystemExit):
        ap.parse_args(["loop", "--table", "flat"])
    with pytest.raises(SystemExit):
        ap.parse_args(["loop", "--network", "fast"])


def test_per_network_report_writes_each_network_apart(tmp_path):
    seen = []

    def report(rows, out_dir):
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "fig.png").write_bytes(b"png")
        seen.append((sorted({r["network"] for r in rows}), out_dir))
        return f"### Title\n\n{len(rows)} rows\n\n![figure](fig.png) [a link](https://example.org)"

    rows = [{"network": "paper"}] * 3 + [{"network": "lowlatency"}] * 2
    md = per_network(report)(rows, tmp_path)
    assert seen == [(["paper"], tmp_path), (["lowlatency"], tmp_path / "lowlatency")]
    paper, low = md.split("#### The same on the lowlatency network")
    assert "3 rows" in paper and "![figure](fig.png)" in paper
    assert "2 rows" in low and "![figure](lowlatency/fig.png)" in low and "#### Title" in low
    assert "(https://example.org)" in low  # absolute links are left alone


def _bg(net, hits, actions, episodes=100, table="upstream"):
    return {"network": net, "table": table, "hits": hits, "misses": actions - hits, "actions": actions,
            "episodes": episodes}


def test_beyond_section_is_computed_from_the_rows():
    rows = {"binary_gate": [_bg("paper", 60, 100), _bg("paper", 40, 100), _bg("lowlatency", 90, 120),
                            _bg("lowlatency", 5, 500, table="pinballsim")],
            "direction_accuracy": [{"network": n, "rf": 3, "dt_ms": 16.7, "accuracy": a, "accuracy_ds": 90.0}
                                   for n, a in (("paper", 91.0), ("paper", 93.0), ("lowlatency", 88.0))]
            + [{"network": "paper", "rf": 5, "dt_ms": 16.7, "accuracy": 10.0, "accuracy_ds": 10.0}],
            "angle_readout": [{"network": "lowlatency", "rf": 3, "sigma": 30.0, "speed": 1000.0, "mae_deg": 8.0,
                               "lag_ms": 20}]}
    md = beyond_section(rows)
    line = {r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]] for r in md.splitlines()
            if r.startswith("| ") and not r.startswith("| quantity")}
    hit = line["binary-gate hit rate on the paper's game (%)"]
    assert hit[1] == "50.0" and hit[2] == "75.0" and hit[4] == "met"  # the pinballsim run is not the paper's game
    assert line["hits per ball"][1:3] == ["0.50", "0.90"] and line["hits per ball"][4] == "met"
    acc = line["ds_wta direction accuracy, RF 3x3 / ΔT 16.7 ms (%)"]
    assert acc[0] == "68.5" and acc[1] == "92.0" and acc[2] == "88.0" and acc[4] == "not met"  # RF 5 left out
    err = line["angle error at 1000 px/s, no lag correction (deg)"]
    assert err[1] == "not run" and err[2] == "8.0" and err[4] == "met"
    assert line["binary-gate hit rate, tracked loop (%)"][2:5] == ["not run", ">= 70", "not run"]
    assert beyond_section({}).count("not run") >= 6
    # the tracked loop's runs have rows of their own, and do not enter the paper loop's figures
    rows["binary_gate"] += [{**_bg("lowlatency", 80, 100), "loop": "tracked"}]
    line = {r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]] for r in beyond_section(rows).splitlines()
            if r.startswith("| ") and not r.startswith("| quantity")}
    assert line["binary-gate hit rate on the paper's game (%)"][2] == "75.0"
    assert line["binary-gate hit rate, tracked loop (%)"][2:5] == ["80.0", ">= 70", "met"]


def test_beyond_section_keeps_the_displays_apart_and_judges_the_fine_lag():
    cell = {"network": "lowlatency", "rf": 3, "sigma": 30.0, "speed": 1000.0}
    rows = {"angle_readout": [{**cell, "mae_deg": 20.0, "lag_ms": 25, "lag_fine_ms": 27, "floor_mae_deg": 11.0},
                              {**cell, "display": "ideal", "mae_deg": 12.0, "lag_ms": 15, "lag_fine_ms": 17,
                               "floor_mae_deg": 4.0},
                              {**cell, "display": "120 Hz", "mae_deg": 2.0, "lag_ms": 0, "lag_fine_ms": 0,
                               "floor_mae_deg": 1.0}]}
    md = beyond_section(rows)
    line = {r.split("|")[1].strip(): [c.strip() for c in r.split("|")[2:-1]] for r in md.splitlines()
            if r.startswith("| ") and not r.startswith("| quantity")}
    # the 60 Hz goal rows read the 60 Hz cells only: the other displays do not lower them
    assert line["angle error at 1000 px/s, no lag correction (deg)"][2:5] == ["20.0", "<= 10", "not met"]
    assert line["… an ideal estimator through the same display (deg; no network that reports the motion it is "
                "shown does better)"][2] == "11.0"
    assert line["angle error at 1000 px/s on an ideal, continuous display (deg)"][2] == "12.0"
    assert line["… an ideal estimator through the ideal display (deg)"][2] == "4.0"
    assert line["direction lag at 1000 px/s (ms, the lag minimising the error, 5 ms steps)"][2:5] == ["25", "<= 25", "met"]
    assert line["… the same lag in 1 ms steps"][2:5] == ["27", "<= 25", "not met"]
    assert "errs by 11.0°" in md and "falls to 4.0°" in md and "error to 12.0°" in md


def test_the_low_latency_preset_differs_in_timing_only():
    changed = {c["parameter"] for c in parameter_changes()}
    assert "tde.tau_syn_E2" in changed and "readout.tau_syn_E" in changed
    assert not any(c.startswith(("rf_size", "input_size", "delay_")) for c in changed)  # same architecture
