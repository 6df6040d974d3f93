"""PyNN 0.13.0's own system scenarios against the front end (tools/pynn_scenarios.py): none may be wrong or
crash on the reference and torch targets, each either passes or is refused with a clear error naming what it
asks for; and every scenario that uses only what the front end offers passes. pyNN.nest, run beside, passes
the ones it declares (the runner's own yardstick). PyNN's sdist comes from the package index once
(.cache/pynn-0.13.0)."""

import json
import subprocess
import sys

from conftest import ROOT

#: scenarios whose features the front end offers (IF_curr_exp, SpikeSourceArray / Poisson, StaticSynapse,
#: PyNN's connectors, spikes and v, reset, setup again): they must pass on the reference
SUPPORTED = {"test__simulation_control::test_reset", "test__simulation_control::test_reset_with_clear",
             "test__simulation_control::test_reset_with_spikes", "test__simulation_control::test_setup",
             "test_cell_types::test_SpikeSourcePoisson", "test_cell_types::test_issue511",
             "test_cell_types::test_update_SpikeSourceArray", "test_connection_handling::test_issue672",
             "test_parameter_handling::test_issue241"}


def test_pyNN_system_scenarios(tmp_path):
    out = tmp_path / "scenarios.json"
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "pynn_scenarios.py"), "--sim", "nest",
                           "--sim", "snn:reference", "--sim", "snn:torch", "--json", str(out), "--strict"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    rows = json.loads(out.read_text())
    by = {(r["scenario"], r["spec"]): r for r in rows}
    scenarios = {r["scenario"] for r in rows}
    assert len(scenarios) == 66
    nest = [r for r in rows if r["spec"] == "nest" and r["outcome"] != "not declared"]
    assert len(nest) == 64 and all(r["outcome"] == "passed" for r in nest)
    for spec in ("snn:reference", "snn:torch"):
        ours = [r for r in rows if r["spec"] == spec]
        assert {r["outcome"] for r in ours} <= {"passed", "refused", "skipped"}
        assert all(r["detail"] and "not supported" in r["detail"] or "only" in r["detail"] or
                   "varies" in r["detail"] or "spike_precision" in r["detail"]
                   for r in ours if r["outcome"] == "refused"), [r["detail"] for r in ours if r["outcome"] == "refused"]
    for name in SUPPORTED:
        assert by[(name, "snn:reference")]["outcome"] == "passed", by[(name, "snn:reference")]
