"""SpiNNaker backend: the generated deployment, its structural equivalence with the IR
(read back from sPyNNaker's own objects on a virtual SpiNN-5 board), the mapping
report, the no-board error, and the fixed-point prediction of a board run."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from backends.reference.fixed_point import (ONE, U032, fixed_constants, quantise_weights, ring_buffer_shifts,
                                            stored_weights, weight_scale)
from backends.spinnaker import write_deployment
from backends.spinnaker.generate import projection_labels
from backends.spinnaker.translation import CELL_TYPES
from backends.spinnaker.virtual import format_report, map_deployment, shifts_from_report
from snn_compile import compile
from snn_compile.cli import main as cli
from snn_graph import GraphError

ROOT = Path(__file__).resolve().parents[1]
SPYNNAKER_CLASS = {"SpikeSource": "SpikeSourceArray", "LIF": "IFCurrExpBase", "TDE": "IFCurrExpSEMDBase",
                   "DeltaLIF": "IFCurrDelta", "AlphaLIF": "IFCurrAlpha", "CondLIF": "IFCondExpBase",
                   "Izhikevich": "IzkCurrExpBase"}
#: What sPyNNaker calls each IR receptor, written from its synapse types (SynapseTypeExponential, and the
#: delta, alpha and conductance ones: excitatory, inhibitory; SynapseTypeSEMD: excitatory, excitatory2,
#: inhibitory), not from our table.
_TWO = {"excitatory": "excitatory", "inhibitory": "inhibitory"}
SPYNNAKER_RECEPTORS = {"LIF": _TWO, "DeltaLIF": _TWO, "AlphaLIF": _TWO, "CondLIF": _TWO, "Izhikevich": _TWO,
                       "TDE": {"facilitation": "excitatory", "trigger": "excitatory2", "inhibitory": "inhibitory"}}
SPYNNAKER_TARGETS = {kind: list(r.values()) for kind, r in SPYNNAKER_RECEPTORS.items()}
#: the state variables sPyNNaker starts from, by the IR's names for their initial values
SPYNNAKER_STATE = {"v_init": "v", "u_init": "u"}


def pynn_weight_per_ir(model, dt: float) -> float:
    """The PyNN weight that does on the board what an IR weight of 1 does, from sPyNNaker's C: currents (nA)
    and conductances (uS) are the IR's units; a delta weight W (input_type_delta.h) is the current W / dt
    for one step, which lif_neuron_closed_form moves by (1 - exp(-dt / tau_m)) * (tau_m / cm) * W / dt,
    and an IR DeltaLIF weight is the mV moved."""
    if model.kind != "DeltaLIF":
        return 1.0
    return dt / ((1.0 - np.exp(-dt / model.tau_m)) * (model.tau_m / model.cm))


def _no_board_env(tmp_path):
    home = tmp_path / "home"
    home.mkdir(exist_ok=True)
    return dict(os.environ, HOME=str(home), XDG_CONFIG_HOME=str(home / ".config"))


@pytest.fixture(scope="module")
def pinball_map(tmp_path_factory, pinball_graph):
    out = tmp_path_factory.mktemp("pinball_deployment")
    write_deployment(pinball_graph, out, "pinball_model/pinball.yaml")
    return out, map_deployment(out)


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    from test_equivalence_small import small_graph

    g = small_graph()
    out = tmp_path_factory.mktemp("small_deployment")
    write_deployment(g, out)
    return g, map_deployment(out)


def assert_structurally_equal(graph, report, shifts):
    """Every population and projection that sPyNNaker built equals the IR's expansion."""
    pops = {p["label"]: p for p in report["populations"]}
    assert set(pops) == set(graph.populations)
    for name, pop in graph.populations.items():
        back = pops[name]
        assert back["size"] == pop.size, name
        assert back["celltype"] == SPYNNAKER_CLASS[pop.model.kind], name
        if pop.is_source:
            continue
        # independent of our translation table: sPyNNaker's own parameter names (read back from the
        # population) are PyNN's standard names, which the IR uses too, in the same units
        ir = pop.model.to_dict()
        names = set(ir) - set(SPYNNAKER_STATE)
        assert names <= set(back["parameters"]), (name, names - set(back["parameters"]))
        for k in names:
            assert back["parameters"][k] == [float(ir[k])], (name, k)  # homogeneous, and the very value
        v0 = ir.get("v_rest") if ir.get("v_init") is None else ir["v_init"]
        for k, state in SPYNNAKER_STATE.items():
            if k in ir:
                assert back["initial_values"][state] == [v0 if state == "v" else ir[k]], (name, state)
        assert back["synapse_targets"] == SPYNNAKER_TARGETS[pop.model.kind]
    projs = {p["label"]: p for p in report["projections"]}
    labels = projection_labels(graph)
    assert set(projs) == set(labels) and len(labels) == len(graph.projections)
    for proj, label in zip(graph.projections, labels):
        back = projs[label]
        post = graph.populations[proj.post]
        assert (back["pre"], back["post"]) == (proj.pre, proj.post)
        assert back["receptor"] == SPYNNAKER_RECEPTORS[post.model.kind][proj.receptor]
        assert back["dynamics"] == "SynapseDynamicsStatic"
        syn = graph.expand(proj)
        rows = back["connections"]
        assert len(rows) == len(syn), label
        got = rows[np.lexsort((rows[:, 3], rows[:, 1], rows[:, 0]))]
        order = np.lexsort((syn.delay, syn.post, syn.pre))
        np.testing.assert_array_equal(got[:, 0], syn.pre[order])
        np.testing.assert_array_equal(got[:, 1], syn.post[order])
        np.testing.assert_array_equal(got[:, 3], syn.delay[order] * graph.dt)
        # weights: exactly the 16-bit words we predict, within half a word of the IR weight in PyNN's units
        shift, g = shifts[proj.post][proj.receptor], pops[proj.post]["global_weight_scale"]
        assert g == (1024.0 if post.model.kind == "CondLIF" else 1.0), label  # input_type_conductance.py
        pynn = syn.weight[order] * pynn_weight_per_ir(post.model, graph.dt)
        np.testing.assert_array_equal(got[:, 2], stored_weights(pynn * g, shift) / g, err_msg=label)
        assert np.all(np.abs(got[:, 2] - pynn) <= 0.5 / (weight_scale(shift) * g) + 1e-12)


