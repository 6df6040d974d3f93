"""The reference simulator against the discrete-time rules of DESIGN.md."""

import math

import numpy as np
import pytest

from backends.reference import ReferenceProgram
from conftest import events_at
from snn_graph import (FLUSH_THRESHOLD, LATCH_THRESHOLD, LIF, Graph, InputError, OneToOne, Population,
                       Projection, Recording, SpikeSource, make_events)


def test_constants_follow_the_board_formulas():
    c = LIF(tau_m=10.0, cm=0.25, tau_syn_E=5.0, tau_syn_I=20.0, tau_refrac=1.5).constants(1.0)
    assert c.decay["excitatory"] == math.exp(-1 / 5)
    assert c.init["excitatory"] == 5.0 * (1 - math.exp(-1 / 5))
    assert c.exp_tc == math.exp(-0.1) and c.R == 40.0 and c.T_refract == 2
    assert LIF(tau_refrac=1.0).constants(1.0).T_refract == 1
    assert LATCH_THRESHOLD == 0.001007080078125 and FLUSH_THRESHOLD == 2**-15


def test_refractory_steps_are_the_ceiling_of_tau_refrac_over_dt_at_dt_0_1():
    """DESIGN.md: T_refract = ceil(tau_refrac / dt). 1.1 / 0.1 is 11.000000000000002 in floats: 11 steps, not
    12; 0.25 ms is two and a half steps: 3 (a refractory period is never cut short); 2 ms, 20."""
    from snn_graph import DeltaLIF

    for model in (LIF, DeltaLIF):
        assert [model(tau_refrac=t).constants(0.1).T_refract for t in (1.1, 0.25, 2.0, 0.0)] == [11, 3, 20, 0], model


def test_lif_with_constant_current_fires_when_the_closed_form_says():
    tau, theta, v_rest, v_reset, T = 10.0, -50.0, -60.0, -70.0, 2
    lif = LIF(tau_m=tau, cm=0.25, v_rest=v_rest, v_reset=v_reset, v_thresh=theta, tau_refrac=2.0, i_offset=0.3)
    g = Graph({"n": Population("n", (1,), lif)}, [])
    rec = ReferenceProgram(g).run(None, 200)
    alpha = 0.3 * (tau / 0.25) + v_rest  # -48 mV
    # v after k updates from v0: alpha - exp(-k/tau) (alpha - v0); first k with v >= theta
    k_first = math.ceil(tau * math.log((alpha - v_rest) / (alpha - theta)))  # 18 updates: steps 0..17
    k_next = math.ceil(tau * math.log((alpha - v_reset) / (alpha - theta)))  # 24 updates after reset
    period = T + k_next  # T frozen steps, then the climb
    want = [k_first - 1 + n * period for n in range(10) if k_first - 1 + n * period < 200]
    assert rec.times("n").tolist() == want == [17, 43, 69, 95, 121, 147, 173, 199]


@pytest.mark.parametrize("target", ["reference", "torch"])
def test_v_exactly_at_threshold_spikes_and_a_silent_population_records_integers(target):
    """v >= v_thresh spikes (not v > v_thresh): with i_offset = (v_thresh - v_rest) / R the fixed point
    alpha is exactly v_thresh (0.25 * 40 - 60 = -50, all exact in binary), and v_init = v_thresh stays
    there, so the first update leaves v == v_thresh. A population that never spikes (its fixed point
    is 0.1 * 40 - 60 = -56 mV) still records int64."""
    from backends import compile

    lif = LIF(tau_m=10.0, cm=0.25, v_rest=-60.0, v_reset=-70.0, v_thresh=-50.0, tau_refrac=1.0, i_offset=0.25,
              v_init=-50.0)
    quiet = LIF(tau_m=10.0, cm=0.25, v_rest=-60.0, v_reset=-70.0, v_thresh=-50.0, tau_refrac=1.0, i_offset=0.1)
    g = Graph({"n": Population("n", (1,), lif), "q": Population("q", (2,), quiet)}, [])
    rec = compile(g, target).run(None, 20)
    assert rec.times("n")[0] == 0
    assert rec.times("q").dtype == np.int64 and rec.indices("q").dtype == np.int64 and len(rec.times("q")) == 0


