"""CondLIF, PyNN's IF_cond_exp as sPyNNaker runs it: against sPyNNaker's C transcribed by hand, sPyNNaker's
own IFCondExpBase (defaults, names), and NEST's iaf_cond_exp as an independent integrator of the same
equations (through pyNN.nest). The conformance suite runs the ``conductances`` case on every exact target."""

import math

import numpy as np
import pytest

from nest_peer import on_nest

from backends import compile
from backends.spinnaker.translation import pynn_parameters
from snn_graph import AllToAll, CondLIF, Graph, GraphError, Population, Projection, SpikeSource, loads, make_events

PARAMS = dict(tau_m=12.0, cm=0.3, v_rest=-65.0, v_reset=-68.0, v_thresh=-54.0, tau_refrac=2.0, tau_syn_E=3.0,
              tau_syn_I=8.0, e_rev_E=0.0, e_rev_I=-75.0, i_offset=0.05)


def _hand(arrivals_exc: dict, arrivals_inh: dict, n_steps: int, v0: float, dt=1.0, p=PARAMS, conductances=None):
    """neuron_impl_standard.h's step for one neuron, written out from the C: the synapse values (what arrived
    times init), the conductance input type's currents at the step's soma voltage
    (input_type_conductance.h: exc * (V_rev_E - v), -inh * (V_rev_I - v)), the LIF (neuron_model_lif_impl.h:
    total_exc - total_inh + I_offset, the closed form outside refractoriness, threshold, reset), then the
    exponential shaping (synapse_types_exponential_impl.h) and the 2**-15 flush. ``conductances``, a list,
    gets (g_exc, g_inh) after each step."""
    R, exp_tc = p["tau_m"] / p["cm"], math.exp(-dt / p["tau_m"])
    dec_e, dec_i = math.exp(-dt / p["tau_syn_E"]), math.exp(-dt / p["tau_syn_I"])
    init_e, init_i = p["tau_syn_E"] / dt * (1 - dec_e), p["tau_syn_I"] / dt * (1 - dec_i)
    t_ref = math.ceil(round(p["tau_refrac"] / dt, 9))
    v, g_e, g_i, refract, trace, spikes = v0, 0.0, 0.0, 0, [], []
    for step in range(n_steps):
        g_e += arrivals_exc.get(step, 0.0) * init_e
        g_i += arrivals_inh.get(step, 0.0) * init_i
        exc = g_e * (p["e_rev_E"] - v)
        inh = -g_i * (p["e_rev_I"] - v)
        if refract <= 0:
            alpha = (exc - inh + p["i_offset"]) * R + p["v_rest"]
            v = alpha - exp_tc * (alpha - v)
        else:
            refract -= 1
        if v >= p["v_thresh"]:
            spikes.append(step)
            v, refract = p["v_reset"], t_ref
        trace.append(v)
        g_e = g_e * dec_e
        g_e = 0.0 if abs(g_e) < 2.0**-15 else g_e
        g_i = g_i * dec_i
        g_i = 0.0 if abs(g_i) < 2.0**-15 else g_i
        if conductances is not None:
            conductances.append((g_e, g_i))
    return np.array(trace), spikes


def _graph(v0=-66.0):
    pops = {"src": Population("src", (2,), SpikeSource()), "cell": Population("cell", (1,), CondLIF(**PARAMS, v_init=v0))}
    projs = [Projection("src", "cell", AllToAll(), "excitatory", 0.012, 1.0),
             Projection("src", "cell", AllToAll(), "inhibitory", 0.004, 2.0)]
    return Graph({"src": pops["src"], "cell": pops["cell"]}, projs, 1.0, "one")


EXC_STEPS = [3, 4, 5, 6, 9, 20, 21, 22, 23, 24, 25, 40]
INH_STEPS = [12, 13, 30, 31, 32]


def _events():
    t = sorted([(s, 0) for s in EXC_STEPS] + [(s, 1) for s in INH_STEPS])
    steps = np.array([s for s, _ in t])
    return make_events([x for _, x in t], np.zeros(len(t), int), steps * 1000, np.ones(len(t), int))


def test_the_step_is_the_boards_c_transcribed_by_hand():
    # src neuron 0 drives both projections (AllToAll), neuron 1 too: arrivals are the per-step sums
    ev = _events()
    exc = {s + 1: 0.012 * (EXC_STEPS.count(s) + INH_STEPS.count(s)) for s in set(EXC_STEPS + INH_STEPS)}
    inh = {s + 2: 0.004 * (EXC_STEPS.count(s) + INH_STEPS.count(s)) for s in set(EXC_STEPS + INH_STEPS)}
    want_v, want_spikes = _hand(exc, inh, 60, -66.0)
    rec = compile(_graph(), "reference", record_v=["cell"]).run(ev, 60.0)
    np.testing.assert_array_equal(rec.v["cell"][:, 0], want_v)
    assert list(rec.spikes["cell"][0]) == want_spikes and len(want_spikes) >= 2
    for target, options in (("torch", {}), ("torch", {"kernel": "engine"}), ("brian2", {})):
        assert list(compile(_graph(), target, **options).run(ev, 60.0).spikes["cell"][0]) == want_spikes
    # the driving force matters: the same conductances as currents would not give these spikes
    as_currents, _ = _hand({k: w * 65.0 for k, w in exc.items()}, {}, 60, -66.0)
    assert not np.allclose(as_currents, want_v)