def _tiny_tde_graph():
    from snn_graph import LIF, TDE, Graph, OneToOne, Population, Projection, SpikeSource

    tde = TDE(cm=0.25, tau_m=10.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-85.0, v_thresh=-50.0, tau_syn_E=20.0,
              tau_syn_E2=7.0, tau_syn_I=15.0, scaling_factor=100.0)
    lif = LIF(cm=0.25, tau_m=10.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-70.0, v_thresh=-50.0, tau_syn_E=5.0,
              tau_syn_I=9.0, v_init=-62.0)
    pops = {"a": Population("a", (4,), SpikeSource()), "b": Population("b", (4,), SpikeSource()),
            "tde": Population("tde", (4,), tde), "out": Population("out", (4,), lif)}
    projs = [Projection("a", "tde", OneToOne(), "facilitation", 0.2, 2.0),
             Projection("b", "tde", OneToOne(), "trigger", 0.3, 1.0),
             Projection("tde", "out", OneToOne(), "excitatory", 0.5, 1.0),
             Projection("a", "out", OneToOne(), "inhibitory", 0.1, 1.0)]
    return Graph(pops, projs, 1.0, "tiny")


@pytest.mark.parametrize("mutation", ["tau_syn_E2 factor 2", "facilitation <-> trigger", "v_init -> no state",
                                      "tau_syn_I as tau_syn_E"])