def run_pair(graph, fac_step, trig_step, duration=200):
    ev = {"fac": events_at([(fac_step, 0)]), "trig": events_at([(trig_step, 0)])}
    return ReferenceProgram(graph).run(ev, duration)


def test_tde_spike_count_falls_with_the_facilitation_trigger_interval(sources_to_tde):
    g = sources_to_tde()
    counts = [len(run_pair(g, 10, 10 + dt).times("tde")) for dt in range(0, 60, 2)]
    assert counts[0] > 0
    assert all(a >= b for a, b in zip(counts, counts[1:])), counts
    assert counts[0] > counts[-1]
    # trigger first: nothing, whatever the interval
    assert all(len(run_pair(g, 10 + dt, 10).times("tde")) == 0 for dt in (1, 3, 10, 30))


def step_states(graph, events, n):
    """TDE state after each of n one-step packages."""
    prog = ReferenceProgram(graph)
    tde = prog.neurons["tde"]
    m, fac, trig, spikes = [], [], [], []
    for t in range(n):
        ev = {k: e[(e["t"] >= t * 1000) & (e["t"] < (t + 1) * 1000)] for k, e in events.items()}
        rec = prog.step(ev, 1.0)
        m.append(tde.m[0]), fac.append(tde.I["facilitation"][0]), trig.append(tde.I["trigger"][0])
        spikes.append(len(rec.times("tde")))
    return np.array(m), np.array(fac), np.array(trig), np.array(spikes)


def test_latch_does_not_recapture_while_the_trigger_current_is_nonzero(sources_to_tde):
    g = sources_to_tde()
    # pair 1: fac at 0, trig at 5; pair 2 (a fresh, larger facilitation): fac at 20, trig at 22
    ev = {"fac": events_at([(0, 0), (20, 0)]), "trig": events_at([(5, 0), (22, 0)])}
    m, fac, trig, _ = step_states(g, ev, 60)
    latched = m[6]  # trigger arrives at step 6 (delay 1)
    assert latched > 0
    assert fac[23] > latched  # the new facilitation is larger ...
    assert np.all(m[6:60] == latched)  # ... but the latch keeps the first value
    assert np.all(trig[6:60] >= LATCH_THRESHOLD)


def test_tde_is_deaf_until_the_flush_zeroes_the_trigger_then_rearms(sources_to_tde):
    g = sources_to_tde()
    # One trigger of weight 0.2 (tau 20): >= 0.001 for 106 steps, nonzero for 70 more (derived below): the
    # first trigger (arriving at step 3) is nonzero through step 177, so a pair at 150 meets a deaf TDE and
    # one at 260 a re-armed one.
    fac_then_trig = lambda t: ([(t, 0)], [(t + 2, 0)])  # noqa: E731
    for start, fires in ((150, False), (260, True)):
        f0, t0 = fac_then_trig(0)
        f1, t1 = fac_then_trig(start)
        ev = {"fac": events_at(f0 + f1), "trig": events_at(t0 + t1)}
        m, _, trig, spikes = step_states(g, ev, start + 60)
        assert spikes[:100].sum() > 0  # the first pair fires
        second = spikes[start:].sum()
        assert (second > 0) == fires, (start, second)
    # and the phase boundaries are where the flush and the latch threshold put them. Expected, from
    # the models.py update in plain floats: the trigger spike (step 2, delay 1) arrives at step 3 and
    # adds I0 = w * init = 0.2 * 20 (1 - exp(-1/20)) = 0.1951; the traces are taken after each step's
    # decay, I0 d^k (d = exp(-1/20), k = 1, 2, ...), and flushed to 0 once below 2^-15. Closed form:
    # k <= 20 ln(I0 / 0.001007) = 105.3 stay >= the latch threshold (the latch sees the peak plus these
    # 105: 106 steps), k <= 20 ln(I0 2^15) = 175.3 stay nonzero: 70 nonzero values below the threshold.
    d = math.exp(-1 / 20)
    i0 = 0.2 * 20 * (1 - d)
    x, n_above, n_below = i0 * d, 0, 0
    while x >= LATCH_THRESHOLD:
        n_above, x = n_above + 1, x * d
    while x >= FLUSH_THRESHOLD:
        n_below, x = n_below + 1, x * d
    assert (n_above, n_below) == (math.floor(20 * math.log(i0 / LATCH_THRESHOLD)),
                                  math.floor(20 * math.log(i0 / FLUSH_THRESHOLD)) - n_above) == (105, 70)
    ev = {"fac": events_at([(0, 0)]), "trig": events_at([(2, 0)])}
    _, _, trig, _ = step_states(g, ev, 200)
    above = np.flatnonzero(trig >= LATCH_THRESHOLD)
    nonzero = np.flatnonzero(trig != 0)
    assert above.tolist() == list(range(3, 3 + n_above))  # contiguous from the arrival step
    assert nonzero.tolist() == list(range(3, 3 + n_above + n_below))  # then exactly 0 (the flush)
    assert trig[3] == pytest.approx(i0 * d, rel=1e-12)


