"""``--precision fixed`` against sPyNNaker's own C, run under qemu-arm (tests/spinnaker_oracle.py).

The expectation of every test here is what the board's C computes, never the mode's own output:
the library functions over their argument ranges, each model's constants and every step's raw
S16.15 state on seeded random cases, and the pinball network population by population. The
oracle needs Debian's gcc-arm-linux-gnueabi, libc6-dev-armel-cross and qemu-user (.ci/run
installs them); without them these tests skip, except in CI, where they fail.
"""

from __future__ import annotations

import functools
import os

import numpy as np
import pytest

import spinnaker_oracle as oracle
from backends.reference import fixed_point as fp
from snn_graph.graph import Population
from snn_graph.models import LIF, TDE, DeltaLIF

_WHY = oracle.missing()
if _WHY and os.environ.get("CI"):
    raise RuntimeError(f"the board oracle must run in CI: {_WHY}")
pytestmark = pytest.mark.skipif(_WHY is not None, reason=f"board oracle: {_WHY}")

#: the mode's scalar functions, vectorised for sweeps
_V = {name: np.vectorize(getattr(fp, name), otypes=[np.int64]) for name in ("expk", "expulr", "kdivk")}


# ---- the library functions ---------------------------------------------------------------------------

def test_expk_and_expulr_equal_spinn_commons_over_their_whole_range():
    """Every argument from below the lower saturation to above the upper one, in steps of 7 (the
    tables' and series' indices all change within 7 units), each side of both saturations, plus every argument a decay of dt/tau
    with dt 0.1 or 1 ms and tau up to 100 ms asks for."""
    edges = [e + k for e in (fp.EXP_MIN_ARG, fp.EXP_MAX_ARG) for k in (-1, 0, 1)]  # where saturation starts
    sweep = np.union1d(np.arange(fp.EXP_MIN_ARG - 50, fp.EXP_MAX_ARG + 50, 7), edges)
    decays = -np.arange(0, 32768 * 10)
    for args in (sweep, decays):
        for name in ("expk", "expulr"):
            board = oracle.maths(name, args)
            if name == "expulr":  # an unsigned word
                board = board & fp.MASK32
            ours = _V[name](args)
            bad = np.flatnonzero(board != ours)
            assert len(bad) == 0, (name, args[bad[:5]], board[bad[:5]], ours[bad[:5]])


def test_expk_is_not_the_correctly_rounded_exponential():
    """Why the mode computes spinn_common's series: the board's decays differ from round(e^x)."""
    args = -np.arange(1, 20000)
    board = oracle.maths("expulr", args) & fp.MASK32
    rounded = np.round(np.exp(args / fp.ONE) * fp.U032).astype(np.int64)
    assert np.count_nonzero(board != rounded) > 0.9 * len(args)
    assert np.abs(board - rounded).max() > 1000  # thousands of units in the last place


def test_kdivk_with_signed_operands_and_the_compilers_multiply():
    rng = np.random.default_rng(29)
    a = rng.integers(-2**31, 2**31, 4000)
    b = rng.integers(-2**31, 2**31, 4000)
    b[b == 0] = 1
    b[:1000] = rng.integers(1, 40 * fp.ONE, 1000)  # the divisions the models make: positive, small
    a[:1000] = rng.integers(1, 40 * fp.ONE, 1000)
    assert np.array_equal(oracle.maths("kdivk", a, b), _V["kdivk"](a, b))
    assert np.array_equal(oracle.maths("mul", a, b), fp.mul(a, b))
    assert np.array_equal(oracle.maths("mul", -a, b), fp.mul(-a, b))  # truncation toward minus infinity
    d = rng.integers(0, 2**32, 4000)
    assert np.array_equal(oracle.maths("decay_s1615", a, d), (a * d) >> 32)


# ---- one core, step by step --------------------------------------------------------------------------

