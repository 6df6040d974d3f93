"""What the SpiNNaker deployment writes, file by file, against values worked out by hand from the graph
(names, sizes, synapse counts, delays in ms, sPyNNaker's delta weight, current times); a board run
(``compile(graph, "spinnaker").run``) with the board answered by the reference through the PyNN front end;
the mapping report's text, and the mapping worker run in this process on one tiny graph (15 s in all;
tests/test_spinnaker.py maps the larger graphs, in subprocesses)."""

import configparser
import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from backends.conformance import CASES
from backends.spinnaker import program as spinnaker_program
from backends.spinnaker.board import board_configured
from backends.spinnaker.generate import _fmt, file_stem, projection_labels, script_name, write_deployment
from snn_compile import compile
from snn_graph import (LIF, AllToAll, DeltaLIF, FromList, Graph, GraphError, Izhikevich, Population, Projection,
                       SpikeSource, StepCurrent, make_events)

CASE = {c.name: c for c in CASES}
DT = 0.5
DELTA = dict(cm=0.5, tau_m=10.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-65.0, v_thresh=-50.0)


def deploy_graph(name="deploy") -> Graph:
    """A channels camera, a LIF map whose neurons start apart, an Izhikevich pair (u apart), a DeltaLIF readout
    that feeds back, two projections sharing a label (receptors apart), two sharing label and receptor; dt 0.5."""
    pops = {"cam": Population("cam", (2, 3, 4), SpikeSource("channels")),
            "edge": Population("edge", (6, 8), LIF(tau_syn_E=2.0, tau_syn_I=4.0),
                               initial={"v": np.linspace(-70.0, -55.0, 48)}),
            "izh": Population("izh", (2,), Izhikevich(tau_syn_E=3.0), initial={"u": [-15.0, -12.5]}),
            "out": Population("out", (25,), DeltaLIF(**DELTA))}
    projs = [Projection("cam", "edge", FromList(((0, 1, 0.25, 0.5), (13, 47, 0.5, 1.5))), "excitatory", 2.0, 0.5),
             Projection("edge", "izh", AllToAll(), "excitatory", 0.5, 1.0),
             Projection("edge", "izh", AllToAll(), "inhibitory", 0.25, 1.5),
             Projection("izh", "out", AllToAll(), "excitatory", 0.4, 0.5),
             Projection("izh", "out", AllToAll(), "excitatory", 0.1, 2.0),
             Projection("out", "edge", AllToAll(), "inhibitory", 0.05, 0.5, recurrent=True)]
    currents = [StepCurrent("edge", [4, 10], [0.5, 0.0], neurons=[0, 2], name="dc"),
                StepCurrent("out", [3], [-0.25])]
    return Graph(pops, projs, DT, name, currents=currents)


@pytest.fixture(scope="module")
def deployment(tmp_path_factory):
    out = tmp_path_factory.mktemp("deployment")
    script = write_deployment(deploy_graph(), out, "studies/deploy.yaml")
    return out, script, script.read_text()


def test_names_of_files_and_labels():
    assert file_stem("ds_0->ds_wta") == "ds_0__ds_wta"
    assert file_stem("->a b<-") == "a__b"  # runs of other characters become one "__", none at the ends
    assert file_stem("v1.2") == "v1.2"
    assert script_name(deploy_graph("pinball v2")) == "run_pinball__v2.py"
    assert script_name(deploy_graph(None)) == "run_network.py"
    assert projection_labels(deploy_graph()) == [
        "cam->edge", "edge->izh:excitatory", "edge->izh:inhibitory", "izh->out:excitatory#0",
        "izh->out:excitatory#1", "out->edge"]


@pytest.mark.parametrize("value, text", [(1.0, "1.0"), (-60.0, "-60.0"), (0.25, "0.25"), (2.5, "2.5"),
                                         (0.001, "0.001"), (1e-05, "1e-05"), (3, "3.0"), (1 / 3, "0.3333333333333333"),
                                         (1e-10, "1e-10"), (2.5e-20, "2.5e-20"), (1e20, "1e+20")])
def test_numbers_are_written_so_that_python_reads_back_the_same_float(value, text):
    assert _fmt(value) == text and float(text) == value


