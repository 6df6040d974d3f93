"""The active-set engine (backends/torch/engine.py) through the cases that break naive skipping.

Each case sweeps the timing of a second input across the moment where skipping
could go wrong and requires the engine's spikes, and its membrane state, to
equal the reference's exactly. Each also checks that the engine really parked
and woke neurons on the way, so that the comparison tests the active set.
"""

import numpy as np
import pytest

pytest.importorskip("numba")

from backends.reference import ReferenceProgram  # noqa: E402
from backends.torch import TorchProgram  # noqa: E402
from conftest import events_at  # noqa: E402
from snn_graph import LIF, Graph, OneToOne, Population, Projection, SpikeSource  # noqa: E402

LIF_PARAMS = dict(cm=0.25, tau_m=10.0, v_rest=-60.0, v_reset=-85.0, v_thresh=-50.0, tau_syn_E=5.0,
                  tau_syn_I=5.0)


def one_lif(weight=1.0, **params):
    lif = LIF(**{**LIF_PARAMS, **params})
    pops = {"src": Population("src", (1,), SpikeSource()), "n": Population("n", (1,), lif)}
    return Graph(pops, [Projection("src", "n", OneToOne(), "excitatory", weight, 1.0)])


def engine(graph):
    prog = TorchProgram(graph)
    assert prog.kernel == "engine"
    return prog


def active_over_time(prog, events, duration):
    """Active neurons after each step (one-step packages), and the joined spikes."""
    from snn_graph import Recording

    prog.reset()
    counts, parts = [], []
    for t in range(duration):
        ev = {k: e[(e["t"] >= t * 1000) & (e["t"] < (t + 1) * 1000)] for k, e in events.items()}
        parts.append(prog.step(ev, 1.0))
        counts.append(prog.streams[0].active)
    return np.array(counts), Recording.concatenate(parts)


def same_as_reference(graph, events, duration):
    ref = ReferenceProgram(graph, record_v=[p for p in graph.populations if not graph.populations[p].is_source])
    want = ref.run(events, duration)
    got = engine(graph).run(events, duration)
    assert got.same_spikes(want)
    return want, got


def test_a_neuron_parks_at_a_fixed_point_a_few_ulps_from_rest():
    """After a spike and reset to -85 mV, v creeps back to rest; where the rounding of
    alpha - exp_tc * (alpha - v) returns v itself the neuron leaves the active set, though v
    need not equal v_rest exactly. Parked at any step, it wakes on the next input."""
    g = one_lif(weight=2.0)
    counts, rec = active_over_time(engine(g), {"src": events_at([(5, 0)])}, 800)
    assert len(rec.times("n")) == 1  # one spike, then the long way back to rest
    assert counts[0] == 0 and counts[6] == 1 and counts[-1] == 0  # at rest, woken by the input, parked again
    park = 6 + int(np.argmax(counts[6:] == 0))
    assert 300 < park < 700  # ~35 membrane time constants from -85 mV to the last ulps
    ref = ReferenceProgram(g, record_v=["n"]).run({"src": events_at([(5, 0)])}, 800)
    v = ref.v["n"][:, 0]
    assert v[park] == v[park - 1]  # the parked state is a fixed point of the quiet update
    # a second input around the parking step: arriving before, at, and after it
    for second in range(park - 3, park + 4):
        same_as_reference(g, {"src": events_at([(5, 0), (second - 1, 0)])}, park + 60)


def test_input_arriving_in_the_step_a_neuron_would_park():
    """A weak input that does not fire: the neuron's state settles and parks; a second input
    timed at every step across that parking (and one arriving just as the currents flush)."""
    g = one_lif(weight=0.05)
    counts, _ = active_over_time(engine(g), {"src": events_at([(2, 0)])}, 600)
    park = int(np.argmax((counts == 0) & (np.arange(len(counts)) > 3)))
    assert park > 3 and counts[park] == 0
    for second in list(range(park - 2, park + 3)) + [40, 45, 50]:
        same_as_reference(g, {"src": events_at([(2, 0), (second, 0)])}, park + 40)


