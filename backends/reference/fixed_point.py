"""Fixed-point mode of the reference: sPyNNaker's arithmetic on the board, bit for bit.

The float64 reference is the specification; this mode predicts how a SpiNNaker run departs from
it. Every operation is the one the board's core performs for ``IF_curr_exp``,
``IF_curr_exp_sEMD`` and ``IF_curr_delta`` (sPyNNaker 1!7.4.1: ``neuron_impl_standard.h``,
``neuron_model_lif_impl.h``, ``exp_synapse_utils.h``, ``decay.h``, ``synapse_types_*_impl.h``,
``input_type_delta.h``, ``synapses.c``, ``neuron.c``, spinn_common's ``stdfix-exp.c`` and
``maths-util.h``), and ``tests/test_board_oracle.py`` checks it, word for word and step by step,
against that C compiled for ARM and run under qemu-arm (``tests/spinnaker_oracle.py``):

- parameters are S16.15 words encoded on the host by round-half-even of the decimal value
  (``DataType.S1615``); state is S16.15, decays and ``init`` are U0.32;
- every ``accum`` product is the compiler's: the 64-bit product shifted right by 15, truncating
  toward minus infinity (``smull``; ``lsl #17``; ``orr … lsr #15`` in the shipped ``.aplx``), and
  sums wrap at 32 bits (no saturation);
- ``kdivk(a, b)`` is ``(uint32) udiv64((uint64) a << 15, (uint64) b)``: unsigned, so a negative
  operand gives the bits of a huge quotient, as on the board;
- ``expk`` / ``expulr`` are spinn_common's table-and-series exponentials, truncated, not the
  correctly rounded value (:func:`expk`, :func:`expulr`);
- ``decay = expulr(-kdivk(ts, tau))``, ``init = (kdivk(tau, ts) * (0xFFFFFFFF - decay)) >> 15``:
  ``1.0ulr`` saturates to 2^32 − 1; ``exp_TC = expk(-kdivk(ts, tau_m))``, ``R = kdivk(tau_m, cm)``,
  ``T_refract = ceil(kdivk(tau_refrac, ts))``; ``IF_curr_delta``'s input scale is ``kdivk(1, ts)``;
- the sEMD drive is ``(I_trig * scaling_factor) * m``, two truncating products in that order (the
  order of the 7.4.1 ``.aplx``; the C source reads ``I_trig * m * scaling_factor``), and its latch
  compares with ``0.001k``, which the compiler encodes as 32 units of 2^-15;
- weights are 16-bit words ``rint(|w| * 2^(15 - shift))`` where ``shift`` is the per-population,
  per-receptor ring-buffer left shift sPyNNaker computes (:func:`ring_buffer_shifts`, a port of
  ``PopulationVertex.get_ring_buffer_shifts`` for projections whose delays are constant, checked
  against sPyNNaker in the tests); the ring buffer sums them saturating at 0xFFFF and hands
  ``sum << shift`` to the synapse; an exponential synapse adds ``(input * init) >> 32``, a delta
  synapse holds the input for the step;
- ``decay_s1615(x, d) = (x * d) >> 32`` truncates toward minus infinity, so a current reaches
  exactly 0 by itself (the float modes emulate this with the flush-to-zero rule).

``IF_curr_delta``'s projections carry PyNN weights ``w * init * dt``
(:func:`backends.spinnaker.translation.weight_factor`), so its words and shifts are of those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal, localcontext

import numpy as np

from snn_graph.errors import GraphError
from snn_graph.graph import Graph

FRAC = 15
ONE = 1 << FRAC
U032 = 1 << 32
MASK32 = U032 - 1
MASK64 = (1 << 64) - 1
INT32_MAX = (1 << 31) - 1
#: ``0.001k`` as the compiler encodes it (``mov r1, #32`` before the compare in the .aplx)
LATCH_BITS = 32
RING_MAX = 0xFFFF
#: ``1.0ulr``: the literal saturates to the largest U0.32, 2^32 - 1
ONE_ULR = MASK32


def _wrap(x):
    """The 32 low bits as a signed word (an int or an int64 array)."""
    return ((x + (1 << 31)) & MASK32) - (1 << 31)


def s1615(x: float) -> int:
    """Host-side encoding of a parameter (spinn_front_end_common ``DataType.S1615``)."""
    return int(round(Decimal(str(float(x))) * ONE))


def kdivk(a: int, b: int) -> int:
    """maths-util.h: ``kbits((uint32) udiv64((uint64) bitsk(a) << 15, (uint64) bitsk(b)))``."""
    den = b & MASK64
    if den == 0:
        raise ZeroDivisionError("kdivk by zero (the board's udiv64 traps)")
    return _wrap((((a & MASK64) << FRAC) & MASK64) // den)


def kdivui(a: int, n: int) -> int:
    """maths-util.h: ``kbits((uint32) udiv64((uint64) bitsk(a), n))``."""
    return _wrap((a & MASK64) // n)


def mul(a, b):
    """The compiler's ``accum * accum`` on words: ``(a * b) >> 15``, truncating, wrapped to 32 bits
    (scalars or int64 arrays)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    return _wrap((a * b) >> FRAC)