def test_network_json_lists_what_the_script_builds(deployment):
    out, script, _ = deployment
    net = json.loads((out / "network.json").read_text())
    assert (net["name"], net["dt_ms"], net["generated_from"]) == ("deploy", 0.5, "studies/deploy.yaml")
    assert (net["spynnaker"], net["pynn"]) == ("1!7.4.1", "0.13.0")  # requirements.txt's pins
    # layer order: the camera, the map it feeds, the pair, the readout (its feedback to the map ignored)
    assert net["populations"] == [
        {"name": "cam", "shape": [2, 3, 4], "size": 24, "model": "SpikeSource", "pynn": "SpikeSourceArray"},
        {"name": "edge", "shape": [6, 8], "size": 48, "model": "LIF", "pynn": "IF_curr_exp"},
        {"name": "izh", "shape": [2], "size": 2, "model": "Izhikevich", "pynn": "Izhikevich"},
        {"name": "out", "shape": [25], "size": 25, "model": "DeltaLIF", "pynn": "IF_curr_delta"}]
    rows = [(p["label"], p["pre"], p["post"], p["receptor"], p["pynn_receptor"], p["connector"], p["synapses"],
             p["file"]) for p in net["projections"]]
    assert rows == [
        ("cam->edge", "cam", "edge", "excitatory", "excitatory", "FromList", 2, "connections/cam__edge.npz"),
        ("edge->izh:excitatory", "edge", "izh", "excitatory", "excitatory", "AllToAll", 96,
         "connections/edge__izh__excitatory.npz"),
        ("edge->izh:inhibitory", "edge", "izh", "inhibitory", "inhibitory", "AllToAll", 96,
         "connections/edge__izh__inhibitory.npz"),
        ("izh->out:excitatory#0", "izh", "out", "excitatory", "excitatory", "AllToAll", 50,
         "connections/izh__out__excitatory__0.npz"),
        ("izh->out:excitatory#1", "izh", "out", "excitatory", "excitatory", "AllToAll", 50,
         "connections/izh__out__excitatory__1.npz"),
        ("out->edge", "out", "edge", "inhibitory", "inhibitory", "AllToAll", 1200, "connections/out__edge.npz")]
    assert net["sources"] == {"cam": {"width": 4, "height": 3, "polarity": "channels", "size": 24}}
    assert net["record"] == ["edge", "izh", "out"]
    assert net["live_output"] == ["edge", "out"]  # the first map (the ball's position) and the readout
    assert net["live_ports"] == {"spynnaker_notify": 19999, "bridge_in": 17893, "bridge_out": 17894}
    assert net["written_by"].startswith("snn-compile ")
    assert sorted(p.name for p in (out / "connections").iterdir()) == sorted(r[-1][12:] for r in rows)


def test_connection_lists_are_pynn_rows_in_na_and_ms(deployment):
    out, _, _ = deployment
    with np.load(out / "connections" / "cam__edge.npz") as z:
        assert z["pre"].dtype == np.uint32 and z["post"].dtype == np.uint32
        order = np.argsort(z["pre"])
        assert z["pre"][order].tolist() == [0, 13] and z["post"][order].tolist() == [1, 47]
        assert z["weight"][order].tolist() == [0.5, 1.0]  # the row's weight times the projection's 2.0 nA
        assert z["delay"][order].tolist() == [0.5, 1.5]  # each row's own delay, in ms
    with np.load(out / "connections" / "edge__izh__inhibitory.npz") as z:
        # a magnitude: the receptor gives the sign; 1.5 ms is 3 steps of 0.5 ms, written back as 1.5 ms
        assert set(z["weight"].tolist()) == {0.25} and set(z["delay"].tolist()) == {1.5}
        assert sorted(zip(z["pre"].tolist(), z["post"].tolist())) == [(i, j) for i in range(48) for j in range(2)]
    # sPyNNaker's IF_curr_delta adds weight / dt to the closed form's input: the membrane moves by
    # (1 - exp(-dt / tau_m)) (tau_m / cm) w / dt, so an IR jump of 0.4 mV is this weight
    per_mv = DT / ((1.0 - math.exp(-DT / DELTA["tau_m"])) * (DELTA["tau_m"] / DELTA["cm"]))
    with np.load(out / "connections" / "izh__out__excitatory__0.npz") as z:
        np.testing.assert_allclose(z["weight"], 0.4 * per_mv, rtol=1e-12)
        assert set(z["delay"].tolist()) == {0.5}
    with np.load(out / "connections" / "izh__out__excitatory__1.npz") as z:
        np.testing.assert_allclose(z["weight"], 0.1 * per_mv, rtol=1e-12)
        assert set(z["delay"].tolist()) == {2.0}
    with np.load(out / "connections" / "out__edge.npz") as z:
        assert len(z["pre"]) == 1200 and set(z["weight"].tolist()) == {0.05}  # onto a LIF: nA as they are