@pytest.mark.parametrize("delay", [1, 2, 5])
def test_delays_shift_spikes_by_exactly_their_steps(delay):
    pops = {"src": Population("src", (3,), SpikeSource()),
            "out": Population("out", (3,), LIF(tau_m=10.0, cm=0.25, v_rest=-60.0, v_reset=-70.0,
                                               v_thresh=-50.0, tau_syn_E=5.0, tau_refrac=1.0))}
    g = Graph(pops, [Projection("src", "out", OneToOne(), "excitatory", 5.0, float(delay))])
    ev = events_at([(3, 0), (10, 1), (11, 2), (40, 0)])
    rec = ReferenceProgram(g).run(ev, 80)
    base = Graph(pops, [Projection("src", "out", OneToOne(), "excitatory", 5.0, 1.0)])
    rec1 = ReferenceProgram(base).run(ev, 80)
    assert len(rec1.times("out")) >= 4
    assert rec.times("out").tolist() == (rec1.times("out") + delay - 1).tolist()
    assert rec.indices("out").tolist() == rec1.indices("out").tolist()
    assert rec1.times("out")[0] >= 3 + 1  # a spike at step t arrives at t + delay


def test_input_events_become_at_most_one_spike_per_pixel_and_step():
    src = Population("input", (2, 4), SpikeSource(polarity="positive"))
    g = Graph({"input": src}, [])
    ev = make_events([1, 1, 1, 3, 2], [0, 0, 0, 1, 1], [100, 900, 1500, 200, 300], [1, 1, 1, 1, 0])
    rec = ReferenceProgram(g).run(ev, 5)
    # (1,0) twice in step 0 -> one spike; (1,0) in step 1; (3,1) -> index 7; the OFF event is dropped
    assert list(zip(rec.times("input").tolist(), rec.indices("input").tolist())) == [(0, 1), (0, 7), (1, 1)]


def test_bad_input_is_refused_clearly():
    g = Graph({"input": Population("input", (4, 4), SpikeSource())}, [])
    prog = ReferenceProgram(g)
    with pytest.raises(InputError, match=r"outside population 'input' of 4x4"):
        prog.run(make_events([5], [0], [0], [1]), 10)
    with pytest.raises(InputError, match="outside the package"):
        prog.step(make_events([1], [0], [20_000], [1]), 10)
    with pytest.warns(UserWarning, match="1 events at or after 10 ms"):
        assert len(prog.run(make_events([1, 2], [0, 0], [500, 20_000], [1, 1]), 10).times("input")) == 1
    with pytest.raises(InputError, match="lacks field"):
        prog.run(np.zeros(3, dtype=[("x", int), ("y", int)]), 10)
    with pytest.raises(InputError, match="structured numpy array"):
        prog.run("events.npy", 10)
    with pytest.raises(InputError, match="runs 1 stream"):
        prog.run([make_events([1], [0], [0], [1])] * 2, 10)


def test_recording_round_trips_through_npz(tmp_path):
    rec = Recording(1.0, 0, 10, {"a": (np.array([1, 2]), np.array([0, 3])), "b": (np.zeros(0, int), np.zeros(0, int))})
    rec.to_npz(tmp_path / "r.npz")
    back = Recording.from_npz(tmp_path / "r.npz")
    assert back.same_spikes(rec) and back.n_steps == 10


