"""The Izhikevich model (PyNN ``Izhikevich``, sPyNNaker's ``IZK_curr_exp``): its step against a hand
transcription of the board's C, its firing regimes against Izhikevich (2003), and its rows in the targets.

The conformance suite (tests/test_conformance.py) runs the ``izhikevich_regimes`` case on every exact
target; here the rule itself is checked against independent sources."""

import numpy as np
import pytest

from backends import compile
from backends.spinnaker.translation import pynn_parameters
from snn_graph import GraphError, Graph, Izhikevich, Population, Projection, AllToAll, SpikeSource, loads


def _board_c_by_hand(a, b, c, d, i_offset, v, u, dt, steps):
    """``neuron_model_izh_impl.h`` read line by line, in Python floats: rk2_kernel_midpoint with
    this_h, then threshold 30 (ThresholdTypeStatic), has_spiked: V = C, U += D, this_h = 1.85 * reset_h.
    The literals are the reals the core's S16.15 words encode (MAGIC_MULTIPLIER = 0.04 rounded to 2**-15,
    SIMPLE_TQ_OFFSET = 1.85 truncated), as the float specification takes every constant."""
    h, spikes, trace = dt, [], []
    for t in range(steps):
        inp = 0.0 - 0.0 + i_offset  # total_exc - total_inh + I_offset (no synaptic input)
        pre_alph = 140.0 + inp - u
        alpha = pre_alph + (5.0 + 0.04 * v) * v
        eta = v + (h * alpha) * 0.5
        beta = ((h * (b * v - u)) * a) * 0.5
        v = v + h * ((pre_alph - beta) + (5.0 + 0.04 * eta) * eta)
        u = u + (a * h) * (((-u) - beta) + b * eta)
        h = dt
        if v >= 30.0:
            spikes.append(t)
            v, u, h = c, u + d, dt * 1.85
        trace.append((v, u))
    return spikes, trace


def _one_neuron(model, dt=1.0):
    pops = {"src": Population("src", (1,), SpikeSource()), "n": Population("n", (1,), model)}
    return Graph(pops, [Projection("src", "n", AllToAll(), "excitatory", 0.0, dt)], dt, "izh")


@pytest.mark.parametrize("dt", [1.0, 0.1])
@pytest.mark.parametrize("target", ["reference", "torch"])
def test_the_step_is_the_boards_midpoint_rule(target, dt):
    m = Izhikevich(a=0.02, b=0.2, c=-50.0, d=2.0, i_offset=10.0)  # chattering: bursts, so 1.85 dt steps
    steps = int(300 / dt)
    want, trace = _board_c_by_hand(m.a, m.b, m.c, m.d, m.i_offset, m.v_init, m.u_init, dt, steps)
    options = {"record_v": ["n"]} if target == "reference" else {}
    got = compile(_one_neuron(m, dt), target, **options).run(None, steps * dt)
    assert len(want) > 10 and got.times("n").tolist() == want
    if target == "reference":
        assert np.array_equal(got.v["n"][:, 0], [v for v, _ in trace])


def _isis(model, i_offset=10.0, ms=1000.0):
    g = _one_neuron(Izhikevich(**{**model, "i_offset": i_offset}))
    t = compile(g, "reference").run(None, ms).times("n")
    return np.diff(t)


RS = dict(a=0.02, b=0.2, c=-65.0, d=8.0)
FS = dict(a=0.1, b=0.2, c=-65.0, d=2.0)
CH = dict(a=0.02, b=0.2, c=-50.0, d=2.0)


def test_the_regimes_fire_as_izhikevich_2003_draws_them():
    """Fig. 2 of Izhikevich (2003), I = 10: regular spiking adapts (intervals grow), fast spiking fires
    at several times its rate with no such adaptation, chattering fires bursts (intervals of 1-2 steps
    between long pauses)."""
    rs, fs, ch = _isis(RS), _isis(FS), _isis(CH)
    assert rs[-1] > 1.5 * rs[0]  # adaptation
    half = len(fs) // 2
    assert len(fs) > 2.5 * len(rs) and fs[half:].mean() < 1.2 * fs[:half].mean()
    short, long_ = ch[ch <= 4], ch[ch > 10]
    assert len(short) >= 2 * len(long_) > 0


def test_rheobase_and_quiet_rest():
    """Without input the RS neuron settles at rest and stays silent; at I = 10 it fires; the resting
    state of 0.04 v^2 + 5 v + 140 - u = 0, u = b v with b = 0.2 is v = -70 (hand algebra)."""
    g = _one_neuron(Izhikevich(**RS, v_init=-60.0, u_init=-12.0))
    rec = compile(g, "reference", record_v=["n"]).run(None, 2000.0)
    assert rec.counts()["n"] == 0 and abs(rec.v["n"][-1, 0] - (-70.0)) < 1e-3
    assert len(_isis(RS)) > 3


