"""The PyNN front end (pynn_io, snn_compile.pynn, snn-compile STUDY.py).

Expectations come from outside the front end: a hand calculation of sPyNNaker's discretisation,
graphs written by hand, pyNN.nest (the same connectors' lists, the neo layout it gives), the
SpiNNaker deployment of a known graph read back, and PyNN's own error classes.
"""

import math
import textwrap

import numpy as np
import pytest
from pyNN.core import IndexBasedExpression

from nest_peer import on_nest

import pynn_io
import snn_compile.pynn as sim
from backends import compile
from backends.conformance import CASES
from pinball_model import PINBALL_YAML
from pynn_io import Refused
from snn_compile.cli import main
from snn_compile.pynn_command import _answered_imports
from snn_graph import GraphError, Recording, load, loads


def _one_spike_script(target="reference", **options):
    sim.setup(timestep=1.0, target=target, **options)
    src = sim.Population(1, sim.SpikeSourceArray(spike_times=[[3.0, 4.0]]), label="src")
    cells = sim.Population(2, sim.IF_curr_exp(tau_m=10.0, cm=0.5, v_rest=-60.0, v_reset=-70.0, v_thresh=-59.0,
                                              tau_syn_E=4.0, tau_refrac=2.0), initial_values={"v": -61.0},
                           label="cells")
    sim.Projection(src, cells, sim.FromListConnector([(0, 0, 0.3, 1.0), (0, 1, 0.05, 2.0)]), sim.StaticSynapse())
    cells.record(["spikes", "v"])
    return cells


def _hand_lif(weights_at: dict, n_steps: int, dt=1.0, tau_m=10.0, cm=0.5, v_rest=-60.0, v_reset=-70.0,
              v_thresh=-59.0, tau_syn=4.0, t_ref=2, v0=-61.0):
    """sPyNNaker's IF_curr_exp step written out: I += w * init at arrival; the closed form; then I decays."""
    decay, init = math.exp(-dt / tau_syn), (tau_syn / dt) * (1 - math.exp(-dt / tau_syn))
    exp_tc, R = math.exp(-dt / tau_m), tau_m / cm
    v, i_syn, refract, vs, spikes = v0, 0.0, 0, [v0], []
    for step in range(n_steps):
        i_syn += weights_at.get(step, 0.0) * init
        if refract <= 0:
            alpha = i_syn * R + v_rest
            v = alpha - exp_tc * (alpha - v)
        else:
            refract -= 1
        if v >= v_thresh:
            spikes.append(step * dt)
            v, refract = v_reset, t_ref
        vs.append(v)
        i_syn *= decay
    return np.array(vs), spikes


def test_membrane_and_spikes_follow_the_hand_calculation():
    cells = _one_spike_script()
    sim.run(20.0)
    seg = cells.get_data().segments[0]
    v = np.asarray(seg.analogsignals[0].magnitude)
    # source spikes at 3 and 4 ms; delays 1 and 2 steps -> arrivals at steps 4, 5 (cell 0) and 5, 6 (cell 1)
    for k, (w, d) in enumerate(((0.3, 1), (0.05, 2))):
        want_v, want_spikes = _hand_lif({3 + d: w, 4 + d: w}, 20)
        np.testing.assert_allclose(v[:, k], want_v, rtol=0, atol=1e-12)
        assert list(seg.spiketrains[k].magnitude) == want_spikes
    assert len(seg.spiketrains[0]) == 1 and len(seg.spiketrains[1]) == 0  # the case means something
    assert str(seg.analogsignals[0].units.dimensionality) == "mV" and seg.analogsignals[0].shape == (21, 2)


def test_runs_continue_and_reset_starts_an_identical_segment():
    cells = _one_spike_script()
    sim.run(7.0)
    sim.run(13.0)
    assert sim.get_current_time() == 20.0
    sim.reset()
    sim.run(20.0)
    block = cells.get_data()
    assert len(block.segments) == 2
    a, b = (np.asarray(s.analogsignals[0].magnitude) for s in block.segments)
    want_v, _ = _hand_lif({4: 0.3, 5: 0.3}, 20)
    np.testing.assert_allclose(a[:, 0], want_v, atol=1e-12)
    np.testing.assert_array_equal(a, b)