def test_the_numpy_only_step_rules_use_the_irs_constants():
    """backends/reference/semantics.py cannot import snn_graph (it runs in the Lava interpreter too)."""
    from backends.reference import semantics
    from snn_graph.models import FLUSH_THRESHOLD, LATCH_THRESHOLD

    assert semantics.FLUSH_THRESHOLD == FLUSH_THRESHOLD and semantics.LATCH_THRESHOLD == LATCH_THRESHOLD
    assert "import snn_graph" not in open(semantics.__file__).read()


def test_the_fixed_point_reference_starts_each_neuron_at_its_own_initial_v_in_integer_state():
    """``initial: {v: [...]}`` holds on the board too: of two LIF neurons with no input, the one started above
    threshold (-45 mV against -50) fires in the first step and the one started at rest never does. The
    state is s16.15 bits, integers: the membrane, the refractory count and the multiplier."""
    from snn_graph import loads

    g = loads("""
        populations:
          src: {shape: [1], model: SpikeSource}
          cells: {shape: [2], model: LIF, params: {v_thresh: -50.0, v_rest: -65.0}, initial: {v: [-45.0, -65.0]}}
        projections:
          - {pre: src, post: cells, connector: {type: AllToAll}, weight: 0.0}
        """)
    prog = ReferenceProgram(g, precision="fixed")
    rec = prog.run(make_events([], [], [], []), 5.0)
    assert rec.indices("cells").tolist() == [0] and rec.times("cells").tolist() == [0]
    cells = prog.neurons["cells"]
    for name in ("v_bits", "refract", "m"):
        assert getattr(cells, name).dtype == np.int64, name


def test_kdivk_divides_accum_bits_as_the_boards_udiv64():
    """maths-util.h's kdivk: one ulp over one ulp is 1.0 (2^15 bits), 3.5 / 0.5 is 7.0; a zero divisor traps."""
    from backends.reference import fixed_point as fp

    assert fp.kdivk(1, 1) == 1 << 15
    assert fp.kdivk(fp.s1615(3.5), fp.s1615(0.5)) == fp.s1615(7.0)
    with pytest.raises(ZeroDivisionError):
        fp.kdivk(fp.s1615(1.0), 0)


def test_the_accum_multiply_of_words_held_in_int32_arrays_is_done_in_64_bits():
    """accum x accum on the board multiplies in 64 bits, then shifts and keeps 32: (2^30 x 2^16) >> 15 is
    2^31, which wraps to -2^31, whether the words come as Python ints or in int32 arrays (as read from a
    file); int32 arithmetic would have wrapped the product itself to 0."""
    from backends.reference import fixed_point as fp

    assert fp.mul(2**30, 2**16) == -2**31
    a = np.array([2**30, -2**30, 3], dtype=np.int32)
    got = fp.mul(a, 2**16)
    assert got.tolist() == [-2**31, -2**31, 6]
    assert fp.mul(2**16, a).tolist() == [-2**31, -2**31, 6]


def test_a_model_without_a_rule_is_refused_with_where_to_add_one():
    """A model the step rules do not know: the reference names the population, the model and the table to extend
    (in RULES' order); the numpy rules' own lookup, which the Lava process uses, says the same."""
    from dataclasses import dataclass
    from typing import ClassVar

    from backends.reference import semantics
    from snn_graph import GraphError

    @dataclass(frozen=True)
    class Mystery(LIF):
        kind: ClassVar[str] = "Mystery"

    graph = Graph({"input": Population("input", (2,), SpikeSource()), "m": Population("m", (2,), Mystery())},
                  [Projection("input", "m", OneToOne(), "excitatory", 1.0, 1.0)], 1.0, "x")
    with pytest.raises(GraphError) as e:
        ReferenceProgram(graph)
    assert (e.value.what, e.value.fix) == (
        "population 'm': model 'Mystery' has no rule in the reference",
        "add its step to RULES in backends/reference/semantics.py (known: LIF, DeltaLIF, CondLIF, AlphaLIF, TDE, "
        "Izhikevich)")
    with pytest.raises(ValueError) as e:
        semantics.rule("Mystery")
    assert str(e.value) == ("model 'Mystery' has no rule in backends/reference/semantics.py (RULES: LIF, DeltaLIF, "
                            "CondLIF, AlphaLIF, TDE, Izhikevich): add its step there first")