def test_initial_states_and_currents_are_files_in_pynn_names_and_ms(deployment):
    out, _, _ = deployment
    assert sorted(p.name for p in (out / "initial").iterdir()) == ["edge.npz", "izh.npz"]
    with np.load(out / "initial" / "edge.npz") as z:
        assert z.files == ["v"] and z["v"].tolist() == np.linspace(-70.0, -55.0, 48).tolist()
    with np.load(out / "initial" / "izh.npz") as z:
        assert z.files == ["u"] and z["u"].tolist() == [-15.0, -12.5]
    with np.load(out / "currents" / "0.npz") as z:
        assert sorted(z.files) == ["amplitudes", "neurons", "times"]
        assert (z["times"].tolist(), z["amplitudes"].tolist(), z["neurons"].tolist()) == ([2.0, 5.0], [0.5, 0.0],
                                                                                          [0, 2])
    with np.load(out / "currents" / "1.npz") as z:  # no neurons given: all of them
        assert sorted(z.files) == ["amplitudes", "times"]
        assert (z["times"].tolist(), z["amplitudes"].tolist()) == ([1.5], [-0.25])


def test_the_script_says_what_each_population_and_projection_is(deployment):
    out, script, text = deployment
    assert script.name == "run_deploy.py"
    assert text.startswith('#!/usr/bin/env python3\n"""deploy: 99 neurons, 4 populations, 6 projections, for '
                           'SpiNNaker.\n\nGenerated by snn-compile ')
    assert " from studies/deploy.yaml. Populations and projections are\n" in text
    assert "gives the sign), delays in ms, time step 0.5 ms.\n" in text and "\nDT = 0.5  # ms\n" in text
    lines = text.splitlines()
    # what the script's own functions read: its sources, what it records, its live outputs and ports
    for line in ['SOURCES = {"cam": {"width": 4, "height": 3, "polarity": "channels", "size": 24}}',
                 "RECORD = ['edge', 'izh', 'out']", "LIVE_OUTPUT = ['edge', 'out']",
                 'PORTS = {"spynnaker_notify": 19999, "bridge_in": 17893, "bridge_out": 17894}',
                 '        return sim.external_devices.SpikeInjector(database_notify_port_num=PORTS["spynnaker_notify"])',
                 "def board_configured():"]:
        assert line in lines, line
    for line in [
        "    # ---- layer 0: cam ----", "    # ---- layer 1: edge ----", "    # ---- layer 2: izh ----",
        "    # ---- layer 3: out ----",
        "    # cam: 2x3x4 = 24 spike sources (channels events; neuron = y * 4 + x + H * W for ON)",
        "    pops['cam'] = sim.Population(", "        24, source_cell(sim, 'cam', spike_times, live), label='cam')",
        "    # edge: 6x8 = 48 LIF neurons (IF_curr_exp)", "        48, sim.IF_curr_exp(",
        "        initial_values={'v': initial_state('edge', 'v')}, label='edge')",
        "    # izh: 2 = 2 Izhikevich neurons (Izhikevich)",
        "    # out: 25 = 25 DeltaLIF neurons (IF_curr_delta)",
        # each connector as the network file writes it
        "    # edge->izh:inhibitory: AllToAll(allow_self=True), inhibitory -> 'inhibitory', weight 0.25 nA, "
        "delay 1.5 ms, 96 synapses",
        "    # cam->edge: FromList(connections=[[0, 1, 0.25, 0.5], [13, 47, 0.5, 1.5]]), excitatory -> "
        "'excitatory', weight 2 nA, delay 0.5-1.5 ms, 2 synapses",
        "    # out->edge: AllToAll(allow_self=True), inhibitory -> 'inhibitory', weight 0.05 nA, delay 0.5 ms, "
        "1,200 synapses",
        "    projs['izh->out:excitatory#1'] = sim.Projection(",
        "        pops['izh'], pops['out'], sim.FromListConnector(connections('izh__out__excitatory__1')),",
        "        synapse_type=sim.StaticSynapse(), receptor_type='excitatory', label='izh->out:excitatory#1')",
        "    current(sim, pops['edge'], 0)  # dc: 2 changes", "    current(sim, pops['out'], 1)  # current->out: 1 change",
    ]:
        assert line in lines, line
    # the Izhikevich pair: u per neuron from its file, v the model's one start value
    init = next(x for x in lines if "label='izh')" in x)
    assert "'u': initial_state('izh', 'u')" in init and "'v': -70.0" in init, init
    # the parameters are the model's, each written so that Python reads back the very float
    edge = deploy_graph().populations["edge"].model
    call = text[text.index("48, sim.IF_curr_exp(") + len("48, sim.IF_curr_exp("):text.index("),\n        initial_values={'v': initial_state('edge'")]
    written = dict(part.strip().split("=") for part in call.replace("\n", " ").split(","))
    assert {k: float(v) for k, v in written.items()} == {k: float(getattr(edge, k)) for k in (
        "tau_m", "cm", "v_rest", "v_reset", "v_thresh", "tau_refrac", "tau_syn_E", "tau_syn_I", "i_offset")}