def test_the_front_end_builds_the_graph_written_by_hand():
    """A TDE and a delta cell through sPyNNaker's names give the spikes of the same network written in YAML."""
    sim.setup(timestep=0.5)
    fac = sim.Population(1, sim.SpikeSourceArray(spike_times=[2.0, 30.0]), label="fac")
    trig = sim.Population(1, sim.SpikeSourceArray(spike_times=[6.0, 31.0]), label="trig")
    tde = sim.Population(1, sim.extra_models.IF_curr_exp_sEMD(tau_syn_E=20.0, tau_syn_E2=4.0, scaling_factor=2.0,
                                                               v_thresh=-64.0), label="tde")
    delta = sim.Population(1, sim.IF_curr_delta(tau_m=8.0, v_thresh=-63.0), label="delta")
    sim.Projection(fac, tde, sim.OneToOneConnector(), sim.StaticSynapse(weight=1.0, delay=1.0),
                   receptor_type="excitatory")
    sim.Projection(trig, tde, sim.OneToOneConnector(), sim.StaticSynapse(weight=1.0, delay=1.0),
                   receptor_type="excitatory2")
    # sPyNNaker's IF_curr_delta weight adds weight/dt nA to the closed form: 1.0 here moves v by 1 / (init dt)
    sim.Projection(tde, delta, sim.OneToOneConnector(), sim.StaticSynapse(weight=1.0, delay=1.5))
    tde.record("spikes")
    delta.record("spikes")
    sim.run(60.0)
    got = {p.label: [list(t.magnitude) for t in p.get_data().segments[0].spiketrains] for p in (tde, delta)}
    init = 1.0 / ((1 - math.exp(-0.5 / 8.0)) * 8.0)
    graph = loads(textwrap.dedent(f"""
        dt: 0.5
        populations:
          fac: {{shape: [1], model: SpikeSource}}
          trig: {{shape: [1], model: SpikeSource}}
          tde: {{shape: [1], model: TDE, params: {{tau_syn_E: 20.0, tau_syn_E2: 4.0, scaling_factor: 2.0,
                 v_thresh: -64.0, v_init: -65.0}}}}
          delta: {{shape: [1], model: DeltaLIF, params: {{tau_m: 8.0, v_thresh: -63.0, v_init: -65.0}}}}
        projections:
          - {{pre: fac, post: tde, connector: {{type: OneToOne}}, receptor: facilitation, weight: 1.0, delay: 1.0}}
          - {{pre: trig, post: tde, connector: {{type: OneToOne}}, receptor: trigger, weight: 1.0, delay: 1.0}}
          - {{pre: tde, post: delta, connector: {{type: OneToOne}}, weight: {1.0 / (init * 0.5)!r}, delay: 1.5}}
        """))
    from snn_graph import make_events

    ev = {"fac": make_events([0, 0], [0, 0], [2000, 30000], [1, 1]),
          "trig": make_events([0, 0], [0, 0], [6000, 31000], [1, 1])}
    rec = compile(graph, "reference").run(ev, 60.0)
    want = {p: [list(rec.spikes[p][0] * 0.5)] for p in ("tde", "delta")}
    assert got == want and len(want["tde"][0]) >= 2 and len(want["delta"][0]) >= 1


class _EveryThird(IndexBasedExpression):
    def __call__(self, i, j):
        return ((i + j) % 3 == 0).astype(float)


def _connector_lists(module, table, **setup):
    from pyNN.random import NumpyRNG, RandomDistribution

    module.setup(timestep=0.1, **setup)
    a = module.Population(30, module.IF_curr_exp(), label="a")
    b = module.Population(20, module.IF_curr_exp(), label="b")
    rng = NumpyRNG(seed=7)
    conns = [module.FixedProbabilityConnector(0.2, rng=rng), module.FixedNumberPreConnector(4, rng=rng),
             module.FixedNumberPostConnector(3, rng=rng), module.FixedTotalNumberConnector(50, rng=rng),
             module.DistanceDependentProbabilityConnector("exp(-d/5)", rng=rng), module.AllToAllConnector(),
             module.ArrayConnector(np.arange(600).reshape(30, 20) % 7 == 0),
             module.IndexBasedProbabilityConnector(_EveryThird(), rng=rng), module.FromFileConnector(str(table))]
    out = []
    for c in conns:
        w = RandomDistribution("uniform", (0.1, 0.5), rng=rng)
        prj = module.Projection(a, b, c, module.StaticSynapse(weight=w, delay=0.5))
        out.append(sorted(map(tuple, np.round(np.array(prj.get(["weight", "delay"], format="list")), 12))))
    out.append(len(module.Projection(a[5:15], b[::2], module.OneToOneConnector(), module.StaticSynapse(weight=1.0))))
    return out


def test_connectors_give_the_connections_pyNN_nest_gives(tmp_path):
    table = tmp_path / "conns.txt"
    np.savetxt(table, [[0, 1, 0.5, 0.5], [3, 2, 0.25, 1.0], [29, 19, 1.5, 0.5]], header='columns = ["i", "j", "weight", "delay"]')
    ours = _connector_lists(sim, table)
    theirs = on_nest(__file__, "_connector_lists", table)
    assert all(len(x) > 0 for x in ours[:-1]) and ours[-1] == 10
    assert ours == theirs


