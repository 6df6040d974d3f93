"""PyNN 0.13.0's own system scenarios against the front end (tools/pynn_scenarios.py): none may be wrong or
crash on the reference and torch targets, each either passes or is refused with a clear error naming what it
asks for; and every scenario that uses only what the front end offers passes (pyNN.nest's column of the table
in docs/pynn.md comes from the same tool: ``--sim nest``). PyNN's sdist comes from the package index once
(.cache/pynn-0.13.0)."""

import json
import subprocess
import sys

import pytest

from conftest import ROOT

#: scenarios whose features the front end offers (IF_curr_exp, IF_cond_exp, IF_curr_alpha without synapses,
#: SpikeSourceArray / Poisson, StaticSynapse, PyNN's connectors, DC / step / AC / noisy current sources, an
#: i_offset per neuron, spikes and v, reset, setup again): they must pass on the reference and on torch
SUPPORTED = {
    "test__simulation_control::test_reset", "test__simulation_control::test_reset_with_clear",
    "test__simulation_control::test_reset_with_spikes", "test__simulation_control::test_run_until",
    "test__simulation_control::test_setup", "test_cell_types::test_SpikeSourcePoisson",
    "test_cell_types::test_issue511", "test_cell_types::test_update_SpikeSourceArray",
    "test_connection_handling::test_connection_access_weight_and_delay",
    "test_connection_handling::test_connections_attribute", "test_connection_handling::test_issue672",
    "test_connectors::test_all_to_all_static_no_self",
    "test_connectors::test_fixed_number_post_no_replacement",
    "test_connectors::test_fixed_number_post_with_replacement",
    "test_connectors::test_fixed_number_pre_no_replacement",
    "test_connectors::test_fixed_number_pre_with_replacement", "test_connectors::test_issue309",
    "test_connectors::test_issue622", "test_electrodes::test_changing_electrode",
    "test_electrodes::test_issue165", "test_electrodes::test_issue321", "test_electrodes::test_issue437",
    "test_electrodes::test_issue442", "test_electrodes::test_issue445", "test_electrodes::test_issue451",
    "test_electrodes::test_issue483", "test_electrodes::test_issue487", "test_electrodes::test_issue497",
    "test_electrodes::test_issue512", "test_electrodes::test_issue631", "test_electrodes::test_issue759",
    "test_electrodes::test_issue_465_474_630", "test_electrodes::test_ticket226",
    "test_issue231::test_issue231", "test_issue274::test_issue274",
    "test_parameter_handling::test_issue241", "test_parameter_handling::test_issue302",
    "test_procedural_api::test_ticket195", "test_recording::test_issue499",
    "test_recording::test_mix_procedural_and_oo", "test_recording::test_record_with_filename",
    "test_recording::test_reset_recording", "test_recording::test_sampling_interval",
    "test_scenario1::test_scenario1", "test_ticket166::test_ticket166"}


def test_pyNN_system_scenarios(tmp_path):
    out = tmp_path / "scenarios.json"
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "pynn_scenarios.py"),
                           "--sim", "snn:reference", "--sim", "snn:torch", "--json", str(out), "--strict"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=900)
    if done.returncode == 2 and "cannot download the PyNN" in done.stderr:  # no package index: nothing to run
        pytest.skip(done.stderr.strip().splitlines()[-1])
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    rows = json.loads(out.read_text())
    by = {(r["scenario"], r["spec"]): r for r in rows}
    scenarios = {r["scenario"] for r in rows}
    assert len(scenarios) == 66
    for spec in ("snn:reference", "snn:torch"):
        ours = [r for r in rows if r["spec"] == spec]
        assert {r["outcome"] for r in ours} <= {"passed", "refused", "skipped"}
        refused = [r["detail"] for r in ours if r["outcome"] == "refused"]
        assert all(any(why in d for why in ("is not supported by snn-compile", "varies across its neurons",
                                             "spike_precision")) for d in refused), refused
    for name in SUPPORTED:
        for spec in ("snn:reference", "snn:torch"):
            assert by[(name, spec)]["outcome"] == "passed", by[(name, spec)]