@pytest.mark.parametrize("tau_refrac", [1.0, 3.0, 5.0])
def test_refractory_period_expiring_with_input(tau_refrac):
    """A strong spike fires the neuron; further inputs land in each step of the refractory
    period, on its last step, and just after it."""
    g = one_lif(weight=3.0, tau_refrac=tau_refrac)
    for gap in range(1, 9):
        want, _ = same_as_reference(g, {"src": events_at([(3, 0), (3 + gap, 0)])}, 120)
        assert len(want.times("n")) >= 1


def test_bursts_at_threshold_never_park():
    """i_offset puts the resting point exactly at threshold (v = alpha = v_thresh fires), and just
    above and below it: the neuron must keep firing, or settle, exactly as the reference does."""
    R = 10.0 / 0.25
    for alpha in (-50.0, -50.0 + 1e-9, -50.0 - 1e-9, -49.0):
        i_offset = (alpha + 60.0) / R
        g = one_lif(weight=0.5, i_offset=i_offset)
        want, got = same_as_reference(g, {"src": events_at([(50, 0), (51, 0), (120, 0)])}, 400)
        if alpha > -50.0 + 1e-6:
            assert len(want.times("n")) > 5  # a regular burst, never a fixed point


def test_tde_latch_rearms_as_the_reference_does(sources_to_tde):
    """Facilitation then trigger; a second pair swept across the end of the latched phase, the
    deaf phase (trig_old != 0) and the re-armed phase: the latch decides on exact zeros."""
    g = sources_to_tde(tau_trig=5.0)
    prog = engine(g)
    counts, rec = active_over_time(prog, {"fac": events_at([(5, 0)]), "trig": events_at([(8, 0)])}, 400)
    assert len(rec.times("tde")) > 0 and counts[-1] == 0  # fired, then parked
    rearmed = []
    for gap in range(10, 140, 3):
        ev = {"fac": events_at([(5, 0), (5 + gap, 0)]), "trig": events_at([(8, 0), (8 + gap, 0)])}
        want, _ = same_as_reference(g, ev, 8 + gap + 120)
        rearmed.append(len(want.times("tde")))
    assert len(set(rearmed)) > 1  # the sweep crosses phases in which the second pair does and does not fire


def test_a_recurrent_wta_and_batched_streams_equal_the_reference():
    """Lateral inhibition among 4 cells (a recurrent projection) on 3 threaded streams."""
    from snn_graph import LateralInhibition

    lif = LIF(**{**LIF_PARAMS, "tau_syn_E": 20.0, "tau_syn_I": 20.0, "v_reset": -60.0})
    pops = {"src": Population("src", (4,), SpikeSource()), "wta": Population("wta", (4,), lif)}
    projs = [Projection("src", "wta", OneToOne(), "excitatory", 0.6, 1.0),
             Projection("wta", "wta", LateralInhibition(), "inhibitory", 0.5, 1.0, recurrent=True)]
    g = Graph(pops, projs)
    rng = np.random.default_rng(1)
    streams = []
    for _ in range(3):
        steps = np.sort(rng.integers(0, 300, 120))
        streams.append(events_at([(int(s), int(x)) for s, x in zip(steps, rng.integers(0, 4, 120))], width=4))
    batched = TorchProgram(g, batch=3).run(streams, 300.0)
    for ev, got in zip(streams, batched):
        want = ReferenceProgram(g).run(ev, 300.0)
        assert got.same_spikes(want) and len(want.times("wta")) > 10



