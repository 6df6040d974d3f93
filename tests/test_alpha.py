"""AlphaLIF, PyNN's IF_curr_alpha as sPyNNaker runs it: against sPyNNaker's alpha synapse transcribed by hand
(synapse_types_alpha_impl.h), sPyNNaker's IFCurrAlpha defaults, and the front end's dialect rule (PyNN's
own IF_curr_alpha sums alphas: refused where synapses reach it). The conformance suite runs the
``alpha_synapses`` case on every exact target."""

import math

import numpy as np
import pytest

from backends import compile
from backends.spinnaker.translation import pynn_parameters
from snn_graph import AllToAll, AlphaLIF, Graph, Population, Projection, SpikeSource, make_events

P = dict(tau_m=10.0, cm=0.5, v_rest=-65.0, v_reset=-70.0, v_thresh=-58.0, tau_refrac=2.0, tau_syn_E=2.0,
         tau_syn_I=5.0)


def _hand(w_exc: dict, w_inh: dict, n_steps: int, dt: float):
    """One neuron: add_input_alpha (q = input; exp = exp decay + 1; lin = (lin + input dt/tau^2) *
    (ONE - kdivk(ONE, exp))) for a positive input, the current lin * exp, the LIF (neuron_model_lif_impl.h),
    then alpha_shaping (lin += q dt/tau^2; exp = exp decay), every float written out from the C."""
    R, exp_tc = P["tau_m"] / P["cm"], math.exp(-dt / P["tau_m"])
    syn = {}
    for r, tau in (("e", P["tau_syn_E"]), ("i", P["tau_syn_I"])):
        syn[r] = {"lin": 0.0, "exp": 0.0, "q": 0.0, "k": dt / (tau * tau), "d": math.exp(-dt / tau)}
    v, refract, trace, spikes = P["v_rest"], 0, [], []
    t_ref = math.ceil(round(P["tau_refrac"] / dt, 9))
    for step in range(n_steps):
        for r, arrivals in (("e", w_exc), ("i", w_inh)):
            w, s = arrivals.get(step, 0.0), syn[r]
            if w > 0:
                s["q"] = w
                s["exp"] = s["exp"] * s["d"] + 1.0
                s["lin"] = (s["lin"] + w * s["k"]) * (1.0 - 1.0 / s["exp"])
        current = syn["e"]["lin"] * syn["e"]["exp"] - syn["i"]["lin"] * syn["i"]["exp"] + 0.0
        if refract <= 0:
            alpha = current * R + P["v_rest"]
            v = alpha - exp_tc * (alpha - v)
        else:
            refract -= 1
        if v >= P["v_thresh"]:
            spikes.append(step)
            v, refract = P["v_reset"], t_ref
        trace.append(v)
        for s in syn.values():
            s["lin"] = s["lin"] + s["q"] * s["k"]
            s["exp"] = s["exp"] * s["d"]
            s["exp"] = 0.0 if abs(s["exp"]) < 2.0**-15 else s["exp"]
    return np.array(trace), spikes


@pytest.mark.parametrize("dt", [1.0, 0.5])
def test_the_step_is_the_boards_c_transcribed_by_hand(dt):
    steps = [2, 3, 4, 15, 40, 41]
    g = Graph({"src": Population("src", (1,), SpikeSource()), "cell": Population("cell", (1,), AlphaLIF(**P))},
              [Projection("src", "cell", AllToAll(), "excitatory", 3.0, dt),
               Projection("src", "cell", AllToAll(), "inhibitory", 1.0, 3 * dt)], dt, "one")
    ev = make_events(np.zeros(len(steps), int), np.zeros(len(steps), int), np.array(steps) * dt * 1000,
                     np.ones(len(steps), int))
    want_v, want_spikes = _hand({s + 1: 3.0 for s in steps}, {s + 3: 1.0 for s in steps}, 80, dt)
    rec = compile(g, "reference", record_v=["cell"]).run(ev, 80 * dt)
    np.testing.assert_array_equal(rec.v["cell"][:, 0], want_v)
    assert list(rec.spikes["cell"][0]) == want_spikes and len(want_spikes) >= 1
    for target in ("torch", "brian2"):
        got = compile(g, target, record_v=["cell"]).run(ev, 80 * dt)
        np.testing.assert_array_equal(got.v["cell"][:, 0], want_v)


def test_one_input_gives_the_alpha_shape_at_spynnakers_scale():
    """One input w: the C's steps give lin = 0 in the input's step (1 - 1/exp = 0 there), then lin = n w dt/tau^2
    and exp = decay^n n steps later: the current w (dt/tau^2) n exp(-n dt/tau), PyNN's alpha t/tau^2 e^(-t/tau)
    sampled at t = n dt, peaking at w / (e tau) at t = tau (NEST's alpha peaks at w)."""
    dt, tau, w = 0.1, 2.0, 1.0
    c = AlphaLIF(tau_syn_E=tau).constants(dt)
    from backends.reference.semantics import Neurons

    n = Neurons(1, c, "AlphaLIF", ("excitatory", "inhibitory"))
    currents = []
    for step in range(80):
        n.update({"excitatory": np.array([w if step == 0 else 0.0])})
        currents.append(n.I["excitatory"][0])
    want = [w * dt / tau**2 * k * math.exp(-k * dt / tau) for k in range(80)]
    np.testing.assert_allclose(currents, want, rtol=1e-12)
    np.testing.assert_allclose(max(currents), w / (math.e * tau), rtol=1e-9)
    assert np.argmax(currents) == round(tau / dt)


def test_defaults_and_names_are_spynnakers():
    from spynnaker.pyNN.models.neuron.builds.if_curr_alpha import IFCurrAlpha

    params, initial = pynn_parameters(Population("n", (3,), AlphaLIF()))
    theirs = IFCurrAlpha.default_parameters
    assert params == {k: theirs[k] for k in params} and set(params) | {"exc_response", "exc_exp_response",
                                                                       "inh_response", "inh_exp_response"} >= set(theirs)
    assert initial == {"v": IFCurrAlpha.default_initial_values["v"]}


def test_the_front_end_offers_it_in_the_spynnaker_dialect_only():
    import snn_compile.pynn as sim
    from pynn_io import Refused

    for dialect in ("spynnaker", "pynn"):
        sim.setup(timestep=1.0, dialect=dialect)
        src = sim.Population(1, sim.SpikeSourceArray(spike_times=[2.0]))
        cell = sim.Population(1, sim.IF_curr_alpha(tau_syn_E=2.0))
        sim.Projection(src, cell, sim.AllToAllConnector(), sim.StaticSynapse(weight=0.5))
        cell.record("spikes")
        if dialect == "pynn":
            with pytest.raises(Refused, match="alpha current of one input peaks at its weight"):
                sim.run(10.0)
        else:
            sim.run(10.0)
    sim.setup(timestep=1.0, dialect="pynn")  # without synapses it is the LIF both agree on: offered
    cell = sim.Population(1, sim.IF_curr_alpha(i_offset=2.0))
    cell.record("spikes")
    sim.run(30.0)
    assert len(cell.get_data().segments[0].spiketrains[0]) > 0