def test_yaml_and_errors():
    g = loads("""
dt: 1.0
populations:
  src: {shape: [2], model: SpikeSource}
  izh: {shape: [2], model: Izhikevich, params: {a: 0.1, d: 2.0, i_offset: 4.0}}
projections:
  - {pre: src, post: izh, connector: {type: OneToOne}, receptor: excitatory, weight: 1.0, delay: 1.0}
""")
    m = g.populations["izh"].model
    assert (m.a, m.b, m.c, m.d, m.i_offset, m.v_init, m.u_init) == (0.1, 0.2, -65.0, 2.0, 4.0, -70.0, -14.0)
    with pytest.raises(GraphError, match="unknown Izhikevich parameter 'tau_m'"):
        loads("dt: 1.0\npopulations:\n  n: {shape: [1], model: Izhikevich, params: {tau_m: 5}}\nprojections: []\n")
    with pytest.raises(GraphError, match="c .* >= the threshold 30"):
        Izhikevich(c=30.0)
    with pytest.raises(GraphError, match="model 'Izhikevich' has no fixed-point prediction") as e:
        compile(_one_neuron(Izhikevich()), "reference", precision="fixed")
    assert e.value.fix == ("run it with precision float64, or add its core's arithmetic to FIXED_MODELS in "
                           "backends/reference/fixed_point.py (known: LIF, DeltaLIF, TDE)")


def test_the_defaults_threshold_and_names_are_spynnakers():
    """pyNN.spiNNaker's ``Izhikevich`` is sPyNNaker's IzkCurrExpBase: its defaults, its fixed threshold
    and its parameter and state names (spynnaker/pyNN/models/neuron/builds/izk_curr_exp_base.py) are ours."""
    from spynnaker.pyNN.models.neuron.builds import izk_curr_exp_base
    from spynnaker.pyNN.models.neuron.builds.izk_curr_exp_base import IzkCurrExpBase

    params, initial = pynn_parameters(Population("n", (3,), Izhikevich()))
    assert params == IzkCurrExpBase.default_parameters
    assert initial == {k: IzkCurrExpBase.default_initial_values[k] for k in ("v", "u")}
    assert izk_curr_exp_base._IZK_THRESHOLD == Izhikevich.V_THRESH
    params, initial = pynn_parameters(Population("n", (3,), Izhikevich(a=0.1, c=-60.0, v_init=-65.0, u_init=-13.0)))
    assert initial == {"v": -65.0, "u": -13.0} and params["a"] == 0.1 and params["c"] == -60.0


def _engine_state(prog, name, r):
    """Row ``r`` of the engine's state slots (0: v; 4: u) for every neuron of ``name``: in its slot when
    active, else parked in the store (valid for this epoch), else the initial value."""
    net, st = prog.net, prog.streams[0]
    out = []
    for j in range(net.offsets[name], net.offsets[name] + prog.graph.populations[name].size):
        if st.slot_of[j] >= 0:
            out.append(st.slot[r, st.slot_of[j]])
        elif st.stamp[j] == st.stamp[-1]:
            out.append(st.store[j, r])
        else:
            out.append(net.init[r, j])
    return np.array(out)


@pytest.fixture(scope="module", params=[1.0, 0.1], ids=["dt1", "dt0.1"])
def izh_paths(request):
    """The conformance graph's Izhikevich regimes at one dt, compiled once for the reference and each exact
    path (a run starts from a fresh state, so every duration reuses them)."""
    from backends.conformance import izhikevich_regimes
    from backends.reference.simulator import ReferenceProgram

    graph, events, _ = izhikevich_regimes()
    graph = Graph(graph.populations, graph.projections, request.param, f"izhikevich_dt{request.param:g}")
    return (graph, events, ReferenceProgram(graph), compile(graph, "torch", kernel="torch"),
            compile(graph, "torch", kernel="engine"), compile(graph, "brian2"))


@pytest.mark.parametrize("duration", [23.0, 61.0, 137.0, 400.0])
def test_every_exact_path_ends_in_the_references_state(izh_paths, duration):
    """Spike times can hide a port that rounds differently: v and u of every Izhikevich neuron of the
    conformance graph (bias, both receptors, bursts) are the reference's, bit for bit, after runs that
    end mid-burst and at the end (at rest the dynamics contract, and a rounding slip can fade), at dt 1
    and at dt 0.1 (where h is not 1, so products with h round)."""
    graph, events, ref, cells, eng, b2 = izh_paths
    names = [n for n, p in graph.populations.items() if p.model.kind == "Izhikevich"]
    for prog in (ref, cells, eng, b2):
        prog.run(events, duration)
    want = {n: (ref.neurons[n].v, ref.neurons[n].u) for n in names}
    assert len(np.unique(np.concatenate([v for v, _ in want.values()]))) > 3  # not all at rest or at one state
    for n in names:
        block = cells.block_of[n]
        got = {"cells": (block.state.v[0, block.slices[n]].numpy(), block.state.u[0, block.slices[n]].numpy()),
               "engine": (_engine_state(eng, n, 0), _engine_state(eng, n, 4)),
               "brian2": (np.asarray(b2.groups[n].v[:]), np.asarray(b2.groups[n].u[:]))}
        for path, (v, u) in got.items():
            assert np.array_equal(v, want[n][0]) and np.array_equal(u, want[n][1]), (path, n)


def test_the_step_after_a_spike_is_one_constant_everywhere():
    from backends.reference import semantics
    from backends.torch import cells

    assert semantics.IZH_TQ_OFFSET == Izhikevich.TQ_OFFSET == cells.IZH_TQ_OFFSET == 1.85