def test_readme_and_board_template_tell_a_user_how_to_run_it(deployment, tmp_path, monkeypatch):
    out, _, _ = deployment
    readme = (out / "README.md").read_text()
    assert readme.startswith("# SpiNNaker deployment of `deploy`\n\nGenerated by snn-compile ")
    assert " for sPyNNaker 1!7.4.1 / PyNN 0.13.0. The files:" in readme
    assert "| `run_deploy.py` | the network as a PyNN script; run it on a board |" in readme
    assert '1. `pip install numpy "spynnaker==1!7.4.1" "pynn==0.13.0"` (Python 3.11).' in readme
    assert "3. Offline: `python run_deploy.py --input events.npy --duration 1000 --out spikes.npz`." in readme
    assert "4. Live (closed loop): `python run_deploy.py --live --duration 600000`" in readme
    assert "input population(s) (cam) as sPyNNaker `SpikeInjector`s and\nactivates live output for edge, out." in readme
    assert "(database notification on port 19999)" in readme
    assert "- **host -> board** (UDP port 17893)" in readme and "- **board -> host** (UDP port 17894)" in readme
    # the template is sPyNNaker's config format: no board named, so none is configured until the user names one
    cfg = configparser.ConfigParser()
    cfg.read_string((out / "spynnaker.cfg.template").read_text())
    assert dict(cfg["Machine"]) == {"machine_name": "None", "version": "5", "virtual_board": "False"}
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(home / "nothing"))
    (home / ".spynnaker.cfg").write_text((out / "spynnaker.cfg.template").read_text())
    assert not board_configured()
    cfg["Machine"]["machine_name"] = "192.168.240.253"
    with open(home / ".spynnaker.cfg", "w") as f:
        cfg.write(f)
    assert board_configured()


# ---- a board run, the board answered by the reference --------------------------------------------------

def _answered_by_the_reference(self, script, args):
    """The generated script run unchanged, its ``import pyNN.spiNNaker`` answered by snn-compile's PyNN front
    end on the reference (``snn-compile SCRIPT --target reference -- ARGS``)."""
    return [sys.executable, "-m", "snn_compile.cli", str(script), "--target", "reference", "--", *args]


@pytest.fixture
def board(monkeypatch):
    monkeypatch.setattr(spinnaker_program, "board_configured", lambda: True)
    monkeypatch.setattr(spinnaker_program.SpiNNakerProgram, "_script_command", _answered_by_the_reference)


def _negative_source():
    pops = {"cam": Population("cam", (3, 2), SpikeSource("negative")),
            "lif": Population("lif", (6,), LIF(cm=0.25, tau_m=10.0, v_thresh=-64.0, tau_syn_E=3.0))}
    projs = [Projection("cam", "lif", AllToAll(), "excitatory", 0.4, 1.0),
             Projection("cam", "lif", FromList(()), "inhibitory", 0.4, 2.0)]  # empty: nothing to build on a board
    ev = make_events([0, 1, 0, 1, 0, 1], [0, 2, 1, 1, 2, 0], [1000, 3000, 3500, 9000, 9200, 12000], [0, 0, 1, 0, 1, 0])
    return Graph(pops, projs, 1.0, "negative"), ev, 30.0