def test_all_to_all_blocks_sum_as_the_reference_does():
    """An all-to-all projection is delivered a spike's whole row at once (as the DS populations
    reach the angle readout; a population-to-one too, the DS
    populations reaching the WTA). Routes that share a receptor are each summed apart, then added in
    route order; one block has its receptor alone; a one-to-one route is no block. The spikes
    equal the reference's."""
    from snn_graph import AllToAll, PopulationToOne

    lif = LIF(**{**LIF_PARAMS, "tau_syn_E": 7.0, "tau_syn_I": 3.0})
    pops = {"a": Population("a", (3,), SpikeSource()), "b": Population("b", (2,), SpikeSource()),
            "c": Population("c", (5,), SpikeSource()), "out": Population("out", (5,), lif),
            "alone": Population("alone", (3,), lif)}
    projs = [Projection("a", "out", AllToAll(), "excitatory", 0.1, 1.0),
             Projection("b", "out", AllToAll(), "excitatory", 0.7 / 3, 2.0),
             Projection("a", "out", AllToAll(), "inhibitory", 0.3, 1.0),
             Projection("c", "out", OneToOne(), "inhibitory", 0.2, 1.0),
             Projection("c", "out", PopulationToOne(target=3), "excitatory", 0.15, 1.0),
             Projection("b", "alone", AllToAll(), "excitatory", 1.3, 1.0)]  # a block with its receptor alone
    g = Graph(pops, projs)
    prog = engine(g)
    assert [tuple(b) for b in prog.net.r_block] == [(0, 5), (0, 5), (0, 5), (-1, 0), (3, 1), (0, 3)]
    assert list(prog.net.r_shared) == [True, True, True, True, True, False]
    rng = np.random.default_rng(3)
    ev = {n: events_at([(int(s), int(x)) for s, x in zip(np.sort(rng.integers(0, 200, 60)),
                                                          rng.integers(0, pops[n].size, 60))], width=pops[n].size)
          for n in ("a", "b", "c")}
    want, got = same_as_reference(g, ev, 300)
    assert len(want.times("out")) > 10 and len(want.times("alone")) > 3