# ---- spinn_common's exponentials --------------------------------------------------------------------------
# e^k for whole k in -13 ... 12 as U32.32, and 1 - e^(-j/16) for j in 0 ... 15 as U0.32, both rounded to
# nearest (the board's tables are these values); then a short series with the board's three coefficients
# for 1 - e^(-y), y < 1/16.


def _rounded_table(values) -> tuple[int, ...]:
    return tuple(int(v.to_integral_value()) for v in values)  # round half even, of 60-digit values


with localcontext() as _ctx:
    _ctx.prec = 60
    EXP_HI = _rounded_table(Decimal(k).exp() * U032 for k in range(-13, 13))
    EXPM1_MID = _rounded_table((1 - (Decimal(-j) / 16).exp()) * U032 for j in range(16))
#: the series' coefficients as the board holds them (U0.32: an offset, ~1, ~1/2)
EXP_SERIES = (5294, 4293434720, 2081624032)
#: arguments beyond which expk / expulr saturate
EXP_MAX_ARG, EXP_MIN_ARG = 363408, -340695


def _round64(x: int) -> int:
    return (x >> 32) + (1 if (x & MASK32) >= INT32_MAX else 0)


def _scale64(x: int, y: int) -> int:
    """x * y with y a U0.32, the low word's product rounded (utils.h)."""
    return (_round64((x & MASK32) * y) + (x >> 32) * y) & MASK64


def _coef_mult(c: int, x: int) -> int:
    return ((c * x) >> 32) & MASK32


def _exp_series(x: int) -> int:
    t = (EXP_SERIES[1] - _coef_mult(EXP_SERIES[2], x)) & MASK32
    return (_coef_mult(t, x) + EXP_SERIES[0]) & MASK32


def _expi64(n: int) -> int:
    """e^(n / 2^15) as U32.32: the whole part from the table, the fraction by the middle table and series."""
    z = n >> FRAC
    f = n - (z << FRAC)
    if f == 0:
        return EXP_HI[13 + z]
    z += 1
    f = ONE - f
    t = EXP_HI[13 + z]
    t = (t - _scale64(t, EXPM1_MID[f >> 11])) & MASK64
    return (t - _scale64(t, _exp_series((f & 0x7FF) << 17))) & MASK64


def expk(x_bits: int) -> int:
    """spinn_common ``expk``: S16.15 in, S16.15 out (U32.32 truncated by 17 bits)."""
    if x_bits > EXP_MAX_ARG:
        return INT32_MAX
    if x_bits < EXP_MIN_ARG:
        return 0
    return _wrap(_expi64(x_bits) >> 17)


def expulr(x_bits: int) -> int:
    """spinn_common ``expulr``: S16.15 in, U0.32 out (the low word of U32.32: e^0 gives 0)."""
    if x_bits > EXP_MAX_ARG:
        return INT32_MAX
    if x_bits < EXP_MIN_ARG:
        return 0
    return _expi64(x_bits) & MASK32


def ceil_accum(x_bits: int) -> int:
    """neuron_model_lif_impl.h ``lif_ceil_accum``."""
    return (x_bits >> FRAC) + (1 if x_bits & (ONE - 1) else 0)


def decay_s1615_to_u032(x: int, d: int) -> int:
    """decay.h: ``(uint32) (((uint64) x * d) >> 15)``."""
    return ((((x & MASK64) * d) & MASK64) >> FRAC) & MASK32