@pytest.mark.parametrize("name", ["every_connector", "delta_channels_sparse", "alpha_synapses", "negative"])
def test_a_board_run_reads_back_the_spikes_the_reference_computes(board, name):
    """Events -> the events file a board run writes -> the script's spike sources -> its spikes file, read back:
    a 2-D source of both polarities, a 'channels' one (ON neurons after OFF), dt 0.5 ms, and a source that
    takes OFF events only (the ON ones in the stream must not reach it)."""
    graph, events, duration = _negative_source() if name == "negative" else CASE[name].build()
    want = compile(graph, "reference").run(events, duration)
    program = compile(graph, "spinnaker")
    got = program.run(events, duration)
    neurons = [n for n, p in graph.populations.items() if not p.is_source]
    assert sorted(got.spikes) == sorted(neurons) and got.n_steps == want.n_steps and got.dt == graph.dt
    for n in neurons:
        assert np.array_equal(got.spikes[n][0], want.spikes[n][0]), n
        assert np.array_equal(got.spikes[n][1], want.spikes[n][1]), n
    assert sum(len(want.spikes[n][0]) for n in neurons) > 0
    # what the run wrote stays for a look: the deployment, the events and the spikes, in one temporary folder
    work = program._dir.parent
    assert program._dir.name == "deployment" and work.name.startswith("snn_spinnaker_run_")
    assert (work / "events.npy").is_file() and (work / "spikes.npz").is_file()
    with pytest.raises(GraphError, match="a board run simulates from t = 0, one stream") as e:
        program.step(None, 10.0)  # on from where the board run ended
    assert e.value.fix == "use run(events, duration) here, or the generated script's --live mode"


def test_an_empty_projection_is_listed_but_not_built(tmp_path):
    graph, _, _ = _negative_source()
    script = write_deployment(graph, tmp_path / "a" / "b")  # folders made as needed
    assert write_deployment(graph, tmp_path / "a" / "b") == script  # and written again over the first
    lines = script.read_text().splitlines()
    assert ("    # cam->lif:inhibitory: FromList(connections=[]), inhibitory -> 'inhibitory', weight 0.4 nA, delay 2 ms, "
            "0 synapses: none to build") in lines
    assert not any("projs['cam->lif:inhibitory']" in line for line in lines)
    net = json.loads((tmp_path / "a" / "b" / "network.json").read_text())
    # 6 sources to 6 neurons, all to all; none
    assert [(p["label"], p["synapses"]) for p in net["projections"]] == [("cam->lif:excitatory", 36),
                                                                         ("cam->lif:inhibitory", 0)]


def test_a_board_run_of_several_sources_is_refused_before_anything_is_written(board, monkeypatch):
    graph, events, duration = CASE["tde_latch"].build()
    program = compile(graph, "spinnaker")
    monkeypatch.setattr(program, "write", lambda *a: pytest.fail("wrote a deployment it cannot run"))
    with pytest.raises(GraphError) as e:
        program.run(events, duration)
    assert e.value.what == ("a board run from snn-compile takes one SpikeSource population; this network has 3 "
                            "(fac, trig, inh)")
    assert e.value.fix == ("the generated script gives its one --input file to every source: run it yourself with "
                           "that file, or give the network a single SpikeSource")


def test_a_failed_board_run_says_what_the_script_said(monkeypatch, tmp_path):
    """The script itself finds no board (snn-compile was told there is one): its own words come back."""
    pytest.importorskip("spynnaker")  # the script imports pyNN.spiNNaker before it looks for a board
    monkeypatch.setattr(spinnaker_program, "board_configured", lambda: True)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    graph, events, duration = _negative_source()
    with pytest.raises(GraphError) as e:
        compile(graph, "spinnaker").run(events, duration)
    assert e.value.what.startswith("the board run failed:\n")
    assert e.value.what.endswith("no SpiNNaker board configured: copy spynnaker.cfg.template to ~/.spynnaker.cfg "
                                 "and set machine_name (the board's IP address) or spalloc_server; or pass --virtual "
                                 "to only map the network")
    assert e.value.fix == "check the board configuration in ~/.spynnaker.cfg and that the board is reachable"


# ---- the mapping report ----------------------------------------------------------------------------------

MIB = 2 ** 20