def test_an_altered_translation_table_fails_the_structural_check(tmp_path, monkeypatch, mutation):
    """The structural check does not read our translation table: altering any entry of it is caught."""
    from backends.spinnaker.translation import Param

    tde, lif = CELL_TYPES["TDE"], CELL_TYPES["LIF"]
    if mutation == "tau_syn_E2 factor 2":
        monkeypatch.setitem(tde.params, "tau_syn_E2", Param("tau_syn_E2", 2.0, "ms"))
    elif mutation == "facilitation <-> trigger":
        monkeypatch.setitem(tde.receptors, "facilitation", "excitatory2")
        monkeypatch.setitem(tde.receptors, "trigger", "excitatory")
    elif mutation == "v_init -> no state":
        monkeypatch.delitem(lif.initial, "v_init")
    else:
        monkeypatch.setitem(lif.params, "tau_syn_I", Param("tau_syn_E", 1.0, "ms"))
    g = _tiny_tde_graph()
    write_deployment(g, tmp_path / "dep")
    report = map_deployment(tmp_path / "dep")
    with pytest.raises(AssertionError):
        assert_structurally_equal(g, report, shifts_from_report(report, g))


def test_the_unaltered_table_passes_the_same_check(tmp_path):
    g = _tiny_tde_graph()
    write_deployment(g, tmp_path / "dep")
    report = map_deployment(tmp_path / "dep")
    assert_structurally_equal(g, report, shifts_from_report(report, g))


def _every_model_graph():
    """One population of each model the table translates (parameters away from every default), each fed by
    an excitatory and an inhibitory projection of its own weights."""
    from snn_graph import (LIF, AllToAll, AlphaLIF, CondLIF, DeltaLIF, Graph, Izhikevich, OneToOne,
                           Population, Projection, SpikeSource)

    base = dict(cm=0.3, tau_m=12.0, tau_refrac=2.0, v_rest=-61.0, v_reset=-71.0, v_thresh=-52.0, i_offset=0.05)
    models = {"delta": DeltaLIF(**base, v_init=-63.0),
              "alpha": AlphaLIF(**base, tau_syn_E=1.5, tau_syn_I=2.5),
              "cond": CondLIF(**base, tau_syn_E=4.0, tau_syn_I=6.0, e_rev_E=-5.0, e_rev_I=-75.0),
              "izk": Izhikevich(a=0.03, b=0.25, c=-60.0, d=6.0, i_offset=0.1, tau_syn_E=3.0, tau_syn_I=4.0,
                                v_init=-66.0, u_init=-13.0),
              "lif": LIF(**base, tau_syn_E=3.0, tau_syn_I=5.0)}
    pops = {"src": Population("src", (6,), SpikeSource())}
    projs = []
    for k, (name, m) in enumerate(models.items()):
        pops[name] = Population(name, (6,), m)
        projs.append(Projection("src", name, OneToOne(), "excitatory", 0.4 + 0.1 * k, 1.0))
        projs.append(Projection("src", name, AllToAll(), "inhibitory", 0.15 + 0.05 * k, 2.0))
    return Graph(pops, projs, 1.0, "models")


def test_every_model_is_structurally_the_ir_on_the_board_with_its_weights_in_pynn_units(tmp_path):
    """DeltaLIF, AlphaLIF, CondLIF, Izhikevich and LIF as sPyNNaker builds them: its cell classes, parameters,
    state, receptors, and the weights its synaptic words hold against what the board's C makes of them."""
    g = _every_model_graph()
    write_deployment(g, tmp_path / "dep")
    report = map_deployment(tmp_path / "dep")
    assert_structurally_equal(g, report, shifts_from_report(report, g))
    delta = {p["label"]: p for p in report["projections"]}[projection_labels(g)[0]]
    assert np.all(delta["connections"][:, 2] < 0.2)  # 0.4 mV on a 12 ms / 0.3 nF neuron: 0.125 nA ms