@pytest.mark.parametrize("packages", [[2100.0], [700.0, 700.0, 700.0], [1023.0, 2.0, 1075.0]])
def test_injected_currents_hold_across_the_references_blocks_and_packages(packages):
    """The reference expands injected currents 1,024 steps at a time; a current that changes around step 1,024,
    in one run or in packages cut elsewhere, drives the membrane exactly as the closed form by hand: each step
    alpha = I R + v_rest, v <- alpha - exp(-dt/tau_m) (alpha - v), I the amplitude last switched on (0 before)."""
    from snn_graph import StepCurrent

    lif = LIF(cm=0.25, tau_m=10.0, v_rest=-60.0, v_reset=-70.0, v_thresh=-50.0)
    steps, amps = [5, 1020, 1024, 1025, 2047, 2048], [0.05, 0.1, 0.2, -0.05, 0.15, 0.0]
    graph = Graph({"input": Population("input", (1,), SpikeSource()), "cells": Population("cells", (2,), lif)}, [],
                  1.0, "blocks", metadata={"allow_unreached": True},
                  currents=[StepCurrent("cells", steps, amps, neurons=[0])])
    prog = ReferenceProgram(graph, record_v=("cells",))
    prog.reset()
    empty = make_events([], [], [], [])
    v = np.concatenate([prog.step(empty, d).v["cells"] for d in packages])
    R, e = 10.0 / 0.25, math.exp(-1.0 / 10.0)
    expect, x = [], -60.0
    for t in range(2100):
        i = amps[max(k for k in range(len(steps)) if steps[k] <= t)] if t >= steps[0] else 0.0
        alpha = i * R + -60.0
        x = alpha - e * (alpha - x)
        expect.append(x)
    assert v.shape == (2100, 2)
    np.testing.assert_allclose(v[:, 0], expect, rtol=0, atol=1e-12)
    assert (v[:, 1] == -60.0).all()  # the current reaches neuron 0 only


def test_the_references_refusals_say_what_and_how_word_for_word():
    """An unknown precision; the fixed-point prediction of a graph with injected currents, or with its synapses
    recorded: each refused with its own words and fix, before anything runs."""
    from snn_graph import GraphError, StepCurrent

    cells = Population("cells", (2,), LIF())
    plain = Graph({"input": Population("input", (2,), SpikeSource()), "cells": cells},
                  [Projection("input", "cells", OneToOne(), "excitatory", 1.0, 1.0)], 1.0, "x")
    cases = [
        (dict(precision="float32"), plain, "unknown precision 'float32' of the reference",
         "use float64 (the specification) or fixed (sPyNNaker's S16.15 arithmetic)"),
        (dict(precision="fixed"), Graph(plain.populations, plain.projections, 1.0, "x",
                                        currents=[StepCurrent("cells", [1], [0.1], name="dc")]),
         "current 'dc': the fixed-point prediction has no current sources (the board's current_source_*.h are not "
         "modelled)", "run it with precision float64"),
        (dict(precision="fixed", record_syn=("cells",)), plain, "recording the synapses is offered at precision "
         "float64 (the fixed-point state is the board's words)", "record spikes and v, or run with precision float64"),
    ]
    for options, graph, what, fix in cases:
        with pytest.raises(GraphError) as e:
            ReferenceProgram(graph, **options)
        assert (e.value.what, e.value.fix) == (what, fix), options


def test_the_reference_shows_a_progress_bar_only_on_long_runs_or_when_asked(capsys):
    """Without ``progress``, runs under 2,000 steps show no bar and longer ones leave it to tqdm (a terminal only:
    ``disable=None``); ``progress=True`` shows one named after the reference, in steps, cleared when done."""
    graph = Graph({"input": Population("input", (2,), SpikeSource()), "cells": Population("cells", (2,), LIF())},
                  [Projection("input", "cells", OneToOne(), "excitatory", 1.0, 1.0)], 1.0, "x")
    quiet = ReferenceProgram(graph)
    assert (quiet._no_bar(1999), quiet._no_bar(2000)) == (True, None)
    assert ReferenceProgram(graph, progress=False)._no_bar(10**6) is True
    ReferenceProgram(graph, progress=True).run(make_events([0], [0], [10], [1]), 50.0)
    err = capsys.readouterr().err
    assert "reference: " in err and "/50 [" in err and "step/s]" in err, err
    assert err.split("\r")[-1].strip() == ""  # leave=False: the finished bar erases its line