def random_model(kind: str, rng):
    """Parameters a study could use, with the edges: equal time constants, refractory periods of 0 to
    several steps, scaling factors other than 1, offsets that fire on their own."""
    tau_m = float(rng.choice([2.0, 5.0, 10.0, 20.0, rng.uniform(1.0, 50.0)]))
    v_rest = float(np.round(rng.uniform(-70.0, -55.0), 2))
    v_thresh = v_rest + float(np.round(rng.uniform(2.0, 20.0), 2))
    v_reset = float(np.round(rng.uniform(v_rest - 5.0, v_thresh - 0.5), 2))
    p = dict(tau_m=tau_m, cm=float(np.round(rng.uniform(0.05, 2.0), 3)), v_rest=v_rest, v_reset=v_reset,
             v_thresh=v_thresh, tau_refrac=float(rng.choice([0.0, 0.1, 1.0, 2.5, 5.0])),
             i_offset=float(rng.choice([0.0, 0.0, np.round(rng.uniform(-0.5, 1.5), 3)])),
             v_init=float(np.round(rng.uniform(v_reset, v_thresh), 2)))
    if kind == "DeltaLIF":
        return DeltaLIF(**p)
    tau = lambda: float(rng.choice([tau_m, 1.0, 5.0, rng.uniform(0.3, 40.0)]))  # noqa: E731
    p.update(tau_syn_E=tau(), tau_syn_I=tau())
    if kind == "LIF":
        return LIF(**p)
    return TDE(**p, tau_syn_E2=tau(), scaling_factor=float(rng.choice([1.0, 100.0, np.round(rng.uniform(0.1, 300), 3)])))


def random_case(kind: str, seed: int, n: int = 4, n_steps: int = 150):
    rng = np.random.default_rng(seed)
    model = random_model(kind, rng)
    dt = float(rng.choice([0.1, 1.0]))
    types = oracle.SYNAPSE_TYPES[kind]
    shifts = [int(s) for s in rng.integers(0, 11, len(types))]
    events = []
    rate = rng.uniform(0.02, 0.3)
    for t in range(n_steps):
        for i in range(n):
            for k in range(len(types)):
                for _ in range(rng.poisson(rate)):
                    events.append((t, i, k, int(rng.integers(1, 3000))))
                if rng.random() < 0.01:  # words that saturate the 16-bit ring buffer together
                    events += [(t, i, k, int(w)) for w in rng.integers(20000, 0x10000, rng.integers(2, 5))]
    return model, dt, shifts, np.array(events, dtype=np.int64).reshape(-1, 4), n, n_steps


@functools.lru_cache(maxsize=None)
def board_case(kind: str, seed: int):
    """The case and what the board's C makes of it (independent of the mode, so shared by every test)."""
    model, dt, shifts, events, n, n_steps = random_case(kind, seed)
    board = oracle.run_core(kind, [oracle.parameter_words(model, dt)] * n, shifts, n_steps, events)
    return (model, dt, shifts, events, n, n_steps), board


def run_mode(model, dt, shifts, events, n, n_steps):
    """The fixed mode fed the same words: per step and receptor, the summed words per neuron."""
    kind = model.kind
    types = oracle.SYNAPSE_TYPES[kind]
    neurons = fp.FixedNeurons(Population("p", (n,), model), dt, dict(zip(types, shifts)))
    trace = []
    for t in range(n_steps):
        now = events[events[:, 0] == t]
        inputs = {}
        for k, r in enumerate(types):
            sel = now[now[:, 2] == k]
            if len(sel):
                w = np.zeros(n)
                np.add.at(w, sel[:, 1], sel[:, 3])
                inputs[r] = w
        spiked = neurons.update(inputs)
        row = [neurons.v_bits.copy(), neurons.refract.copy()] + [neurons.I[r].copy() for r in types]
        row += [neurons.m.copy(), neurons.trig_old.copy()] if kind == "TDE" else []
        trace.append((np.stack(row, axis=1), spiked))
    return neurons, trace