def _report(**changes):
    """A mapping report as sPyNNaker's worker writes one: two populations on two chips, a chip that only
    routes, two that run only system cores."""
    r = {"network": "net", "machine": "virtual SpiNN-5 (48 chips)", "board_chips": 48, "board_app_cores": 808,
         "n_app_cores": 9, "n_cores_total": 14, "chips_used": ["0,0", "1,0"], "sdram_recording_steps": 1000,
         "fits": True, "populations": [{"label": "input", "size": 300}, {"label": "ds", "size": 1600}],
         "cores": {"input": [{"chip": [0, 0], "core": 1, "neurons": 256}, {"chip": [0, 0], "core": 2, "neurons": 44}],
                   "ds": [{"chip": [0, 0], "core": 3 + k, "neurons": 255} for k in range(6)]
                   + [{"chip": [1, 0], "core": 1, "neurons": 70}]},
         "chips": {"0,0": {"cores": 10, "app_cores": 8, "sdram": 3 * MIB, "sdram_available": 123469792},
                   "1,0": {"cores": 2, "app_cores": 1, "sdram": 1.5 * MIB, "sdram_available": 123469792},
                   "0,1": {"cores": 1, "app_cores": 0, "sdram": 0.25 * MIB, "sdram_available": 123469792},
                   "2,0": {"cores": 1, "app_cores": 0, "sdram": 0.5 * MIB, "sdram_available": 123469792}},
         "routing": {"0,0": {"uncompressed": 1212, "compressed": 905, "available": 1023},
                     "1,0": {"uncompressed": 4, "compressed": 2, "available": 1023},
                     "1,1": {"uncompressed": 3, "compressed": 1, "available": 1023},
                     "0,1": {"uncompressed": 0, "compressed": 0, "available": 1023}}}
    return {**r, **changes}


def test_the_mapping_report_reads_as_tables():
    from backends.spinnaker.virtual import format_report
    from snn_graph.cache import provenance

    assert format_report(_report()).splitlines() == [
        f"net on a virtual SpiNN-5 (48 chips) ({provenance()}): 9 application cores on 2 chips (14 cores with "
        "sPyNNaker's system cores; a board has 808 usable cores on 48 chips)",
        "",
        "population        neurons  cores  neurons per core",
        "input                 300      2  256, 44",
        "ds                  1,600      7  255, 70",
        "",
        "chip     cores  SDRAM MiB  of MiB  routes  compressed    of",
        "(0,0)       10       3.00     118    1212         905  1023",
        "(1,0)        2       1.50     118       4           2  1023",
        "(1,1)        0       0.00       0       3           1  1023",  # it only routes
        "2 other chips run only sPyNNaker's system cores (0.50 MiB SDRAM each at most)",
        "",
        "routing entries: 1,219 in total before compression (max 1212 on a chip), 908 after (max 905); largest "
        "SDRAM use on a chip 3.00 MiB (recording 1000 steps)",
        "fits one board: yes"]
    one = format_report(_report(chips_used=["0,0"], fits=False, chips={
        "0,0": {"cores": 10, "app_cores": 8, "sdram": 3 * MIB, "sdram_available": 123469792},
        "0,1": {"cores": 1, "app_cores": 0, "sdram": 0.25 * MIB, "sdram_available": 123469792}})).splitlines()
    assert " 9 application cores on 1 chip (14 cores " in one[0]
    assert "1 other chip runs only sPyNNaker's system cores (0.25 MiB SDRAM each at most)" in one
    assert one[-1] == "fits one board: NO"
    # no routing and no idle chip at all
    bare = format_report(_report(routing={}, chips={"0,0": {"cores": 2, "app_cores": 1, "sdram": MIB,
                                                            "sdram_available": 123469792}})).splitlines()
    assert not any("other chip" in line for line in bare)
    assert "(0,0)        2       1.00     118       0           0     0" in bare  # no routing table: nothing routed
    assert bare[-2] == ("routing entries: 0 in total before compression (max 0 on a chip), 0 after (max 0); largest "
                        "SDRAM use on a chip 1.00 MiB (recording 1000 steps)")