@dataclass(frozen=True)
class FixedConstants:
    """One population's constants as the core holds them (words)."""

    decay: dict  # receptor -> U0.32 (exponential synapses)
    init: dict  # receptor -> U0.32
    exp_tc: int  # S16.15
    R: int
    T_refract: int
    v_rest: int
    v_reset: int
    v_thresh: int
    v_init: int
    i_offset: int
    scaling_factor: int
    input_scale: int  # IF_curr_delta: kdivk(1, ts); 0 otherwise


def fixed_constants(pop, dt: float) -> FixedConstants:
    """What ``neuron_model_initialise``, ``decay_and_init`` and ``input_type_initialise`` compute."""
    m = pop.model
    delta = FIXED_MODELS[m.kind] == "delta"
    ts = kdivui(s1615(dt), 1)  # one step per timestep
    decay, init = {}, {}
    if not delta:
        for r in m.receptors:
            tau = s1615(m.tau(r))
            d = expulr(-kdivk(ts, tau))
            decay[r] = d
            init[r] = decay_s1615_to_u032(kdivk(tau, ts), ONE_ULR - d)
    tau_m = s1615(m.tau_m)
    return FixedConstants(
        decay=decay, init=init,
        exp_tc=expk(-kdivk(ts, tau_m)),
        R=kdivk(tau_m, s1615(m.cm)),
        T_refract=ceil_accum(kdivk(s1615(m.tau_refrac), ts)),
        v_rest=s1615(m.v_rest), v_reset=s1615(m.v_reset), v_thresh=s1615(m.v_thresh),
        v_init=s1615(m.v_rest if m.v_init is None else m.v_init), i_offset=s1615(m.i_offset),
        scaling_factor=s1615(getattr(m, "scaling_factor", 0.0)),
        input_scale=kdivk(ONE, ts) if delta else 0,
    )


def _power(w: float) -> int:
    p = 0 if w <= 0 else int(math.ceil(max(0.0, math.log2(w))))
    return p + 1 if 2**p <= w else p


def pynn_weight_factor(graph: Graph, post: str) -> float:
    """IR weight -> the PyNN weight sPyNNaker quantises (1 but for ``IF_curr_delta``)."""
    from backends.spinnaker.translation import weight_factor

    return weight_factor(graph.populations[post], graph.dt)


def ring_buffer_shifts(graph: Graph) -> dict[str, dict[str, int]]:
    """Per population and receptor, the left shift sPyNNaker picks for the ring buffer.

    sPyNNaker bounds the summed weight of one time step per receptor by
    ``max(sum over incoming projections of w_max * max fan-in, largest weight)``
    when every projection's delays are constant (no delay variance; one spike
    per pre neuron per step), and takes the smallest power of two above it.
    With varying delays it uses a statistical bound (Poisson rates, 5 sigma)
    instead; we then keep the worst case above, which can only give a larger
    shift (coarser weights, never saturation) — the structural test says which.
    Weights are PyNN's (:func:`pynn_weight_factor`). The largest weight never exceeds the sum (each
    projection's term is its largest weight times a fan-in of at least 1), so the sum is the bound.
    """
    totals: dict[str, dict[str, float]] = {}
    for proj in graph.projections:
        syn = graph.expand(proj)
        if len(syn) == 0:
            continue
        fan_in = int(np.bincount(syn.post).max())
        w_max = float(np.abs(syn.weight).max()) * pynn_weight_factor(graph, proj.post)
        t = totals.setdefault(proj.post, {})
        t[proj.receptor] = t.get(proj.receptor, 0.0) + w_max * fan_in
    return {name: {r: _power(totals.get(name, {}).get(r, 0.0)) for r in pop.model.receptors}
            for name, pop in graph.populations.items() if not pop.is_source}


def weight_scale(shift: int) -> float:
    """PyNN weight -> 16-bit synaptic word: ``rint(w * 2^(15 - shift))``."""
    return float(2 ** (FRAC - shift))


def quantise_weights(weights: np.ndarray, shift: int) -> np.ndarray:
    """The 16-bit weights sPyNNaker writes (``rint(|w| * scale) & 0xFFFF``) for PyNN weights ``weights``."""
    return (np.rint(np.abs(weights) * weight_scale(shift)).astype(np.int64) & 0xFFFF)


def stored_weights(weights: np.ndarray, shift: int) -> np.ndarray:
    """The weights (PyNN units) a board actually uses."""
    return quantise_weights(weights, shift) / weight_scale(shift)


def semd_drive(trig: np.ndarray, m: np.ndarray, scaling_factor: int) -> np.ndarray:
    """The sEMD's excitatory input: ``(I_trig * scaling_factor) * m``, the 7.4.1 .aplx's order."""
    return mul(mul(trig, scaling_factor), m)