def test_the_reversal_potentials_are_the_models_own():
    """e_rev_E = -20 mV and e_rev_I = -70 mV, not PyNN's defaults (0 and -70): the hand step with those
    potentials; with e_rev_E at the rest potential an excitatory input moves nothing."""
    p = dict(PARAMS, e_rev_E=-20.0, e_rev_I=-70.0, i_offset=0.0)
    ev = _events()
    exc = {s + 1: 0.012 * (EXC_STEPS.count(s) + INH_STEPS.count(s)) for s in set(EXC_STEPS + INH_STEPS)}
    inh = {s + 2: 0.004 * (EXC_STEPS.count(s) + INH_STEPS.count(s)) for s in set(EXC_STEPS + INH_STEPS)}
    want_v, _ = _hand(exc, inh, 60, -66.0, p=p)
    g = _graph()
    g.populations["cell"] = Population("cell", (1,), CondLIF(**p, v_init=-66.0))
    rec = compile(g, "reference", record_v=["cell"]).run(ev, 60.0)
    np.testing.assert_array_equal(rec.v["cell"][:, 0], want_v)
    assert not np.allclose(want_v, _hand(exc, inh, 60, -66.0, p=dict(p, e_rev_E=0.0))[0])
    at_rest = dict(p, e_rev_E=p["v_rest"])
    g.populations["cell"] = Population("cell", (1,), CondLIF(**at_rest, v_init=p["v_rest"]))
    g.projections = g.projections[:1]
    rec = compile(g, "reference", record_v=["cell"]).run(ev, 60.0)
    assert np.all(rec.v["cell"][:, 0] == p["v_rest"])


@pytest.mark.parametrize("target", ["reference", "torch", "brian2"])
def test_gsyn_is_the_hand_calculations_conductance(target):
    """record(["gsyn_exc", "gsyn_inh"]) through the PyNN front end: the conductances of the hand transcription
    after every step (µS), from 0 at t = 0, over two run() calls; v beside them."""
    import snn_compile.pynn as sim

    exc = {s + 1: 0.012 * (EXC_STEPS.count(s) + INH_STEPS.count(s)) for s in set(EXC_STEPS + INH_STEPS)}
    inh = {s + 2: 0.004 * (EXC_STEPS.count(s) + INH_STEPS.count(s)) for s in set(EXC_STEPS + INH_STEPS)}
    g = []
    want_v, _ = _hand(exc, inh, 60, -66.0, conductances=g)
    sim.setup(timestep=1.0, target=target)
    src = sim.Population(2, sim.SpikeSourceArray(spike_times=[[float(s) for s in EXC_STEPS],
                                                              [float(s) for s in INH_STEPS]]))
    cell = sim.Population(1, sim.IF_cond_exp(**PARAMS), initial_values={"v": -66.0})
    sim.Projection(src, cell, sim.AllToAllConnector(), sim.StaticSynapse(weight=0.012, delay=1.0))
    sim.Projection(src, cell, sim.AllToAllConnector(), sim.StaticSynapse(weight=0.004, delay=2.0),
                   receptor_type="inhibitory")
    cell.record(["v", "gsyn_exc", "gsyn_inh"])
    sim.run(25.0)
    sim.run(35.0)
    signals = {a.name: a for a in cell.get_data().segments[0].analogsignals}
    assert str(signals["gsyn_exc"].units) == "1.0 uS" and signals["gsyn_exc"].shape == (61, 1)
    for name, col in (("gsyn_exc", 0), ("gsyn_inh", 1)):
        got = np.asarray(signals[name].magnitude)[:, 0]
        assert got[0] == 0.0
        np.testing.assert_allclose(got[1:], [x[col] for x in g], rtol=1e-12, atol=0)
    np.testing.assert_allclose(np.asarray(signals["v"].magnitude)[1:, 0], want_v, rtol=1e-12)
    assert max(x[1] for x in g) > 0.005


def _cond_gsyn(module, **setup):
    seg = _cond_cell(module, [5.0, 5.5, 6.0, 30.0, 30.4], 4.0, ["gsyn_exc", "gsyn_inh"], 50.0, **setup)
    return {a.name: np.asarray(a.magnitude)[:, 0] for a in seg.analogsignals}