def test_identical_rows_are_delivered_from_a_table_of_running_sums(monkeypatch):
    """A block whose rows are all the same (a DS population into the angle readout) is delivered one
    table row per step: what k spikes add, summed one spike after another. The table's rows equal a
    running float sum made here by hand (k * w differs from it, so the shortcut would show); a block
    with rows that differ (FromList factors) keeps adding row by row. Both, with 40 source neurons
    firing together in a step, spike as the reference does."""
    from snn_graph import AllToAll, FromList

    lif = LIF(**{**LIF_PARAMS, "tau_syn_E": 7.0})
    n_pre = 40
    rows = [[i, j, 1.0 + 0.01 * i] for i in range(n_pre) for j in range(3)]  # each pre's own row

    def graph(w):
        pops = {"a": Population("a", (n_pre,), SpikeSource()), "same": Population("same", (3,), lif),
                "differ": Population("differ", (3,), lif)}
        return Graph(pops, [Projection("a", "same", AllToAll(), "excitatory", w, 1.0),
                            Projection("a", "differ", FromList(connections=tuple(map(tuple, rows))), "excitatory",
                                       w, 1.0)])

    def burst(counts):  # counts[k] source neurons together in step 5 + 60 k
        return {"a": events_at([(5 + 60 * k, x) for k, c in enumerate(counts) for x in range(c)], width=n_pre)}

    # the weight (bisected on the reference) at which 30 spikes in one step fire "same" and 29 do not
    lo, hi = 0.0, 0.7  # not a power of two: k * w then rounds
    for _ in range(30):
        w = (lo + hi) / 2
        lo, hi = (lo, w) if len(ReferenceProgram(graph(w)).run(burst([30]), 60).times("same")) else (w, hi)
    w = hi
    prog = engine(graph(w))
    net = prog.net
    assert [tuple(b) for b in net.r_block] == [(0, 3), (0, 3)]
    assert net.r_table_off[0] >= 0 and net.r_table_off[1] == -1
    table = net.sums[net.r_table_off[0]:net.r_table_off[0] + (n_pre + 1) * 3].reshape(n_pre + 1, 3)
    acc = 0.0
    for k in range(n_pre + 1):
        assert (table[k] == acc).all(), k
        acc += w
    assert any(float(table[k, 0]) != k * w for k in range(n_pre + 1))
    # the table's size limit: (rows + 1) x posts entries at most
    from backends.torch import engine as engine_module

    indptr = np.arange(0, 3 * (n_pre + 1), 3)
    for limit, table in (((n_pre + 1) * 3, True), ((n_pre + 1) * 3 - 1, False)):
        monkeypatch.setattr(engine_module, "SUMS_TABLE_MAX", limit)
        assert (engine_module._sums_table(indptr, np.full(3 * n_pre, w), 3) is not None) == table
    counts = [40, 29, 30, 10, 31, 29]
    want, got = same_as_reference(graph(w), burst(counts), 60 * len(counts))
    fired = sorted({int(t) // 60 for t in want.times("same")})
    assert fired == [0, 2, 4]  # the steps of 40, 30 and 31 spikes, not those of 29: the count decides
    assert len(want.times("differ")) > 3


def test_a_reset_forgets_parked_states_and_wakes_only_what_moves():
    """A reset rewrites nothing per neuron: it starts a new epoch, and a neuron woken after it
    starts from v_init, not from the state it was parked in before. Neurons whose first update
    from v_init moves them (here: v_init off rest) start active; the resting ones parked."""
    from snn_graph import AllToAll

    lif = LIF(**LIF_PARAMS)
    pops = {"src": Population("src", (1,), SpikeSource()), "n": Population("n", (1,), lif),
            "off": Population("off", (2,), LIF(**LIF_PARAMS, v_init=-70.0))}
    g = Graph(pops, [Projection("src", "n", OneToOne(), "excitatory", 2.0, 1.0),
                     Projection("n", "off", AllToAll(), "excitatory", 0.01, 1.0)])
    prog = engine(g)
    net, st = prog.net, prog.streams[0]
    j = net.offsets["n"]
    assert list(net.awake) == [net.offsets["off"], net.offsets["off"] + 1]
    prog.run({"src": events_at([(5, 0)])}, 800)  # fires, creeps back to rest, parks
    assert st.slot_of[j] < 0 and st.store[j, 0] != net.init[0, j]  # parked off v_init: a stale state to forget
    prog.reset()
    assert st.active == 2
    prog.step({"src": events_at([(3, 0)])}, 10.0)
    ref = ReferenceProgram(g, record_v=["n", "off"]).run({"src": events_at([(3, 0)])}, 10.0)
    assert st.slot[0, st.slot_of[j]] == ref.v["n"][9, 0]
    for k in range(2):
        assert st.slot[0, st.slot_of[net.offsets["off"] + k]] == ref.v["off"][9, k]


def test_a_call_cut_into_pieces_equals_one_call(monkeypatch):
    """A run longer than one compiled call (ENGINE_PIECE steps) goes piece by piece, each stream's
    spikes joined at the end; one stream and two threaded ones equal the reference either way."""
    import backends.torch.program as torch_program

    g = one_lif(weight=2.0)
    ev = [events_at([(5, 0), (40, 0), (41, 0), (300, 0)]), events_at([(17, 0), (260, 0)])]
    want = [ReferenceProgram(g).run({"src": e}, 400) for e in ev]
    monkeypatch.setattr(torch_program, "ENGINE_PIECE", 37)  # 11 pieces, the last one short
    got = TorchProgram(g, batch=2).run([{"src": e} for e in ev], 400)
    alone = TorchProgram(g).run({"src": ev[0]}, 400)
    assert all(r.n_steps == 400 for r in got) and alone.n_steps == 400
    assert got[0].same_spikes(want[0]) and got[1].same_spikes(want[1]) and alone.same_spikes(want[0])
    assert len(want[0].times("n")) == 4  # spikes in several pieces (7, 42, 49, 302)


@pytest.mark.parametrize("cut", ["two parts", "two parts, then one", "one part"])
@pytest.mark.parametrize("order", ["in time", "one event late"])
def test_a_run_converted_while_it_steps_equals_the_reference(monkeypatch, order, cut):
    """A run of one stream with many events converts piece k + 1's events to spikes on a second core while
    the engine steps piece k (pieces of 7 steps here, the last short). With the network cut in two, piece 0
    runs in the two parts and is timed; where two parts pay, the second core also steps the first part
    (input and filter map) and the calling thread the rest, a piece behind; else the parts are joined and
    the whole network steps on the calling thread. In time order those paths run, and the pinball
    network's spikes under 10 Hz/px of noise equal the reference's; out of time order the run takes the
    plain path (and equals the reference too)."""
    import backends.torch.program as torch_program
    from backends.torch import engine as engine_module
    from events.synthetic import moving_disc, noise_events
    from pinball_model import build_pinball
    from snn_graph import make_events

    g = build_pinball()
    ball, _ = moving_disc(45, 500)
    ev = np.concatenate([ball[ball["t"] < 150_000], noise_events(10, 150, seed=4)])
    ev = make_events(ev["x"], ev["y"], ev["t"], ev["p"])
    if order == "one event late":
        k = len(ev) // 2
        ev[[k, k + 5000]] = ev[[k + 5000, k]]
    want = ReferenceProgram(g).run(ev, 150)
    monkeypatch.setattr(torch_program, "PIPELINE_EVENTS", 1000)
    monkeypatch.setattr(torch_program, "PIPELINE_PIECE", 7)
    monkeypatch.setattr(torch_program, "_CORES", 2)
    prog = engine(g)
    assert [n for n, mine in zip(prog.net.names, prog._cut) if mine] == ["input", "filter_map"]
    if cut == "one part":
        prog._cut = None
    monkeypatch.setattr(torch_program, "_two_parts_pay", lambda *times: cut == "two parts")
    main = prog.streams[0]
    pieces = []
    real = engine_module.Stream.advance

    def advance(stream, t0, n, *a):
        pieces.append(("main" if stream is main else "part", t0, n))
        return real(stream, t0, n, *a)

    monkeypatch.setattr(engine_module.Stream, "advance", advance)
    got = prog.run(ev, 150)
    assert got.same_spikes(want) and got.n_steps == 150 and prog.t == 150
    assert sum(len(want.times(p)) for p in g.populations) > 15_000
    steps = [(t, min(7, 150 - t)) for t in range(0, 150, 7)]
    if order == "one event late":
        assert pieces == []  # the plain path: one call that also splits (advance_split)
    elif cut == "one part":
        assert pieces == [("main", t, n) for t, n in steps]
    elif cut == "two parts, then one":
        assert pieces == [("part", 0, 7), ("part", 0, 7)] + [("main", t, n) for t, n in steps[1:]]
    else:  # each part steps every piece
        assert sorted(pieces) == sorted(("part", t, n) for t, n in steps * 2)
    # the stream is whole after a run in two parts: stepping on equals the reference's continued run
    more = make_events(ev["x"][:50], ev["y"][:50], ev["t"][:50] % 1000 + 150_000, ev["p"][:50])
    ref = ReferenceProgram(g)
    ref.run(ev, 150)
    assert prog.step(more, 20).same_spikes(ref.step(more, 20))


def _chain(order, back=()):
    """src (4) feeding LIF populations in a chain (``order``: the chain's populations, each fed by the one
    before, the first by src), declared in sorted order of their names; ``back``: recurrent (pre, post)."""
    from snn_graph import AllToAll

    lif = LIF(**LIF_PARAMS)
    names = sorted(order)
    pops = {"src": Population("src", (4,), SpikeSource())}
    pops.update({n: Population(n, (4,), lif) for n in names})
    chain = ["src", *order]
    projs = [Projection(a, b, AllToAll(), "excitatory", 0.5, 1.0) for a, b in zip(chain, chain[1:])]
    projs += [Projection(a, b, AllToAll(), "inhibitory", 0.5, 1.0, recurrent=True) for a, b in back]
    return Graph(pops, projs)


@pytest.mark.parametrize("order, back, first", [
    (["a", "b", "c", "d"], (), ["src", "a", "b"]),  # the middle of a chain, as the neurons go
    (["z", "y"], (), ["src", "z"]),  # declared y first: the cut follows the routes, not the declaration
    (["a", "b", "c", "d"], [("c", "b")], ["src", "a"]),  # never between b and c, a loop
    (["a", "b"], [("b", "a")], None),  # one loop holds every neuron: no cut
    (["a"], (), None),  # one layer
])
def test_the_network_is_cut_where_no_spike_flows_back(order, back, first):
    """The populations that the first of two threads steps: the sources and a set from which no route comes
    back, balanced by neurons (4 per population here)."""
    from backends.torch.engine import Network, pipeline_cut

    net = Network(_chain(order, back), np.float64)
    cut = pipeline_cut(net)
    assert (None if cut is None else [n for n, mine in zip(net.names, cut) if mine]) == first


@pytest.mark.parametrize("pay", [True, False])
def test_a_run_in_two_parts_hands_over_what_the_second_reads(monkeypatch, pay):
    """The second part reads the first part's spikes and the source's itself, into a receptor that two routes
    feed (summed apart, as the reference does), with delays 1 and 3 across the cut; pieces of 5 steps, in
    two parts to the end or joined after piece 0. Spike for spike the reference's, and so is the stream
    stepped on after the run."""
    import backends.torch.program as torch_program
    from snn_graph import AllToAll

    lif = LIF(**{**LIF_PARAMS, "tau_syn_E": 20.0})
    pops = {"src": Population("src", (8,), SpikeSource()), "a": Population("a", (8,), lif),
            "b": Population("b", (8,), lif)}
    projs = [Projection("src", "a", OneToOne(), "excitatory", 1.3, 1.0),
             Projection("a", "b", AllToAll(), "excitatory", 0.4, 3.0),
             Projection("src", "b", OneToOne(), "excitatory", 0.7, 1.0),
             Projection("src", "b", AllToAll(), "inhibitory", 0.05, 2.0)]
    g = Graph(pops, projs)
    rng = np.random.default_rng(7)
    steps = np.sort(rng.integers(0, 400, 3000))
    ev = events_at([(int(s), int(x)) for s, x in zip(steps, rng.integers(0, 8, 3000))], width=8)
    monkeypatch.setattr(torch_program, "PIPELINE_EVENTS", 100)
    monkeypatch.setattr(torch_program, "PIPELINE_PIECE", 5)
    monkeypatch.setattr(torch_program, "_CORES", 2)
    monkeypatch.setattr(torch_program, "_two_parts_pay", lambda *times: pay)
    prog = engine(g)
    assert list(prog._cut) == [True, True, False] and list(prog._cut_reads) == [True, True, False]
    ref = ReferenceProgram(g)
    want, got = ref.run(ev, 400), prog.run(ev, 400)
    assert got.same_spikes(want) and len(want.times("b")) > 50 and len(want.times("a")) > 50
    more = events_at([(400 + int(s), int(x)) for s, x in zip(rng.integers(0, 30, 60), rng.integers(0, 8, 60))],
                     width=8)
    more = more[np.argsort(more["t"], kind="stable")]
    assert prog.step(more, 30).same_spikes(ref.step(more, 30))


@pytest.mark.parametrize("compiled", [True, False])
def test_a_run_is_cut_into_pieces_where_numpy_would_cut_it(compiled):
    """The pipelined run's one pass over the times: in time order, the cuts are numpy's left searchsorted
    (times on a piece's first µs, several at once, none in a piece, past the last start); out of order, no."""
    import backends.torch.program as torch_program

    cut = torch_program._time_cuts if compiled else torch_program._time_cuts_py
    rng = np.random.default_rng(3)
    starts = np.array([0, 32_000, 64_000, 96_000, 128_000, 130_000], np.int64)
    for t in (np.sort(rng.integers(0, 140_000, 5000)), np.array([0, 0, 32_000, 32_000, 32_001, 200_000]),
              np.array([5, 6]), np.zeros(0, np.int64), np.array([40_000, 41_000, 129_999])):
        cuts = np.full(len(starts), -7, np.int64)
        assert cut(t.astype(np.int64), starts, cuts)
        assert cuts.tolist() == np.searchsorted(t, starts, side="left").tolist()
    late = np.array([0, 10, 9, 20], np.int64)
    assert not cut(late, starts, np.empty(len(starts), np.int64))


@pytest.mark.parametrize("times, two", [
    ((74.0, 80.0, 42.0), False),  # 1,000 Hz/px: converting is the slow stage; 122 on one core beats 154
    ((10.6, 19.0, 27.0), True),  # 100 Hz/px: 29.6 against 46.0
    ((1.0, 2.0, 2.0), True),  # 3 against 4
    ((1.0, 3.0, 1.0), False),  # 4 against 4: no gain, no split
])
def test_two_parts_where_they_split_the_stages_better(times, two):
    """Converting and the first part on one core with the second part on the other, against converting on one
    core and the whole network on the other: the slower core of each, worked by hand."""
    import backends.torch.program as torch_program

    assert torch_program._two_parts_pay(*times) is two


def test_rows_of_up_to_four_synapses_are_padded_in_their_order():
    """The padded rows (Network._pad_rows), by hand: a FromList into 'a' whose rows hold 2, 4, 0 and 3 synapses
    (one post twice) is padded to 4 per row onto the spare slot n with weight 0, each row's synapses in their
    CSR order; a one-to-one route to 1 per row; routes into a receptor that two routes feed, and a route
    with a row of 5, are not padded. The spikes equal the reference's."""
    from snn_graph import FromList
    from backends.torch.engine import Network

    lif = LIF(**{**LIF_PARAMS, "tau_syn_E": 20.0})
    pops = {"src": Population("src", (4,), SpikeSource()), "a": Population("a", (4,), lif),
            "b": Population("b", (6,), lif)}
    rows = [(0, 1, 0.5), (0, 3, 0.25), (1, 0, 1.0), (1, 1, 2.0), (1, 2, 3.0), (1, 3, 4.0),
            (3, 2, 1.5), (3, 2, 0.75), (3, 0, 0.125)]
    projs = [Projection("src", "a", FromList(tuple(rows)), "excitatory", 2.0, 1.0),
             Projection("src", "a", OneToOne(), "inhibitory", 0.5, 1.0),  # one synapse a row
             Projection("a", "b", FromList(((0, 0), (0, 1), (1, 2))), "excitatory", 1.0, 1.0),  # shared with
             Projection("src", "b", FromList(((2, 3), (2, 4))), "excitatory", 1.0, 1.0),  # this one
             Projection("a", "b", FromList(tuple((0, j) for j in range(5))), "inhibitory", 1.0, 1.0)]  # 5 a row
    net = Network(Graph(pops, projs), np.float64)
    n, a0 = net.n, net.offsets["a"]
    assert net.r_pad_off.tolist() == [0, 16, -1, -1, -1] and net.r_pad_w.tolist() == [4, 1, 0, 0, 0]
    assert net.pad_post.tolist() == [a0 + 1, a0 + 3, n, n, a0, a0 + 1, a0 + 2, a0 + 3, n, n, n, n,
                                     a0 + 2, a0 + 2, a0, n] + [a0, a0 + 1, a0 + 2, a0 + 3]
    assert net.pad_w.tolist() == [1.0, 0.5, 0, 0, 2.0, 4.0, 6.0, 8.0, 0, 0, 0, 0, 3.0, 1.5, 0.25, 0] + [0.5] * 4
    rng = np.random.default_rng(11)
    steps = np.sort(rng.integers(0, 200, 400))
    ev = events_at([(int(s), int(x)) for s, x in zip(steps, rng.integers(0, 4, 400))], width=4)
    want, got = same_as_reference(Graph(pops, projs), ev, 200)
    assert len(want.times("a")) > 20 and len(want.times("b")) > 20
