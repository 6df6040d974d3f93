"""Each conformance case exercises what its description says: the rule it was built for is really in the
graph and really happens in the reference run. A case that drifts (a weight that no longer reaches the
threshold, an interval missing, a current that never flushes) would still pass on every target while
testing nothing; these tests say which claim broke. Expectations are worked out by hand from the case's
description, DESIGN.md's step rules and the models' published parameters."""

import math

import numpy as np
import pytest

from snn_graph import CONNECTORS
from snn_graph.models import FLUSH_THRESHOLD, LATCH_THRESHOLD

from backends import compile
from backends.conformance import CASES, noise

CASE = {c.name: c for c in CASES}


def build(name):
    return CASE[name].build()


def run(name, **options):
    graph, events, duration = build(name)
    return graph, compile(graph, "reference", **options).run(events, duration)


def steps_of(events, dt):
    return (events["t"] // int(round(dt * 1000))).astype(int)


def test_the_cases_together_use_every_connector_and_every_model():
    connectors, models = set(), set()
    for case in CASES:
        graph = case.build()[0]
        connectors |= {type(p.connector).kind for p in graph.projections}
        models |= {p.model.kind for p in graph.populations.values()}
    assert connectors == set(CONNECTORS)
    assert models == {"SpikeSource", "LIF", "DeltaLIF", "CondLIF", "AlphaLIF", "TDE", "Izhikevich"}


def test_every_connector_has_its_loop_its_bias_and_per_synapse_delays():
    graph, events, duration = build("every_connector")
    kinds = {type(p.connector).kind for p in graph.projections}
    assert kinds == set(CONNECTORS) - {"Sparse"}  # Sparse is delta_channels_sparse's
    by = {(p.pre, p.post): p for p in graph.projections}
    assert graph.populations["mix"].model.kind == "LIF" and graph.populations["tde"].model.kind == "TDE"
    assert ("mix", "tde") in by and by[("tde", "mix")].recurrent  # the LIF <-> TDE loop
    assert {p.receptor for p in graph.projections if p.post == "tde"} == {"facilitation", "trigger", "inhibitory"}
    delays = {row[3] for row in next(p for p in graph.projections if type(p.connector).kind == "FromList").connector.connections}
    assert len(delays) >= 3  # delays that differ synapse by synapse
    assert not [p for p in graph.projections if p.post == "bias"]  # driven by its bias alone
    bias = graph.populations["bias"].model
    assert bias.i_offset * bias.tau_m / bias.cm + bias.v_rest > bias.v_thresh  # 0.3 nA x 40 MOhm: 2 mV over
    assert events["t"].max() < duration * 1000 and set(np.unique(events["p"])) == {0, 1}  # both polarities


def test_tde_latch_pairs_every_interval_and_its_second_trigger_finds_the_latch_held():
    graph, ev, duration = build("tde_latch")
    fac, trig = steps_of(ev["fac"], 1.0), steps_of(ev["trig"], 1.0)
    n = graph.populations["tde"].size
    delay = {p.pre: p.delay for p in graph.projections if p.post == "tde"}
    assert (delay["fac"], delay["trig"]) == (1.0, 2.0)
    for k in range(n):
        f = np.sort(fac[ev["fac"]["x"] == k])
        t = np.sort(trig[ev["trig"]["x"] == k])
        assert list(f) == [10, 60, 140]
        assert list(t - np.repeat(f, 2)) == [k - 6, k - 2] * 3  # the interval, then a second trigger 4 later
    c = graph.populations["tde"].constants(graph.dt)
    w = next(p.weight for p in graph.projections if p.pre == "trig" and p.post == "tde")
    held = w * c.init["trigger"] * c.decay["trigger"] ** 4  # the first trigger's current when the second lands
    assert held >= LATCH_THRESHOLD  # still latched: the second trigger must not recapture
    # from the second pair's last trigger (at most step 60 + 12 + 4 + 2) the current is below the latch by 140
    assert w * c.init["trigger"] * c.decay["trigger"] ** (140 - (60 + 16 + 2)) < LATCH_THRESHOLD


def test_tde_latch_re_arms_after_the_flush_and_its_inhibition_changes_the_even_neurons_only():
    graph, rec = run("tde_latch")
    t, i = rec.spikes["tde"]
    late = np.unique(i[t >= 140])
    assert set(late) >= set(range(6, 19))  # the third pair, after the flush, fires again where the facilitation led
    t2, i2 = rec.spikes["tde_inh"]
    for k in range(graph.populations["tde"].size):
        a, b = t[i == k], t2[i2 == k]
        if k % 2:
            assert np.array_equal(a, b), k  # no inhibition on odd neurons: the same spikes
    changed = [k for k in range(0, 19, 2) if not np.array_equal(t[i == k], t2[i2 == k])]
    assert len(changed) >= 2, changed  # the third receptor moves spikes (of neurons 10 and 16)


@pytest.mark.parametrize("refrac, interval", [(0.0, 1), (1.5, 3), (3.0, 4)])
def test_bursts_at_full_drive_fire_once_per_refractory_period(refrac, interval):
    """At 40 nA x 40 MOhm the membrane crosses threshold in one step from reset, so the spike train is the
    refractory period: a spike every step at 0, every 3rd at 1.5 ms (ceil: 2 steps), every 4th at 3 ms."""
    graph, rec = run("bursts_refractory")
    k = (0.0, 1.5, 3.0).index(refrac)
    name = f"r{k}_3"
    m = graph.populations[name].model
    assert (m.tau_refrac, m.i_offset) == (refrac, 40.0)
    t, i = rec.spikes[name]
    for neuron in range(2):
        assert set(np.diff(t[i == neuron])) == {interval}
        assert t[i == neuron][0] == 0  # reset = rest: the first step already crosses


def test_bursts_range_from_a_slow_crossing_to_a_spike_every_step():
    """Without refractoriness a LIF from reset fires again next step iff I R (1 - exp(-dt/tau_m)) >= v_thresh -
    v_reset (2.63 nA here): of the case's four biases only 40 nA does; every one of them crosses in the end
    (I R + v_rest over v_thresh)."""
    graph, rec = run("bursts_refractory")
    every = []
    for j in range(4):
        m = graph.populations[f"r0_{j}"].model
        need = (m.v_thresh - m.v_reset) / (m.tau_m / m.cm * (1 - math.exp(-graph.dt / m.tau_m)))
        every.append(m.i_offset >= need)
    assert every == [False, False, False, True]  # 0.3999, 0.4001 and 2 below 2.63 nA, 40 above
    for j in range(4):
        m = graph.populations[f"r0_{j}"].model
        assert m.i_offset * m.tau_m / m.cm + m.v_rest > m.v_thresh
        assert len(rec.spikes[f"r0_{j}"][0]) >= 2 * 10  # both neurons fire again and again


def test_the_long_refractory_period_is_counted_down_at_rest():
    """tau_refrac 30 ms at dt 1: after a spike at s the first step that may fire is s + 31. Kicks come 30 to 33
    steps after the spikes; a kick landing on s + 31 fires at once, one on s + 30 is lost."""
    graph, rec = run("bursts_refractory")
    assert graph.populations["long_refrac"].constants(graph.dt).T_refract == 30
    t = rec.spikes["long_refrac"][0]
    spikes = np.unique(t)
    assert (np.diff(spikes) >= 31).all()
    assert 31 in set(np.diff(spikes))  # a kick on the first free step fires


def test_flush_delays_runs_at_half_a_millisecond_with_delays_of_1_to_32_steps_and_currents_that_flush():
    graph, ev, duration = build("flush_delays")
    assert graph.dt == 0.5
    rows = next(p for p in graph.projections if type(p.connector).kind == "FromList").connector.connections
    steps = {int(round(r[3] / graph.dt)) for r in rows}
    assert min(steps) == 1 and max(steps) == 32 and len(steps) > 16  # 0.5 ms to 16 ms, most of them
    assert max(r[2] for r in rows) < 1e-3  # tiny weights
    rec = compile(graph, "reference", record_syn=("slow",)).run(ev, duration)
    assert ev["t"].max() < 100_000 and duration == 500.0  # input for 100 ms, then 400 ms of silence
    for receptor in (0, 1):
        current = rec.syn["slow"][:, receptor, :]
        nonzero = current[current != 0]
        assert len(nonzero) and np.abs(nonzero).min() >= FLUSH_THRESHOLD  # nothing under one unit outlives a step
        flushed = (current[:-1] != 0) & (current[1:] == 0)
        assert (flushed.sum(axis=0) >= 1).all(), receptor  # every neuron's current decays to the flush, cut to 0
    t = rec.spikes["slow"][0]
    assert t.max() * graph.dt > 200  # the membrane still fires on the decaying currents, long after the input
    cell = graph.populations["slow"].model
    assert cell.v_thresh - cell.v_rest == pytest.approx(0.01) and cell.i_offset == 0  # at rest, just under
    silent = np.flatnonzero(rec.syn["slow"].any(axis=(1, 2)))[-1] + 1  # the first step with every current at 0
    assert t.max() < silent  # once the currents are flushed, nothing drives it over: no spike


def test_delta_channels_sparse_has_its_jumps_channels_delays_and_loop():
    graph, ev, duration = build("delta_channels_sparse")
    src = graph.populations["input"]
    assert src.model.polarity == "channels" and src.shape[0] == 2
    sparse = [p for p in graph.projections if type(p.connector).kind == "Sparse"]
    assert len(sparse) == 2 and {p.receptor for p in sparse} == {"excitatory", "inhibitory"}
    delays = sparse[1].connector.delay
    assert delays is not None and len(np.unique(delays)) >= 3  # per-synapse delays
    assert {graph.populations[p].model.kind for p in ("a", "c")} == {"DeltaLIF"}
    assert any(p.recurrent and p.pre == "c" and p.post == "a" for p in graph.projections)
    assert set(np.unique(ev["p"])) == {0, 1}  # both channels get events


def test_izhikevich_regimes_are_izhikevichs_published_parameters():
    """Izhikevich (2003), Fig. 2: RS (0.02, 0.2, -65, 8), IB (0.02, 0.2, -55, 4), CH (0.02, 0.2, -50, 2),
    FS (0.1, 0.2, -65, 2), LTS (0.02, 0.25, -65, 2)."""
    graph = build("izhikevich_regimes")[0]
    paper = {"rs": (0.02, 0.2, -65.0, 8.0), "ib": (0.02, 0.2, -55.0, 4.0), "ch": (0.02, 0.2, -50.0, 2.0),
             "fs": (0.1, 0.2, -65.0, 2.0), "lts": (0.02, 0.25, -65.0, 2.0)}
    for name, abcd in paper.items():
        m = graph.populations[name].model
        assert (m.a, m.b, m.c, m.d) == abcd, name
    receptors = {(p.post, p.receptor) for p in graph.projections}
    assert all((name, r) in receptors for name in paper for r in ("excitatory", "inhibitory"))


def test_izhikevich_bursts_make_the_long_step_after_a_spike():
    """A burst is spikes a few steps apart; each step after a spike is 1.85 dt, so the chattering cells show
    inter-spike intervals of 2 to 5 steps."""
    graph, rec = run("izhikevich_regimes")
    t, i = rec.spikes["ch"]
    gaps = np.concatenate([np.diff(t[i == k]) for k in range(3)])
    assert ((gaps >= 2) & (gaps <= 5)).sum() >= 3


def test_initial_state_starts_from_below_rest_to_over_threshold():
    graph, rec = run("initial_state")
    lif = graph.populations["lif"]
    v = np.asarray(lif.initial["v"])
    assert v.min() < lif.model.v_rest and v.max() >= lif.model.v_thresh and len(np.unique(v)) == len(v)
    t, i = rec.spikes["lif"]
    assert set(i[t == 0]) == set(np.flatnonzero(v >= lif.model.v_thresh))  # over threshold: a spike in step 0
    firsts = [t[i == k].min() for k in range(lif.size) if (i == k).any()]
    assert len(set(firsts)) >= 4  # the starts show in when each neuron first fires
    izh = graph.populations["izh"]
    assert len(set(izh.initial["v"])) == 4 and len(set(izh.initial["u"])) == 4
    tde = graph.populations["tde"]
    assert np.ptp(tde.initial["v"]) > 10


def test_conductances_start_below_the_inhibitory_reversal():
    """Below e_rev_I an inhibitory conductance depolarises: one neuron starts there (-85 mV < -80 mV)."""
    graph, rec = run("conductances")
    cond = graph.populations["cond"]
    v = np.asarray(cond.initial["v"])
    assert (v < cond.model.e_rev_I).any() and (v > cond.model.e_rev_I).any()
    assert cond.model.tau_refrac > 0 and cond.model.i_offset > 0
    assert any(p.recurrent and p.post == "cond" and p.receptor == "inhibitory" for p in graph.projections)


def test_injected_currents_switch_on_off_negative_summed_and_every_step():
    graph, ev, duration = build("injected_currents")
    cur = {c.name: c for c in graph.currents}
    assert {graph.populations[c.population].model.kind for c in graph.currents} == {"LIF", "TDE", "Izhikevich",
                                                                                   "CondLIF"}
    amps = np.concatenate([np.asarray(c.amplitudes, dtype=float) for c in graph.currents])
    assert (amps < 0).any()  # negative
    assert any(np.asarray(c.amplitudes)[-1] == 0 and np.asarray(c.amplitudes)[0] != 0 for c in graph.currents)  # off
    ac = cur["ac"]
    assert set(np.diff(np.asarray(ac.steps))) == {1} and len(set(np.round(ac.amplitudes, 6))) > 20  # every step
    both = set(cur["dc"].neurons) & set(cur["steps"].neurons)
    assert both == {1}  # summed where two reach one neuron: dc is on over steps 20-60, steps from 30
    assert graph.populations["lif"].model.i_offset > 0  # over a bias


def test_alpha_synapses_take_bursts_on_both_receptors_at_half_a_millisecond():
    graph, ev, duration = build("alpha_synapses")
    assert graph.dt == 0.5
    assert {p.receptor for p in graph.projections if p.post == "alpha"} == {"excitatory", "inhibitory"}
    steps = np.sort(steps_of(ev, graph.dt))
    # a burst: a second input while the first's exponential term is still far from its flush (within 2 tau)
    tau = graph.populations["alpha"].model.tau_syn_E
    assert (np.diff(steps) * graph.dt < 2 * tau).sum() >= 5


def test_exact_threshold_bias_lands_the_membrane_on_the_threshold_exactly():
    """2.5 nA x (1 ms / 0.25 nF = 4 MOhm) = 10 mV over -60 mV is -50 mV, the threshold, in floating point
    too; with tau_m = dt the closed form's factor is exp(-1)."""
    graph = build("exact_threshold")[0]
    for name in ("lif", "tde", "cond", "delta"):
        pop = graph.populations[name]
        m = pop.model
        assert m.i_offset * (m.tau_m / m.cm) + m.v_rest == m.v_thresh, name
        assert m.tau_m == graph.dt
        assert list(pop.initial["v"]) == [m.v_thresh, m.v_thresh - 1e-9]


def test_noise_is_poisson_at_its_rate_over_the_sensor():
    """noise(rate, duration, w, h): rate x w x h x duration events on average, spread over every pixel, both
    polarities, sorted in time, inside the duration."""
    ev = noise(200.0, 500.0, 4, 5, 1)
    expected = 200.0 * 20 * 0.5  # 2,000
    assert abs(len(ev) - expected) < 4 * math.sqrt(expected)
    assert set(ev["x"]) == set(range(4)) and set(ev["y"]) == set(range(5)) and set(ev["p"]) == {0, 1}
    assert (np.diff(ev["t"].astype(np.int64)) >= 0).all() and ev["t"].max() < 500_000
    assert not np.array_equal(noise(200.0, 500.0, 4, 5, 2)["x"], ev["x"])  # the seed draws another stream


@pytest.mark.parametrize("case", [c.name for c in CASES])
def test_each_case_is_the_same_graph_and_input_every_time_it_is_built(case):
    """A failure on a target must reproduce: every weight, delay and event of a case comes from a fixed seed."""
    (g1, ev1, d1), (g2, ev2, d2) = build(case), build(case)
    per_source = (ev1, ev2) if isinstance(ev1, dict) else ({"": ev1}, {"": ev2})  # one stream per source, or one
    assert d1 == d2 and list(per_source[0]) == list(per_source[1])
    assert all(np.array_equal(per_source[0][k], per_source[1][k]) for k in per_source[0])
    assert list(g1.populations) == list(g2.populations)
    for p1, p2 in zip(g1.projections, g2.projections, strict=True):
        s1, s2 = g1.expand(p1), g2.expand(p2)
        assert all(np.array_equal(getattr(s1, f), getattr(s2, f)) for f in ("pre", "post", "weight", "delay"))