def _neo_layout(module, **setup):
    module.setup(timestep=1.0, **setup)
    src = module.Population(2, module.SpikeSourceArray(spike_times=[[2.0, 5.0], [7.0]]), label="src")
    cells = module.Population(3, module.IF_curr_exp(tau_m=10.0), label="cells")
    module.Projection(src, cells, module.AllToAllConnector(), module.StaticSynapse(weight=5.0, delay=1.0))
    cells.record(["spikes", "v"])
    module.run(20.0)
    seg = cells.get_data().segments[0]
    st, sig = seg.spiketrains[0], seg.analogsignals[0]
    out = {"trains": len(seg.spiketrains), "train_keys": sorted(st.annotations), "t_stop": float(st.t_stop),
           "t_units": str(st.units.dimensionality), "sig_shape": sig.shape, "sig_units": str(sig.units.dimensionality),
           "sig_name": sig.name, "sig_keys": sorted(sig.annotations), "period": float(sig.sampling_period),
           "array_keys": sorted(sig.array_annotations)}
    module.end()
    return out


def test_neo_output_has_pyNN_nests_layout():
    assert _neo_layout(sim) == on_nest(__file__, "_neo_layout", spike_precision="on_grid")


def test_same_spikes_on_every_exact_target_with_poisson_sources():
    counts = {}
    for target in ("reference", "torch", "brian2"):
        sim.setup(timestep=1.0, target=target, seed=3)
        stim = sim.Population(8, sim.SpikeSourcePoisson(rate=80.0), label="stim")
        cells = sim.Population(5, sim.IF_curr_exp(), label="cells")
        sim.Projection(stim, cells, sim.AllToAllConnector(), sim.StaticSynapse(weight=0.8))
        cells.record("spikes")
        stim.record("spikes")
        sim.run(200.0)
        counts[target] = [[list(t.magnitude) for t in p.get_data().segments[0].spiketrains] for p in (stim, cells)]
    n_stim = sum(map(len, counts["reference"][0]))
    assert 8 * 200 * 0.08 * 0.7 < n_stim < 8 * 200 * 0.08 * 1.3  # 80 Hz for 200 ms
    assert sum(map(len, counts["reference"][1])) > 0
    assert counts["reference"] == counts["torch"] == counts["brian2"]


def test_refusals_name_the_feature_and_the_line():
    sim.setup()
    with pytest.raises(Refused, match="IF_cond_alpha is not supported") as e:
        sim.IF_cond_alpha()
    assert e.value.where.file == __file__
    with pytest.raises(Refused, match="TsodyksMarkramSynapse"):
        sim.TsodyksMarkramSynapse()
    with pytest.raises(Refused, match="recording 'u'"):
        sim.Population(2, sim.Izhikevich()).record("u")
    cells = sim.Population(4, sim.IF_curr_exp(), label="cells")
    cells.set(tau_m=np.array([10.0, 20.0, 10.0, 10.0]))
    cells.record("spikes")
    with pytest.raises(Refused, match="tau_m varies across its neurons"):
        sim.run(1.0)


def test_changes_after_run_are_refused_and_allowed_after_reset():
    cells = _one_spike_script()
    sim.run(10.0)
    with pytest.raises(GraphError, match="after run"):
        cells.set(tau_m=5.0)
    sim.reset()
    cells.set(i_offset=5.0)  # at t = 0 the network compiles again: the cells now fire on their own
    sim.run(5.0)
    assert len(cells.get_data().segments[-1].spiketrains[0]) > 0