def test_the_mapping_worker_reads_back_what_spynnaker_built(tmp_path, monkeypatch, capsys):
    """The worker that ``map_deployment`` runs in a subprocess, run here (so that its lines are seen): the tiny
    TDE graph's report, every value either the graph's, sPyNNaker's own class names, or a count by hand."""
    from test_spinnaker import _tiny_tde_graph, assert_structurally_equal

    from backends.spinnaker import virtual

    pytest.importorskip("spynnaker")
    graph = _tiny_tde_graph()  # 4 populations of 4 neurons; a, b and tde send spikes
    write_deployment(graph, tmp_path / "dep")
    # sPyNNaker's reports go to tmp_path, which outlives the session's cache (its exit hook writes there)
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / ".spynnaker.cfg").write_text(
        f"[Machine]\nvirtual_board = True\nversion = 5\n\n[Reports]\ndefault_report_file_path = {tmp_path}\n")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    monkeypatch.setenv("HOME", str(tmp_path))  # a .spynnaker.cfg of the user's in ~ would be a second one
    monkeypatch.chdir(tmp_path)
    t0 = time.perf_counter()
    assert virtual.main([str(tmp_path / "dep"), "--out", str(tmp_path / "map")]) == 0
    wall = time.perf_counter() - t0
    r = virtual.load_report(tmp_path / "map.npz")  # the suffix is added
    assert (r["network"], r["dt_ms"], r["machine"], r["board_chips"]) == ("tiny", 1.0, "virtual SpiNN-5 (48 chips)", 48)
    assert_structurally_equal(graph, r, virtual.shifts_from_report(r, graph))
    assert [p["parameters"] for p in r["populations"] if p["celltype"] == "SpikeSourceArray"] == [{}, {}]
    assert [p["n"] for p in r["projections"]] == [4, 4, 4, 4]
    assert [p["synapse_type"] for p in r["projections"]] == [0, 1, 0, 1]  # the receptor's index in its cell
    # four populations of four neurons: a core each, all on one chip
    assert {k: [c["neurons"] for c in v] for k, v in r["cores"].items()} == {"a": [4], "b": [4], "tde": [4], "out": [4]}
    (chip,) = r["chips_used"]
    assert {tuple(c["chip"]) for v in r["cores"].values() for c in v} == {tuple(map(int, chip.split(",")))}
    assert r["n_app_cores"] == 4 == r["chips"][chip]["app_cores"]
    assert sum(c["app_cores"] for c in r["chips"].values()) == 4
    # sPyNNaker's system cores: its extra monitor on each of the 48 chips (enable_advanced_monitor_support, on by
    # default), so a chip without our cores runs that one core, and the chip with them more
    assert len(r["chips"]) == 48 and r["n_cores_total"] == sum(c["cores"] for c in r["chips"].values()) >= 4 + 48
    assert {c["cores"] for k, c in r["chips"].items() if k != chip} == {1} and r["chips"][chip]["cores"] >= 5
    assert 4 < r["board_app_cores"] <= 48 * 17  # 18 cores a chip, one the monitor
    # one routing entry per population that sends spikes (a, b, tde), on the chip they share
    assert r["routing"][chip]["uncompressed"] == 3 and 1 <= r["routing"][chip]["compressed"] <= 3
    assert all(0 < v["available"] <= 1024 for v in r["routing"].values())
    assert all(0 < c["sdram"] <= c["sdram_available"] for c in r["chips"].values())
    assert r["fits"] is True and r["sdram_recording_steps"] == 1000
    # the two phases, in seconds (rounded to 0.01 s), add up to no more than the call took
    assert set(r["seconds"]) == {"build", "map_and_generate"} and min(r["seconds"].values()) > 0
    assert r["seconds"]["build"] + r["seconds"]["map_and_generate"] <= wall + 0.01
    # an --out that names the .npz is taken as it is; --help says what the worker does
    assert virtual.main([str(tmp_path / "dep"), "--out", str(tmp_path / "again.npz")]) == 0
    assert virtual.load_report(tmp_path / "again.npz")["cores"] == r["cores"]
    assert not (tmp_path / "again.npz.npz").exists()
    with pytest.raises(SystemExit):
        virtual.main(["--help"])
    assert "map a generated deployment on a virtual SpiNN-5 board" in capsys.readouterr().out


# ---- the program's smaller parts ------------------------------------------------------------------------

def test_without_a_board_the_program_says_what_to_configure(monkeypatch):
    monkeypatch.setattr(spinnaker_program, "board_configured", lambda: False)
    graph, events, duration = _negative_source()
    with pytest.raises(GraphError) as e:
        compile(graph, "spinnaker").run(events, duration)
    assert e.value.what == "no SpiNNaker board is configured, so the network cannot execute on target 'spinnaker'"
    assert e.value.fix == (
        "create ~/.spynnaker.cfg with [Machine] machine_name = <board IP> and version = 5 (or spalloc_server = "
        "<URL>); the template is written by 'snn-compile FILE --target spinnaker -o DIR'. Without a board, use "
        "--map (virtual SpiNN-5 mapping) or run --target reference --precision fixed to predict a board run")