def test_translation_table_names_real_pynn_cells_and_receptors():
    import pyNN.spiNNaker as sim

    for kind, ct in CELL_TYPES.items():
        cls = sim
        for part in ct.pynn.split("."):
            cls = getattr(cls, part)
        defaults = cls.default_parameters if hasattr(cls, "default_parameters") else {}
        for p in ct.params.values():
            assert p.pynn in defaults or p.pynn in cls().get_parameter_names(), (kind, p.pynn)
    assert CELL_TYPES["TDE"].receptors == {"facilitation": "excitatory", "trigger": "excitatory2",
                                          "inhibitory": "inhibitory"}


def test_pinball_deployment_is_structurally_the_ir(pinball_map, pinball_graph):
    _, report = pinball_map
    ours = ring_buffer_shifts(pinball_graph)
    # sPyNNaker's own ring-buffer shifts equal our port of its rule (every delay here is constant per projection)
    assert shifts_from_report(report, pinball_graph) == ours
    assert_structurally_equal(pinball_graph, report, ours)


def test_small_graph_with_every_connector_is_structurally_the_ir(small_map):
    g, report = small_map
    theirs = shifts_from_report(report, g)
    ours = ring_buffer_shifts(g)
    for pop, per in ours.items():
        constant = all(len(np.unique(g.expand(p).delay)) == 1 for p in g.projections if p.post == pop)
        for r, s in per.items():
            # varying delays: sPyNNaker's statistical bound can only be below our worst case
            assert s == theirs[pop][r] if constant else s >= theirs[pop][r], (pop, r)
    assert_structurally_equal(g, report, theirs)


def test_pinball_mapping_report_fits_one_spinn5_board(pinball_map, pinball_graph):
    out, report = pinball_map
    text = format_report(report)
    print("\n" + text)
    from snn_graph.cache import cache_dir

    kept = cache_dir("reports")  # the session's temporary result cache (tests/conftest.py), for a reader to look at
    kept.mkdir(parents=True, exist_ok=True)
    (kept / "pinball_mapping_report.txt").write_text(text + "\n")
    assert report["fits"] and "fits one board: yes" in text
    assert report["board_chips"] == 48 and 0 < len(report["chips_used"]) <= 48
    for name, pop in pinball_graph.populations.items():  # every neuron placed exactly once
        assert sum(c["neurons"] for c in report["cores"][name]) == pop.size, name
    assert report["n_app_cores"] == sum(len(v) for v in report["cores"].values()) <= report["board_app_cores"]
    for chip, r in report["routing"].items():
        assert r["compressed"] <= r["uncompressed"] and r["compressed"] <= r["available"], chip
    assert all(c["sdram"] <= c["sdram_available"] for c in report["chips"].values())