def _script(tmp_path, body: str, name="study.py"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


@pytest.mark.parametrize("line, body, message", [
    (4, """\
        import pyNN.spiNNaker as sim
        sim.setup(timestep=1.0)
        a = sim.Population(3, sim.SpikeSourceArray(spike_times=[1.0]))
        b = sim.Population(3, sim.IF_curr_exp(tau_x=3.0))
        """, "NonExistentParameterError"),
    (5, """\
        import pyNN.spiNNaker as sim
        sim.setup(timestep=1.0)
        a = sim.Population(3, sim.SpikeSourceArray(spike_times=[1.0]))
        b = sim.Population(3, sim.IF_curr_exp())
        sim.Projection(a, b, sim.OneToOneConnector(), receptor_type="excitatory2")
        """, "receptor 'excitatory2' does not exist"),
    (3, """\
        import pyNN.nest as sim
        sim.setup(timestep=0.1)
        b = sim.Population(3, sim.HH_cond_exp())
        """, "HH_cond_exp is not supported"),
    (3, """\
        import spynnaker.pyNN as sim
        sim.setup(timestep=1.0)
        b = sim.Population(50, sim.IF_curr_exp())
        sim.run(1.0)
        """, "more than the limit"),
    (4, """\
        import pyNN.spiNNaker as sim
        sim.setup(timestep=1.0)
        b = sim.Population(3, sim.IF_curr_exp())
        raise RuntimeError("the study's own bug")
        """, "RuntimeError: the study's own bug"),
])
def test_bad_scripts_exit_2_at_their_line_and_write_nothing(tmp_path, capsys, monkeypatch, line, body, message):
    monkeypatch.setenv("SNN_COMPILE_MAX_NEURONS", "20")  # --max-neurons sets it; put back after the test
    script = _script(tmp_path, body)
    out = tmp_path / "net.yaml"
    assert main([str(script), "--dump", str(out), "--max-neurons", "20"]) == 2
    err = capsys.readouterr().err
    assert f"{script}:{line}:" in err and message in err and "Traceback" not in err
    assert not out.exists()


def test_a_script_runs_unchanged_and_its_network_is_dumped_and_checked(tmp_path, capsys):
    script = _script(tmp_path, """\
        import sys
        import pyNN.spiNNaker as sim
        from pyNN.random import NumpyRNG
        sim.setup(timestep=1.0)
        rng = NumpyRNG(seed=1)
        stim = sim.Population(10, sim.SpikeSourcePoisson(rate=100.0), label="stim")
        cells = sim.Population(6, sim.IF_curr_exp(), label="cells")
        sim.Projection(stim, cells, sim.FixedProbabilityConnector(0.5, rng=rng), sim.StaticSynapse(weight=1.5))
        cells.record("spikes")
        sim.run(float(sys.argv[1]))
        open(sys.argv[2], "w").write(str(sum(map(len, cells.get_data().segments[0].spiketrains))))
        sim.end()
        """)
    out, count = tmp_path / "net.yaml", tmp_path / "count.txt"
    assert main([str(script), "--target", "torch", "--dump", str(out), "--check", "reference,torch,brian2",
                 "--", "100", str(count)]) == 0
    text = capsys.readouterr().out
    assert "pyNN.spiNNaker answered by snn-compile) on torch" in text and "spike-identical" in text
    graph = load(out)
    assert [p.size for p in graph.populations.values()] == [10, 6] and int(count.read_text()) > 0


def _deployment_spikes(graph, events, duration, out_dir):
    """The SpiNNaker deployment of ``graph`` built by the front end (its own build() and spike_times), run."""
    import runpy

    compile(graph, "spinnaker").write(out_dir)
    script = next(out_dir.glob("run_*.py"))
    with _answered_imports(sim):
        mod = runpy.run_path(str(script), run_name="deployment")
        streams = events if isinstance(events, dict) else {name: events for name in mod["SOURCES"]}
        cols = {n: {f: e[f] for f in "xytp"} for n, e in streams.items()}
        spike_times = {n: mod["spike_times_from_events"](cols[n], n, duration) for n in mod["SOURCES"] if n in cols}
        sim.setup(timestep=mod["DT"])
        pops, _ = mod["build"](sim, spike_times)
        for p in pops.values():
            p.record("spikes")
        sim.run(duration)
    return {name: p.get_data().segments[0].spiketrains for name, p in pops.items()}, mod["DT"]


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_the_deployment_read_back_is_the_graph(case, tmp_path):
    """Every conformance graph: its SpiNNaker deployment, read back through the front end, has the graph's spikes."""
    graph, events, duration = case.build()
    ref = compile(graph, "reference").run(events, duration)
    back, dt = _deployment_spikes(graph, events, duration, tmp_path)
    for name, trains in back.items():
        steps = np.concatenate([np.rint(np.asarray(t.magnitude) / dt) for t in trains]).astype(np.int64)
        idx = np.concatenate([np.full(len(t), k) for k, t in enumerate(trains)])
        order = np.lexsort((idx, steps))
        assert np.array_equal(steps[order], ref.spikes[name][0]) and np.array_equal(idx[order], ref.spikes[name][1]), name
    assert sum(len(ref.spikes[p][0]) for p in back) > 0


def test_the_pinball_deployment_runs_unchanged_and_matches_the_yaml(tmp_path, capsys):
    from events.synthetic import moving_disc

    graph = load(PINBALL_YAML)
    ev, _ = moving_disc(45, 500)
    ev = ev[ev["t"] < 120_000]
    np.save(tmp_path / "ev.npy", ev)
    want = compile(graph, "reference").run(ev, 120.0)
    compile(graph, "spinnaker").write(tmp_path / "dep")
    for target in ("reference", "torch"):
        out = tmp_path / f"{target}.npz"
        assert main([str(tmp_path / "dep" / "run_pinball.py"), "--target", target, "--",
                     "--input", str(tmp_path / "ev.npy"), "--duration", "120", "--out", str(out)]) == 0
        got = Recording.from_npz(out)
        assert set(got.spikes) == set(graph.populations) - {"input"}
        for name in got.spikes:
            assert np.array_equal(got.spikes[name][0], want.spikes[name][0]), (target, name)
            assert np.array_equal(got.spikes[name][1], want.spikes[name][1]), (target, name)
    assert "pyNN.spiNNaker answered by snn-compile" in capsys.readouterr().out


def _random_start(module, **setup):
    from pyNN.random import NumpyRNG, RandomDistribution

    module.setup(timestep=0.1, **setup)
    src = module.Population(5, module.SpikeSourceArray(spike_times=[[1.0, 2.0, 3.0]] * 5), label="src")
    cells = module.Population(40, module.IF_curr_exp(), label="cells")
    cells.initialize(v=RandomDistribution("uniform", (-65.0, -50.5), rng=NumpyRNG(seed=11)))
    module.Projection(src, cells, module.AllToAllConnector(), module.StaticSynapse(weight=0.5, delay=0.5))
    cells.record(["spikes", "v"] if module is not sim or setup.get("target", "reference") == "reference" else "spikes")
    module.run(20.0)
    seg = cells.get_data().segments[0]
    v0 = np.asarray(seg.analogsignals[0].magnitude)[0] if seg.analogsignals else None
    return v0, [list(t.magnitude) for t in seg.spiketrains]


def test_neurons_start_apart_at_the_rngs_draw():
    """initialize(v=RandomDistribution) gives each neuron its own start: the seeded RNG's first 40 draws
    (pyNN.nest draws them again at its first run, and starts at the second 40: docs/pynn.md), and every
    exact target starts them there."""
    from pyNN.random import NumpyRNG

    v0, spikes = _random_start(sim, dialect="pynn")
    np.testing.assert_array_equal(v0, NumpyRNG(seed=11).next(40, "uniform", {"low": -65.0, "high": -50.5}))
    for target in ("torch", "brian2"):
        assert _random_start(sim, dialect="pynn", target=target)[1] == spikes
    assert 0 < sum(map(len, spikes)) < 40 * 3  # only some of them reach threshold: their start decides


def test_initial_state_in_yaml_round_trips_and_is_checked(tmp_path):
    from snn_graph import dump

    text = textwrap.dedent("""
        populations:
          src: {shape: [2], model: SpikeSource}
          cells: {shape: [3], model: LIF, initial: {v: [-70.0, -60.0, -52.5]}}
        projections:
          - {pre: src, post: cells, connector: {type: AllToAll}, weight: 1.0}
        """)
    graph = loads(text)
    dump(graph, tmp_path / "g.yaml")
    back = load(tmp_path / "g.yaml")
    np.testing.assert_array_equal(back.populations["cells"].initial["v"], [-70.0, -60.0, -52.5])
    with pytest.raises(GraphError, match="needs 3 finite values, got 2"):
        loads(text.replace("[-70.0, -60.0, -52.5]", "[-70.0, -60.0]"))
    with pytest.raises(GraphError, match="no initial state 'u' for LIF"):
        loads(text.replace("{v: [-70.0, -60.0, -52.5]}", "{u: [1.0, 2.0, 3.0]}"))
    from nir_io import write_nir

    with pytest.raises(GraphError, match="NIR has no initial state"):
        write_nir(graph, tmp_path / "g.nir")
    assert not (tmp_path / "g.nir").exists()


def _injected(module, splits=(40.0, 40.0), **setup):
    module.setup(timestep=0.1, min_delay=0.1, **setup)
    cells = module.Population(3, module.IF_curr_exp(tau_m=10.0, v_thresh=-40.0), label="cells")
    module.DCSource(amplitude=0.5, start=20.0, stop=60.0).inject_into(cells[0:1])
    module.StepCurrentSource(times=[10.0, 30.0, 45.0], amplitudes=[0.3, -0.2, 0.0]).inject_into(cells[1:3])
    module.ACSource(amplitude=0.2, offset=0.1, frequency=40.0, start=5.0, stop=70.0).inject_into(cells[2:3])
    cells.record("v")
    for t in splits:
        module.run(t)
    return np.asarray(cells.get_data().segments[0].analogsignals[0].magnitude)


def test_injected_currents_move_v_as_in_nest():
    """DC and step currents: both simulators integrate a constant current exactly, so their membranes agree to
    round-off, step for step (pyNN.nest set up with min_delay = dt, which keeps its sources on time); the AC
    source too (its phase counted from its start). Runs split anyhow give the one run's membranes."""
    ours, theirs = _injected(sim, dialect="pynn"), on_nest(__file__, "_injected", spike_precision="on_grid")
    np.testing.assert_allclose(ours[:, :2], theirs[:, :2], rtol=0, atol=1e-9)
    assert ours[:, 0].max() > -61.0 and ours[:, 1].min() < -65.5  # the currents did something, both signs
    assert not np.allclose(ours[:, 2], ours[:, 1])
    np.testing.assert_allclose(ours[:, 2], theirs[:, 2], rtol=0, atol=1e-9)  # NEST's AC phase, from t = 0
    for target in ("reference", "torch", "brian2"):  # one run of 80 ms, and three runs, on every target
        np.testing.assert_array_equal(_injected(sim, (80.0,), dialect="pynn", target=target), ours)
        np.testing.assert_array_equal(_injected(sim, (13.0, 50.0, 17.0), dialect="pynn", target=target), ours)


def test_a_dc_source_over_the_whole_run_is_the_cells_i_offset():
    def run(dc: bool):
        sim.setup(timestep=1.0)
        cells = sim.Population(2, sim.IF_curr_exp(tau_m=15.0, i_offset=0.0 if dc else 1.2), label="cells")
        if dc:
            sim.DCSource(amplitude=1.2, start=0.0).inject_into(cells)
        cells.record(["v", "spikes"])
        sim.run(100.0)
        seg = cells.get_data().segments[0]
        return np.asarray(seg.analogsignals[0].magnitude), [list(t.magnitude) for t in seg.spiketrains]

    (v_dc, s_dc), (v_off, s_off) = run(True), run(False)
    np.testing.assert_array_equal(v_dc, v_off)
    assert s_dc == s_off and len(s_dc[0]) > 2


def test_current_sources_are_checked_and_recorded():
    sim.setup(timestep=0.1)
    with pytest.raises(ValueError, match="not increasing"):
        sim.StepCurrentSource(times=[0.5, 0.4999, 0.8], amplitudes=[0.5, -0.5, 0.5])
    with pytest.raises(ValueError, match="negative time"):
        sim.StepCurrentSource(times=[0.4, -0.6], amplitudes=[0.5, -0.5])
    step = sim.StepCurrentSource(times=[0.41, 0.42, 0.86], amplitudes=[0.5, -0.5, 0.5])
    np.testing.assert_allclose(step.times, [0.4, 0.9])  # on the grid, the later of two in one step
    np.testing.assert_array_equal(step.amplitudes, [-0.5, 0.5])
    cells = sim.Population(1, sim.IF_curr_exp())
    src = sim.Population(1, sim.SpikeSourceArray(spike_times=[1.0]))
    step.inject_into(cells)
    step.record()
    sim.run(2.0)
    i = step.get_data()
    assert str(i.units.dimensionality) == "nA" and i.shape[0] == 21
    np.testing.assert_array_equal(np.asarray(i.magnitude).ravel()[[3, 4, 8, 9, 20]], [0.0, -0.5, -0.5, 0.5, 0.5])
    sim.reset()
    with pytest.raises(GraphError, match="takes no current"):
        sim.DCSource(amplitude=1.0).inject_into(src)


def test_an_i_offset_per_neuron_is_each_neurons_own():
    """A population whose i_offset differs per neuron (an f-I curve script) runs as the same neurons
    each in a population of its own, bit for bit."""
    def cells_of(values):
        sim.setup(timestep=0.1, dialect="pynn")
        cells = sim.Population(len(values), sim.IF_curr_exp(i_offset=values))
        cells.record(["spikes", "v"])
        sim.run(50.0)
        seg = cells.get_data().segments[0]
        return np.asarray(seg.analogsignals[0].magnitude), [list(t.magnitude) for t in seg.spiketrains]

    values = [0.0, 0.6, 1.1, -0.3, 1.1]
    v, spikes = cells_of(values)
    alone = [cells_of([a]) for a in values]
    np.testing.assert_array_equal(v, np.concatenate([a[0] for a in alone], axis=1))
    assert spikes == [a[1][0] for a in alone] and len(spikes[2]) > 0 and v[-1, 3] < -65.0


KERNELS = [dict(shape_pre=(8, 10), shape_post=(8, 10), shape_kernel=(3, 3)),
           dict(shape_pre=(9, 7), shape_post=(4, 3), shape_kernel=(5, 3), post_sample_steps_in_pre=(2, 2),
                post_start_coords_in_pre=(1, 0)),
           dict(shape_pre=(6, 6), shape_post=(12, 12), shape_kernel=(3, 5), pre_sample_steps_in_post=(2, 2),
                pre_start_coords_in_post=(1, 1), shape_common=(12, 12)),
           dict(shape_pre=(7, 9), shape_post=(7, 9), shape_kernel=(4, 2), pre_sample_steps_in_post=(3, 2),
                pre_start_coords_in_post=(2, 0))]


@pytest.mark.parametrize("kw", KERNELS, ids=range(len(KERNELS)))
def test_kernel_connector_makes_spynnakers_connections(kw):
    """sPyNNaker's KernelConnector through the front end: the connections sPyNNaker's own connector computes
    for the board (its __compute_statistics over the whole post population), weights and delays included."""
    from pacman.model.graphs.common import Slice
    from spynnaker.pyNN.models.neural_projections.connectors.kernel_connector import KernelConnector

    rng = np.random.default_rng(len(kw))
    wk = rng.uniform(0.1, 1.0, kw["shape_kernel"])
    dk = rng.integers(1, 4, kw["shape_kernel"]).astype(float)
    n_pre, n_post = (kw[k][0] * kw[k][1] for k in ("shape_pre", "shape_post"))
    with np.errstate(over="ignore"):
        _, post, pre, delay, weight = KernelConnector(**kw, weight_kernel=wk, delay_kernel=dk) \
            ._KernelConnector__compute_statistics(None, None, Slice(0, n_post - 1), n_pre)
    sim.setup(timestep=1.0)
    a = sim.Population(n_pre, sim.SpikeSourceArray(spike_times=[1.0]))
    b = sim.Population(n_post, sim.IF_curr_exp())
    prj = sim.Projection(a, b, sim.KernelConnector(**kw, weight_kernel=wk, delay_kernel=dk), sim.StaticSynapse())
    ours = sorted(map(tuple, np.array(prj.get(["weight", "delay"], format="list")).tolist()))
    theirs = sorted(zip(pre.astype(float).tolist(), post.astype(float).tolist(), np.asarray(weight).tolist(),
                        np.asarray(delay).tolist()))
    assert ours == theirs and len(ours) > 0


def test_populations_sharing_a_cell_type_keep_their_own_values():
    """Two populations made from one cell type object: setting one changes neither the other nor the cell
    type (the parameters are translated without PyNN's deep copy, then copied)."""
    sim.setup(timestep=1.0)
    times = sim.SpikeSourceArray(spike_times=[[1.0, 2.0], [3.0], [4.0, 6.0]])
    cell = sim.IF_curr_exp(i_offset=0.0)
    s1, s2 = sim.Population(3, times), sim.Population(3, times)
    a, b = sim.Population(3, cell), sim.Population(3, cell)
    s1[1:2].set(spike_times=[9.0])
    a[0:1].set(i_offset=0.5)
    assert [list(x.value) for x in s2.get("spike_times")] == [[1.0, 2.0], [3.0], [4.0, 6.0]]
    assert [list(x.value) for x in s1.get("spike_times")] == [[1.0, 2.0], [9.0], [4.0, 6.0]]
    assert list(np.broadcast_to(b.get("i_offset"), 3)) == [0.0] * 3 and list(a.get("i_offset")) == [0.5, 0.0, 0.0]
    assert [list(x.value) for x in sim.Population(3, times).get("spike_times")] == [[1.0, 2.0], [3.0], [4.0, 6.0]]


POOLS = [dict(shape=(6, 4), n_post=3, pool_shape=2),
         dict(shape=(7, 5), n_post=4, pool_shape=(2, 3), pool_stride=(3, 2)),  # pre beyond the pooled shape
         dict(shape=(5, 3), n_post=2),  # nothing pooled
         dict(shape=(8, 6), n_post=5, pool_shape=3, pool_stride=1)]  # overlapping windows


def _div_by_const(x: int, const: int) -> int:
    """The board's division by a constant (Granlund and Montgomery's method; sPyNNaker's get_div_const packs
    ``m | sh1 << 16 | sh2 << 24``): ``t = (x * m) >> 16``, ``(t + ((x - t) >> sh1)) >> sh2``."""
    m, sh1, sh2 = const & 0xFFFF, (const >> 16) & 0xFF, (const >> 24) & 0xFF
    t = (x * m) >> 16
    return (t + ((x - t) >> sh1)) >> sh2


@pytest.mark.parametrize("kw", POOLS, ids=range(len(POOLS)))
def test_pool_dense_connector_makes_the_boards_synapses(kw):
    """sPyNNaker's PoolDenseConnector through the front end, against what the board does: the weight table
    and stride constants that sPyNNaker's own host code writes for the core (get_local_only_data), read the
    way the core reads them (the pre neuron's coordinates in pacman's raster order, its pooled coordinates by
    the board's division by a constant, row p0 + p1 * P0), and each sign onto its receptor."""
    from types import SimpleNamespace

    from pacman.model.graphs.common import Slice
    from spynnaker.pyNN.models.neural_projections.connectors.pool_dense_connector import PoolDenseConnector

    (d0, d1), n_post = kw["shape"], kw["n_post"]
    pool, stride = kw.get("pool_shape"), kw.get("pool_stride", kw.get("pool_shape"))
    s0, s1 = (1, 1) if pool is None else np.broadcast_to(stride, 2)
    P0, P1 = (d0, d1) if pool is None else (d0 // s0, d1 // s1)
    area, scale = (1 if pool is None else int(np.prod(np.broadcast_to(pool, 2)))), 256.0
    rng = np.random.default_rng(d0 * d1)
    weights = rng.integers(-200, 200, P0 * P1 * n_post) * area / scale  # exact in the board's 8.8 weights
    weights[rng.random(len(weights)) < 0.2] = 0.0
    edge = SimpleNamespace(pre_vertex=SimpleNamespace(atoms_shape=(d0, d1)), post_vertex=SimpleNamespace(
        atoms_shape=(n_post,), n_atoms=n_post, get_synapse_id_by_target={"excitatory": 0, "inhibitory": 1}.get))
    kwargs = {k: kw[k] for k in ("pool_shape", "pool_stride") if k in kw}
    data = PoolDenseConnector(weights, **kwargs).get_local_only_data(edge, 0, 0, Slice(0, n_post - 1),
                                                                     np.array([scale, scale]))
    consts = data[3:5]
    table = data[5:].view(np.int16)[:P0 * P1 * n_post].astype(float) / scale
    board = {}
    for i in range(d0 * d1):
        p0, p1 = _div_by_const(i % d0, int(consts[0])), _div_by_const(i // d0, int(consts[1]))
        if p0 < P0 and p1 < P1:
            for j in range(n_post):
                w = table[(p0 + p1 * P0) * n_post + j]
                if w != 0:
                    board[i, j] = w

    sim.setup(timestep=1.0)
    a = sim.Population(d0 * d1, sim.SpikeSourceArray(spike_times=[1.0]), structure=sim.Grid2D(d0 / d1))
    b = sim.Population(n_post, sim.IF_curr_exp())
    prj = sim.Projection(a, b, sim.PoolDenseConnector(weights, **kwargs), sim.StaticSynapse(delay=2.0))
    ours = {(int(i), int(j)): w for i, j, w in prj.get("weight", format="list")}
    assert ours == board and min(board.values()) < 0 < max(board.values())
    graph, _ = pynn_io.build(pynn_io.state)
    for receptor, sign in (("excitatory", 1), ("inhibitory", -1)):
        (ir,) = [q for q in graph.projections if q.receptor == receptor]
        expected = sorted((i, j, abs(w)) for (i, j), w in board.items() if np.sign(w) == sign)
        got = sorted(zip(ir.connector.pre.tolist(), ir.connector.post.tolist(), ir.connector.factor.tolist()))
        assert [(i, j) for i, j, _ in got] == [(i, j) for i, j, _ in expected]
        ratio = np.array([w for *_, w in got]) / np.array([w for *_, w in expected])  # the receptor's unit
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)


def test_pool_dense_connector_number_and_random_weights():
    """One weight for every synapse (divided by the area by hand), and a RandomDistribution's draws in the
    board's row order; pre neurons beyond the pooled shape reach nothing."""
    sim.setup(timestep=1.0)
    a = sim.Population(15, sim.SpikeSourceArray(spike_times=[1.0]), structure=sim.Grid2D(5 / 3))
    b = sim.Population(2, sim.IF_curr_exp())
    prj = sim.Projection(a, b, sim.PoolDenseConnector(0.8, pool_shape=2), sim.StaticSynapse())
    conns = prj.get("weight", format="list")
    # 5 x 3 pooled by 2: (2, 1) pooled positions; columns 0..3 of row 0..1 reach them, column 4 and row 2 not
    reach = sorted(i for i in range(15) if i % 5 < 4 and i // 5 < 2)
    assert sorted({int(i) for i, _, _ in conns}) == reach and len(conns) == 2 * len(reach)
    assert {w for *_, w in conns} == {0.2}
    rd = sim.RandomDistribution("uniform", (0.1, 0.5), rng=sim.NumpyRNG(seed=7))
    prj = sim.Projection(a, b, sim.PoolDenseConnector(rd, pool_shape=2), sim.StaticSynapse())
    draws = sim.RandomDistribution("uniform", (0.1, 0.5), rng=sim.NumpyRNG(seed=7)).next(2 * 1 * 2).reshape(2, 2)
    w = {(int(i), int(j)): v for i, j, v in prj.get("weight", format="list")}
    for i in reach:
        for j in range(2):
            assert w[i, j] == pytest.approx(draws[(i % 5) // 2, j] / 4)


@pytest.mark.parametrize("bad, message", [
    (lambda: (sim.Population(12, sim.SpikeSourceArray()), sim.PoolDenseConnector(1.0, pool_shape=2)), "Grid2D"),
    (lambda: (sim.Population(12, sim.SpikeSourceArray(), structure=sim.Grid2D(4 / 3)),
              sim.PoolDenseConnector(np.ones(5), pool_shape=2)), "need 2 pooled positions x 2 post neurons = 4"),
    (lambda: (sim.Population(12, sim.SpikeSourceArray(), structure=sim.Grid2D(4 / 3)),
              sim.PoolDenseConnector(1.0, positive_receptor_type="excitatory2")), "'excitatory2' does not exist"),
    (lambda: (sim.Population(12, sim.SpikeSourceArray(), structure=sim.Grid2D(4 / 3)),
              sim.PoolDenseConnector(1.0, pool_shape=(2, 2, 2))), "pool_shape must be"),
    (lambda: (sim.Population(12, sim.SpikeSourceArray(), structure=sim.Grid2D(4 / 3)),
              sim.PoolDenseConnector(1.0, pool_stride=2)), "a pool_stride without a pool_shape"),
])
def test_pool_dense_connector_errors(bad, message):
    sim.setup(timestep=1.0)
    post = sim.Population(2, sim.IF_curr_exp())
    with pytest.raises(sim.PyNNError, match=message):
        pre, connector = bad()
        sim.Projection(pre, post, connector, sim.StaticSynapse())


def test_the_neo_output_draws_with_pyNNs_plotting(tmp_path):
    from pyNN.utility.plotting import Figure, Panel

    cells = _one_spike_script()
    sim.run(20.0)
    seg = cells.get_data().segments[0]
    Figure(Panel(seg.filter(name="v")[0], ylabel="v (mV)"), Panel(seg.spiketrains, xlabel="t (ms)")).save(
        str(tmp_path / "cells.png"))
    assert (tmp_path / "cells.png").stat().st_size > 1000