def test_gsyn_is_nests_conductance_times_the_boards_arrival_factor():
    """NEST's iaf_cond_exp decays each input from its weight exactly; sPyNNaker's synapse starts it at
    weight x tau/dt (1 - exp(-dt/tau)). Both are linear in the inputs, so the recorded conductances are NEST's
    times that factor, sample for sample, up to our 2**-15 uS flush, except where an input arrives: NEST's
    sample at the arrival time holds it already, ours (the state at the start of that step, before its
    arrivals) from the next sample on."""
    import snn_compile.pynn as sim

    ours, theirs = _cond_gsyn(sim, dialect="pynn"), on_nest(__file__, "_cond_gsyn", spike_precision="on_grid")
    times = np.array([5.0, 5.5, 6.0, 30.0, 30.4])
    for name, tau, weight, delay in (("gsyn_exc", PARAMS["tau_syn_E"], 0.02, 0.1),
                                     ("gsyn_inh", PARAMS["tau_syn_I"], 0.01, 4.0)):
        init = tau / 0.1 * (1 - math.exp(-0.1 / tau))
        arriving = np.zeros(501)
        np.add.at(arriving, np.rint((times + delay) / 0.1).astype(int), weight)
        assert len(ours[name]) == len(theirs[name]) == 501
        np.testing.assert_allclose(ours[name], (theirs[name] - arriving) * init, rtol=1e-9, atol=2.0**-15)
        assert theirs[name].max() > 0.01


def test_an_inhibitory_conductance_below_its_reversal_potential_excites():
    """Below e_rev_I the inhibitory driving force changes sign: the cell depolarises towards -75 mV."""
    ev = make_events([1], [0], [2000], [1])
    g = Graph({"src": Population("src", (2,), SpikeSource()),
               "cell": Population("cell", (1,), CondLIF(**{**PARAMS, "i_offset": 0.0}, v_init=-90.0))},
              [Projection("src", "cell", AllToAll(), "inhibitory", 0.05, 1.0)], 1.0, "below")
    g0 = Graph({"src": g.populations["src"], "cell": g.populations["cell"]}, [], 1.0, "alone",
               metadata={"allow_unreached": True})
    with_inh = compile(g, "reference", record_v=["cell"]).run(ev, 10.0).v["cell"][:, 0]
    alone = compile(g0, "reference", record_v=["cell"]).run(ev, 10.0).v["cell"][:, 0]
    assert (with_inh[4:] > alone[4:]).all()


def test_defaults_and_names_are_spynnakers():
    from spynnaker.pyNN.models.neuron.builds.if_cond_exp_base import IFCondExpBase

    params, initial = pynn_parameters(Population("n", (3,), CondLIF()))
    assert params == IFCondExpBase.default_parameters
    assert initial == {"v": IFCondExpBase.default_initial_values["v"]}
    with pytest.raises(GraphError, match="unknown CondLIF parameter 'e_rev'"):
        loads("populations:\n  a: {shape: [1], model: SpikeSource}\n  b: {shape: [1], model: CondLIF, "
              "params: {e_rev: 1.0}}\nprojections:\n  - {pre: a, post: b, connector: {type: AllToAll}}\n")


def _cond_cell(module, spike_times, inh_delay: float, variables, duration: float, **setup):
    """One IF_cond_exp cell driven by one source through both receptors (0.02 and 0.01 uS), at dt 0.1 ms:
    the recorded segment."""
    module.setup(timestep=0.1, min_delay=0.1, max_delay=20.0, **setup)
    src = module.Population(1, module.SpikeSourceArray(spike_times=spike_times))
    cell = module.Population(1, module.IF_cond_exp(**PARAMS), initial_values={"v": -66.0})
    module.Projection(src, cell, module.AllToAllConnector(), module.StaticSynapse(weight=0.02, delay=0.1))
    module.Projection(src, cell, module.AllToAllConnector(), module.StaticSynapse(weight=0.01, delay=inh_delay),
                      receptor_type="inhibitory")
    cell.record(variables)
    module.run(duration)
    return cell.get_data().segments[0]


def _cond_run(module, **setup):
    seg = _cond_cell(module, [5.0, 5.5, 6.0, 6.5, 7.0, 30.0, 30.4, 30.8], 15.0, ["v", "spikes"], 60.0, **setup)
    return np.asarray(seg.analogsignals[0].magnitude)[:, 0], np.asarray(seg.spiketrains[0].magnitude)


def test_nest_integrates_the_same_equations():
    """pyNN.nest's IF_cond_exp (iaf_cond_exp, an adaptive Runge-Kutta) on the same input: a different
    integrator, so the traces agree within a fraction of a mV and the spikes within a step, not bit for bit."""
    import snn_compile.pynn as sim

    v, spikes = _cond_run(sim, dialect="pynn")
    nv, nspikes = on_nest(__file__, "_cond_run", spike_precision="on_grid")
    assert len(spikes) == len(nspikes) >= 1
    # NEST stamps a spike at the end of its step, ours at its start (benchmarks/pynn_peer.py)
    assert np.all(np.abs(nspikes - 0.1 - spikes) <= 0.1 + 1e-9)
    assert np.abs(v - nv).max() < 0.15  # measured 0.09 mV; the inhibition alone moves v by 13.8 mV