def test_a_model_without_a_cell_is_refused_when_compiled_naming_its_population(monkeypatch):
    from backends.spinnaker import translation

    monkeypatch.delitem(translation.CELL_TYPES, "LIF")
    with pytest.raises(GraphError) as e:
        compile(_negative_source()[0], "spinnaker")
    assert e.value.what == "population 'lif': model 'LIF' has no SpiNNaker translation"


def test_the_board_command_is_this_python_running_the_script(tmp_path):
    program = compile(_negative_source()[0], "spinnaker")
    assert program._script_command(tmp_path / "run_x.py", ["--input", "e.npy"]) == [
        sys.executable, str(tmp_path / "run_x.py"), "--input", "e.npy"]


def test_a_failed_board_run_keeps_the_last_15_lines_of_what_it_said(board, monkeypatch):
    said = "import sys; [print('line', k, file=sys.stderr) for k in range(20)]; sys.exit(3)"
    monkeypatch.setattr(spinnaker_program.SpiNNakerProgram, "_script_command",
                        lambda self, script, args: [sys.executable, "-c", said])
    graph, events, duration = _negative_source()
    with pytest.raises(GraphError) as e:
        compile(graph, "spinnaker").run(events, duration)
    assert e.value.what == "the board run failed:\n" + "\n".join(f"line {k}" for k in range(5, 20))


def test_map_maps_the_folder_written_or_a_fresh_one(tmp_path, monkeypatch):
    from backends.spinnaker import virtual

    mapped = []
    monkeypatch.setattr(virtual, "map_deployment", lambda d: mapped.append(d) or {"mapped": str(d)})
    program = compile(_negative_source()[0], "spinnaker")
    assert program.map() == {"mapped": str(mapped[0])}  # nothing written yet: a fresh folder, written first
    assert (mapped[0] / "run_negative.py").is_file() and mapped[0].name.startswith("snn_spinnaker_")
    assert program.write(tmp_path / "dep") == tmp_path / "dep" / "run_negative.py"
    program.map()
    assert mapped[1] == tmp_path / "dep"


def test_a_deployment_that_cannot_be_mapped_says_why(tmp_path):
    from backends.spinnaker.virtual import main, map_deployment

    pytest.importorskip("spynnaker")
    (tmp_path / "run_broken.py").write_text("raise SystemExit('this deployment is broken')\n")
    with pytest.raises(GraphError) as e:
        map_deployment(tmp_path)  # no network.json: the worker stops at once
    assert e.value.what.startswith("sPyNNaker could not map the network on a virtual SpiNN-5 board:\n")
    assert "network.json" in e.value.what and e.value.what.count("\n") <= 15
    assert e.value.fix == ("read the message above; a network too big for one board needs fewer neurons or a larger "
                           "machine (version / width / height in the config)")
    with pytest.raises(SystemExit) as stop:
        main([str(tmp_path)])
    assert stop.value.code == 2  # argparse: --out is required


def test_the_program_names_the_network_file_it_was_compiled_from(tmp_path):
    program = compile(_negative_source()[0], "spinnaker", source_file="studies/negative.yaml")
    script = program.write(tmp_path)
    assert json.loads((tmp_path / "network.json").read_text())["generated_from"] == "studies/negative.yaml"
    assert " from studies/negative.yaml. Populations and projections are\n" in script.read_text()


def test_mapping_works_beside_a_users_own_board_configuration(tmp_path, monkeypatch):
    """A SpiNNaker user has a ~/.spynnaker.cfg naming their board; sPyNNaker refuses to read two, so both the
    mapping (``--map``) and the script's ``--virtual`` must set it aside, and leave it as it was."""
    from test_spinnaker import _tiny_tde_graph

    from backends.spinnaker.virtual import map_deployment

    pytest.importorskip("spynnaker")
    home = tmp_path / "home"
    home.mkdir()
    mine = "[Machine]\nmachine_name = 192.168.240.253\nversion = 5\n"
    (home / ".spynnaker.cfg").write_text(mine)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.delenv("XDG_CONFIG_HOME", raising=False)
    script = write_deployment(_tiny_tde_graph(), tmp_path / "dep")
    assert map_deployment(tmp_path / "dep")["n_app_cores"] == 4
    proc = subprocess.run([sys.executable, str(script), "--virtual"], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "mapped on a virtual SpiNN-5 board (nothing executed)" in proc.stdout
    assert (home / ".spynnaker.cfg").read_text() == mine and sorted(p.name for p in home.iterdir()) == [".spynnaker.cfg"]