def closed_form(v: np.ndarray, current: np.ndarray, c: FixedConstants) -> np.ndarray:
    """``lif_neuron_closed_form``: ``alpha = I * R + V_rest``, ``V = alpha - exp_TC * (alpha - V)``."""
    alpha = _wrap(mul(current, c.R) + c.v_rest)
    return _wrap(alpha - mul(_wrap(alpha - v), c.exp_tc))


#: Model kind -> the synapse type of the sPyNNaker core whose words this module computes (the membrane is
#: the LIF's closed form for each; checked against the core's C in tests/test_board_oracle.py). A model
#: without a row has no fixed-point prediction.
FIXED_MODELS = {"LIF": "exponential", "DeltaLIF": "delta", "TDE": "semd"}


class FixedNeurons:
    """State of one population of a :data:`FIXED_MODELS` model in S16.15 words (the float one's interface)."""

    def __init__(self, pop, dt: float, shifts: dict[str, int]):
        if pop.model.kind not in FIXED_MODELS:
            raise GraphError(f"population {pop.name!r}: model {pop.model.kind!r} has no fixed-point prediction",
                             fix="run it with precision float64, or add its core's arithmetic to FIXED_MODELS "
                                 f"in backends/reference/fixed_point.py (known: {', '.join(FIXED_MODELS)})")
        synapse = FIXED_MODELS[pop.model.kind]
        self.name = pop.name
        self.n = pop.size
        self.c = fixed_constants(pop, dt)
        self.tde = synapse == "semd"
        self.delta = synapse == "delta"
        self.receptors = pop.model.receptors
        self.shifts = shifts
        #: the host writes each neuron's initial v as an S16.15 word, as it writes v_init
        self.v_start = np.array([s1615(v) for v in pop.initial["v"]], dtype=np.int64) if "v" in pop.initial else None
        self.reset()

    def reset(self):
        n = self.n
        self.v_bits = self.v_start.copy() if self.v_start is not None else np.full(n, self.c.v_init, dtype=np.int64)
        self.refract = np.zeros(n, dtype=np.int64)
        self.I = {r: np.zeros(n, dtype=np.int64) for r in self.receptors}
        self.m = np.zeros(n, dtype=np.int64)
        self.trig_old = np.zeros(n, dtype=np.int64)

    @property
    def v(self) -> np.ndarray:
        return self.v_bits / ONE

    def update(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        """One timestep; ``inputs`` per receptor: the summed 16-bit words arriving this step."""
        c = self.c
        # 1. ring buffer -> synapse (neuron_transfer): saturated sum << shift, then the synapse's add
        for r, w in inputs.items():
            word = _wrap(np.minimum(np.rint(w).astype(np.int64), RING_MAX) << self.shifts[r])
            if self.delta:
                self.I[r] = _wrap(self.I[r] + word)
            else:
                self.I[r] = _wrap(self.I[r] + ((word * c.init[r]) >> 32))
        # 2. drive (the sEMD latch for TDE), membrane, threshold
        inh = self.I["inhibitory"]
        if self.tde:
            trig = self.I["trigger"]
            arm = (trig >= LATCH_BITS) & (self.m == 0) & (self.trig_old == 0)
            self.m = np.where(arm, self.I["facilitation"], self.m)
            self.m = np.where(trig < LATCH_BITS, 0, self.m)
            self.trig_old = trig.copy()
            drive = semd_drive(trig, self.m, c.scaling_factor)
        elif self.delta:
            drive = mul(self.I["excitatory"], c.input_scale)
            inh = mul(inh, c.input_scale)
        else:
            drive = self.I["excitatory"]
        active = self.refract <= 0
        current = _wrap(drive - inh + c.i_offset)
        self.v_bits = np.where(active, closed_form(self.v_bits, current, c), self.v_bits)
        self.refract = np.where(active, self.refract, self.refract - 1)
        spiked = self.v_bits >= c.v_thresh
        self.v_bits[spiked] = c.v_reset
        self.refract[spiked] = c.T_refract
        # 3. synapse shaping: truncating decay (reaches exactly 0 by itself); a delta synapse empties
        for r in self.receptors:
            if self.delta:
                self.I[r].fill(0)
            else:
                self.I[r] = (self.I[r] * c.decay[r]) >> 32
        return np.flatnonzero(spiked)