def compare_case(kind: str, seed: int) -> str | None:
    """None when the mode equals the board's C in every constant and every step's state; else what differs."""
    (model, dt, shifts, events, n, n_steps), board = board_case(kind, seed)
    neurons, trace = run_mode(model, dt, shifts, events, n, n_steps)
    c = neurons.c
    types = oracle.SYNAPSE_TYPES[kind]
    want = list(board.constants[0, :3])
    got = [c.exp_tc, c.R, c.T_refract]
    if kind == "DeltaLIF":
        want.append(board.constants[0, 3])
        got.append(c.input_scale)
    else:
        for k, r in enumerate(types):
            want += [board.constants[0, 3 + 2 * k] & fp.MASK32, board.constants[0, 4 + 2 * k] & fp.MASK32]
            got += [c.decay[r], c.init[r]]
    if want != got:
        return f"{kind} seed {seed}: constants board {want} mode {got}"
    width = 2 + len(types) + (2 if kind == "TDE" else 0)
    for t, (state, spiked) in enumerate(trace):
        b = board.state[t, :, :width]
        if not np.array_equal(b, state) or not np.array_equal(board.spikes[t], spiked):
            return (f"{kind} seed {seed} dt {dt}: step {t} board {b.tolist()} spikes {board.spikes[t].tolist()}, "
                    f"mode {state.tolist()} spikes {spiked.tolist()}")
    return None


@pytest.mark.parametrize("kind", ["LIF", "TDE", "DeltaLIF"])
def test_the_fixed_mode_is_the_board_step_by_step(kind):
    """A fast sample of the benchmark's 1,000 cases per model (benchmarks/board_oracle.py)."""
    bad = [m for m in (compare_case(kind, seed) for seed in range(25)) if m]
    assert not bad, bad[:3]


def test_the_sample_reaches_the_edges_it_is_meant_to():
    """The cases fire, sit refractory, saturate the ring buffer and (TDE) latch, so a rounding
    anywhere in those paths shows."""
    seen = dict(spikes=0, refractory=0, saturated=0, latched=0)
    for kind in ("LIF", "TDE", "DeltaLIF"):
        for seed in range(25):
            (_, _, _, events, _, _), board = board_case(kind, seed)
            seen["spikes"] += int(board.spiked().sum())
            seen["refractory"] += int((board.refract() > 0).sum())
            key = events[:, 0] * 100 + events[:, 1] * 10 + events[:, 2]
            _, first = np.unique(key, return_inverse=True)
            seen["saturated"] += int((np.bincount(first, weights=events[:, 3]) > 0xFFFF).sum())
            if kind == "TDE":
                seen["latched"] += int((board.latch()[0] != 0).sum())
    assert min(seen.values()) > 50, seen


def _rounding_closed_form(v, current, c):
    half = 1 << (fp.FRAC - 1)
    alpha = fp._wrap(((current * c.R + half) >> fp.FRAC) + c.v_rest)
    return fp._wrap(alpha - ((fp._wrap(alpha - v) * c.exp_tc + half) >> fp.FRAC))


CHANGES = {
    "membrane rounds to nearest": ("LIF", "closed_form", _rounding_closed_form),
    "expulr correctly rounded": ("LIF", "expulr",
                                 lambda x: min(int(round(np.exp(x / fp.ONE) * fp.U032)), fp.MASK32)),
    "expk correctly rounded": ("LIF", "expk", lambda x: int(round(np.exp(x / fp.ONE) * fp.ONE))),
    "1.0ulr is 2^32": ("LIF", "ONE_ULR", fp.U032),
    "sEMD product in the source's order": ("TDE", "semd_drive", lambda trig, m, sf: fp.mul(fp.mul(trig, m), sf)),
    "latch at 33 units": ("TDE", "LATCH_BITS", 33),
    "delta input scale rounds": ("DeltaLIF", "kdivk",
                                 lambda a, b: int(round(a * fp.ONE / b)) if b > 0 else fp.kdivk(a, b)),
}