def test_generated_script_is_readable_and_needs_only_pynn(pinball_map, pinball_graph, tmp_path):
    out, _ = pinball_map
    script = out / "run_pinball.py"
    text = script.read_text()
    assert "import pyNN.spiNNaker as sim" in text and "snn_graph" not in text and "snn_compile" not in text
    for name in pinball_graph.populations:
        assert f"label={name!r}" in text
    for proj in pinball_graph.projections:
        assert f"label={proj.label!r}" in text
    assert "sim.extra_models.IF_curr_exp_sEMD(" in text and "receptor_type='excitatory2'" in text
    for f in ("README.md", "network.json", "spynnaker.cfg.template"):
        assert (out / f).is_file()
    assert len(list((out / "connections").glob("*.npz"))) == len(pinball_graph.projections)
    # without a board the script says what to configure, and no traceback
    proc = subprocess.run([sys.executable, str(script), "--duration", "10"], capture_output=True, text=True,
                          env=_no_board_env(tmp_path), cwd=tmp_path)
    assert proc.returncode != 0 and "no SpiNNaker board configured" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_script_turns_events_into_spike_source_arrays_like_the_ir(pinball_map, pinball_graph):
    out, _ = pinball_map
    spec = importlib.util.spec_from_file_location("deploy", out / "run_pinball.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    from events.synthetic import noise_events
    from snn_graph.program import source_spikes

    ev = noise_events(20.0, 50.0, seed=1)
    times = mod.spike_times_from_events({f: ev[f] for f in "xytp"}, "input", 50.0)
    steps, idx = source_spikes(ev, pinball_graph.populations["input"], 1.0)
    got = sorted((int(round(t)), n) for n, ts in enumerate(times) for t in ts)
    assert got == sorted(zip(steps.tolist(), idx.tolist())) and len(got) > 100
    # live bridge datagrams round-trip
    ids = np.array([0, 5, 16383], np.uint16)
    index, t, back = mod.unpack_spikes(mod.pack_spikes(2, ids, 1234), with_time=True)
    assert (index, t) == (2, 1234) and back.tolist() == ids.tolist()


def test_executing_without_a_board_fails_clearly(pinball_graph, tmp_path, monkeypatch, capsys):
    env = _no_board_env(tmp_path)
    monkeypatch.setenv("HOME", env["HOME"])
    monkeypatch.setenv("XDG_CONFIG_HOME", env["XDG_CONFIG_HOME"])
    monkeypatch.chdir(tmp_path)
    with pytest.raises(GraphError, match="no SpiNNaker board is configured") as e:
        compile(pinball_graph, "spinnaker").run(None, 10.0)
    assert "machine_name" in str(e.value)
    assert cli([str(ROOT / "pinball_model/pinball.yaml"), "--target", "spinnaker", "--duration", "10"]) == 2
    assert "no SpiNNaker board" in capsys.readouterr().err


def test_cli_writes_a_deployment(tmp_path):
    assert cli([str(ROOT / "pinball_model/pinball.yaml"), "--target", "spinnaker", "-o", str(tmp_path / "d")]) == 0
    assert (tmp_path / "d" / "run_pinball.py").is_file()


# ---- fixed point ---------------------------------------------------------------------------------

def test_fixed_constants_are_the_boards_integers(pinball_graph):
    """Hand-checkable parts (the exponentials are checked against the board's C in test_board_oracle.py)."""
    c = fixed_constants(pinball_graph.populations["ds_0"], 1.0)
    ts_over_tau = (ONE << 15) // (20 * ONE)  # kdivk(1.0, 20.0) = 1638 / 2^15
    assert ts_over_tau == 1638
    # init = kdivk(tau, ts) * (1.0ulr - decay) >> 15, with 1.0ulr = 2^32 - 1
    assert c.init["trigger"] == (20 * ONE * (U032 - 1 - c.decay["trigger"])) >> 15
    assert (c.R, c.T_refract, c.scaling_factor) == (40 * ONE, 1, 100 * ONE)
    # close to, not equal to, float64: the exponent -1/20 is quantised to -1638 / 2^15, and the board's
    # exponential is a truncated series, not the correctly rounded value
    assert 1e-5 < abs(c.decay["trigger"] / U032 - np.exp(-1 / 20)) < 2e-5
    assert abs(c.decay["trigger"] - np.exp(-1638 / ONE) * U032) < 2e4


def test_fixed_point_weights_are_16_bit_words_with_the_ring_buffer_shift():
    w = np.array([0.05, 0.2, 1.0])
    assert quantise_weights(w, 8).tolist() == [6, 26, 128]  # scale 2^(15-8) = 128: 0.05 -> 6/128
    assert stored_weights(w, 0).tolist() == [1638 / ONE, 6554 / ONE, 1.0]


def test_fixed_point_current_decays_to_exactly_zero_by_truncation(sources_to_tde):
    """The float modes flush below 2^-15 (at tau * ln(I0 / 2^-15) = 175 steps for one 0.2 nA
    trigger spike, tau 20 ms); the board's truncating decay gets to zero by itself, and
    sooner: below about 1 / (1 - decay) = 20.5 units every step loses at least one unit, so
    the tail is linear. Predicted zero: tau * ln(I0_bits * (1 - decay)) + 1 / (1 - decay)."""
    from snn_graph import make_events

    g = sources_to_tde(weight=0.2, tau_trig=20.0)
    trace = {}
    for precision in ("float64", "fixed"):
        p = compile(g, "reference", precision=precision)
        p.reset()
        values = []
        for k in range(400):
            ev = make_events([0], [0], [0], [1]) if k == 0 else make_events([], [], [], [])
            p.step({"trig": ev}, 1.0)
            cur = p.neurons["tde"].I["trigger"]
            values.append(float(cur[0]) / (ONE if precision == "fixed" else 1.0))
        trace[precision] = np.array(values)
    f, x = trace["float64"], trace["fixed"]
    assert f[1] > 0.18 and x[1] > 0.18  # the spike arrived (delay 1; shown after that step's decay)
    zero_f, zero_x = int(np.argmax(f[1:] == 0)) + 1, int(np.argmax(x[1:] == 0)) + 1
    assert x[zero_x:].max() == 0 and f[zero_f:].max() == 0  # stays exactly zero
    decay = np.exp(-1 / 20)
    assert abs(zero_f - 1 - 20 * np.log(x[1] / decay * ONE)) <= 2
    predicted = 1 + 20 * np.log(x[1] / decay * ONE * (1 - decay)) + 1 / (1 - decay)
    assert zero_x < zero_f and abs(zero_x - predicted) <= 12, (zero_f, zero_x, predicted)
    assert np.all(x <= f + 2.0 ** -15)  # truncation only ever lowers the current


DS_WINDOW_MS = 16.7  # the paper's accumulation window


def _window_winners(rec, n_steps):
    from pinball_model import DS_POPULATIONS

    edges = np.round(np.arange(0, n_steps + DS_WINDOW_MS, DS_WINDOW_MS)).astype(int)
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        w = rec.window(a, b)
        counts = np.array([len(w.times(p)) for p in DS_POPULATIONS])
        top = np.sort(counts)[::-1]
        out.append((int(np.argmax(counts)) if top[0] > 0 else None, int(top[0] - top[1])))
    return out


def test_fixed_point_decodes_the_same_direction_per_window(pinball_graph):
    """8 directions x 200/500/1000 px/s, fixed point against float64, per 16.7 ms window.

    Bound: fixed point moves a DS population's count over a crossing by at most ~1.5 %
    (16-bit weights, U0.32 decays), i.e. by a spike or two in a window. So every window
    whose float64 winner leads the runner-up by >= 3 spikes must decode the same
    direction, and at least 95 % of all windows with DS activity (the rest are one-spike
    ties as the ball enters or leaves; measured: 703 / 707 agree)."""
    from pinball_model import DIRECTIONS
    from pinball_model.decode import winning_direction
    from events.synthetic import moving_disc

    ref = compile(pinball_graph, "reference")
    fix = compile(pinball_graph, "reference", precision="fixed")
    active = agree = 0
    for speed in (200, 500, 1000):
        for angle in DIRECTIONS:
            ev, d = moving_disc(angle, speed)
            a, b = ref.run(ev, d), fix.run(ev, d)
            assert winning_direction(b) == winning_direction(a) == angle
            for (wa, lead), (wb, _) in zip(_window_winners(a, a.n_steps), _window_winners(b, b.n_steps)):
                if wa is None and wb is None:
                    continue
                active += 1
                agree += wa == wb
                if lead >= 3:
                    assert wa == wb, (speed, angle)
    assert agree >= 0.95 * active, (agree, active)


def test_a_model_without_translation_is_a_clear_error():
    from backends.spinnaker.translation import CELL_TYPES, cell_type

    with pytest.raises(GraphError) as e:
        cell_type("HH_cond_exp")
    assert "model 'HH_cond_exp' has no SpiNNaker translation" in e.value.what
    assert e.value.fix == f"add it to backends/spinnaker/translation.py (known: {', '.join(CELL_TYPES)})"