@pytest.mark.parametrize("change", sorted(CHANGES))
def test_one_changed_rounding_in_the_mode_is_caught(monkeypatch, change):
    """Each of the mode's departures from textbook arithmetic is one the board makes: put the textbook
    back in one place and the comparison with the board fails."""
    kind, name, replacement = CHANGES[change]
    monkeypatch.setattr(fp, name, replacement)
    assert any(compare_case(kind, seed) for seed in range(25)), f"changing '{change}' went unnoticed"


def test_oracle_parameter_words_are_spynnakers_encoding():
    """The words the oracle is given come from sPyNNaker's DataType.S1615, and equal the mode's host encoding."""
    pytest.importorskip("spinn_front_end_common")
    values = [0.1, 1.0, -65.0, -64.99, 0.15, 1e-5, 2.5, 123.456, -0.000015]
    assert oracle.s1615_words(values) == [fp.s1615(v) for v in values]


# ---- the whole network -------------------------------------------------------------------------------

def board_inputs(program, rec, name: str, kind: str, n_steps: int) -> np.ndarray:
    """(step, neuron, synapse type, word) arriving at population ``name``: the recorded spikes of every
    population routed through the program's synapses (16-bit words, delays), summed per step and
    clipped at 0xFFFF (the same as the ring buffer's saturating adds of positive words)."""
    types = oracle.SYNAPSE_TYPES[kind]
    size = program.graph.populations[name].size
    rows = []
    for route in program.routes:
        if route.post != name:
            continue
        t, i = rec.spikes[route.pre]
        for step in np.unique(t):
            if step + route.delay < n_steps:
                words = route.input_from(i[t == step], size)
                hit = np.flatnonzero(words)
                rows.append(np.stack([np.full(len(hit), step + route.delay), hit,
                                      np.full(len(hit), types.index(route.receptor)), words[hit]], axis=1))
    if not rows:
        return np.zeros((0, 4), dtype=np.int64)
    rows = np.concatenate(rows).astype(np.int64)
    key, at = np.unique(rows[:, :3], axis=0, return_inverse=True)  # routes onto one (step, neuron, type)
    summed = np.minimum(np.bincount(at.ravel(), weights=rows[:, 3]), 0xFFFF).astype(np.int64)
    return np.concatenate([key, summed[:, None]], axis=1)


@pytest.mark.parametrize("angle, speed", [(45, 1000), (180, 500)])
def test_the_pinball_network_in_fixed_mode_is_the_board_population_by_population(pinball_graph, angle, speed):
    """A crossing through the fixed mode; then each population's core on the board's C, driven by the
    words the recorded spikes of its inputs deliver: every population spikes at the same steps."""
    from backends import compile
    from events.synthetic import moving_disc

    program = compile(pinball_graph, "reference", precision="fixed")
    events, duration = moving_disc(angle_deg=angle, speed_px_s=speed)
    rec = program.run(events, duration)
    n_steps = rec.n_steps
    checked = 0
    for name, pop in pinball_graph.populations.items():
        if pop.is_source:
            continue
        kind = pop.model.kind
        inputs = board_inputs(program, rec, name, kind, n_steps)
        shifts = [program.shifts[name][r] for r in oracle.SYNAPSE_TYPES[kind]]
        board = oracle.run_core(kind, [oracle.parameter_words(pop.model, pinball_graph.dt)] * pop.size, shifts,
                                n_steps, inputs, full=False)
        t = np.concatenate([np.full(len(s), k) for k, s in enumerate(board.spikes)])
        i = np.concatenate(board.spikes)
        ours_t, ours_i = rec.spikes[name]
        order = np.lexsort((ours_i, ours_t))
        assert np.array_equal(t, ours_t[order]) and np.array_equal(i, ours_i[order]), name
        checked += len(t)
    assert checked > 1000  # the crossing drives the network
