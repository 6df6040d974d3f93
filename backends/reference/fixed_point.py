"""Fixed-point mode of the reference: sPyNNaker's arithmetic on the board.

The float64 reference is the specification; this mode predicts how far a
SpiNNaker run departs from it. It follows, operation by operation, what the
sPyNNaker C code does with ``IF_curr_exp`` and ``IF_curr_exp_sEMD``
(``neuron_model_lif_impl.h``, ``exp_synapse_utils.h``, ``decay.h``,
``synapse_types_semd_impl.h``, ``synapses.c``):

- state and parameters are S16.15 ``accum`` (integers of 2^-15); the host
  encodes parameters with round-half-even (``DataType.S1615``);
- decays and the synaptic ``init`` factors are U0.32 (integers of 2^-32),
  computed on the core: ``decay = expulr(-kdivk(ts, tau))``,
  ``init = (kdivk(tau, ts) * (1 - decay)) >> 15``; ``exp_TC = expk(-ts/tau_m)``
  is S16.15 and ``R = kdivk(tau_m, cm)``;
- ``decay_s1615(x, d) = (x * d) >> 32`` truncates toward minus infinity, so a
  current reaches exactly 0 by itself (the float modes emulate this with the
  flush-to-zero rule);
- the membrane update rounds to nearest (``MULT_ROUND_NEAREST_ACCUM``); the
  sEMD product ``I_trig * m * scaling_factor`` is the compiler's accum
  multiply, truncating, left to right;
- weights are 16-bit integers ``rint(w * 2^(15 - shift))`` where ``shift`` is
  the per-population, per-receptor ring-buffer left shift sPyNNaker computes
  (:func:`ring_buffer_shifts`, a port of ``PopulationVertex.get_ring_buffer_shifts``
  for projections whose delays are constant, checked against sPyNNaker in the
  tests); the ring buffer sums them saturating at 0xFFFF and hands
  ``sum << shift`` to the synapse as S16.15.

Assumptions where the C library is not public in a readable form: ``kdivk``
truncates toward zero; ``expk``/``expulr`` return the correctly rounded value
of the exponential of their (already quantised) argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal

import numpy as np

from snn_graph.graph import Graph
from snn_graph.models import TDE

FRAC = 15
ONE = 1 << FRAC
U032 = 1 << 32
LATCH_BITS = 33  # 0.001k
RING_MAX = 0xFFFF


def s1615(x: float) -> int:
    """Host-side encoding of a parameter (spinn_front_end_common DataType.S1615)."""
    return int(round(Decimal(str(float(x))) * ONE))


def kdivk(a: int, b: int) -> int:
    """S16.15 division a / b, truncating toward zero."""
    q = abs(a << FRAC) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def expk(x_bits: int) -> int:
    return int(round(math.exp(x_bits / ONE) * ONE))


def expulr(x_bits: int) -> int:
    return min(int(round(math.exp(x_bits / ONE) * U032)), U032 - 1)


@dataclass(frozen=True)
class FixedConstants:
    """One population's constants as the core holds them (integers)."""

    decay: dict  # receptor -> U0.32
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


def fixed_constants(pop, dt: float) -> FixedConstants:
    m = pop.model
    ts = s1615(dt)
    decay, init = {}, {}
    for r in m.receptors:
        tau = s1615(m.tau(r))
        d = expulr(-kdivk(ts, tau))
        decay[r] = d
        init[r] = (kdivk(tau, ts) * (U032 - d)) >> FRAC
    tau_m = s1615(m.tau_m)
    refract = kdivk(s1615(m.tau_refrac), ts)
    return FixedConstants(
        decay=decay, init=init,
        exp_tc=expk(-kdivk(ts, tau_m)),
        R=kdivk(tau_m, s1615(m.cm)),
        T_refract=(refract >> FRAC) + (1 if refract & (ONE - 1) else 0),  # lif_ceil_accum
        v_rest=s1615(m.v_rest), v_reset=s1615(m.v_reset), v_thresh=s1615(m.v_thresh),
        v_init=s1615(m.v_rest if m.v_init is None else m.v_init), i_offset=s1615(m.i_offset),
        scaling_factor=s1615(getattr(m, "scaling_factor", 0.0)),
    )


def _power(w: float) -> int:
    p = 0 if w <= 0 else int(math.ceil(max(0.0, math.log2(w))))
    return p + 1 if 2**p <= w else p


def ring_buffer_shifts(graph: Graph) -> dict[str, dict[str, int]]:
    """Per population and receptor, the left shift sPyNNaker picks for the ring buffer.

    sPyNNaker bounds the summed weight of one time step per receptor by
    ``max(sum over incoming projections of w_max * max fan-in, largest weight)``
    when every projection's delays are constant (no delay variance; one spike
    per pre neuron per step), and takes the smallest power of two above it.
    With varying delays it uses a statistical bound (Poisson rates, 5 sigma)
    instead; we then keep the worst case above, which can only give a larger
    shift (coarser weights, never saturation) — the structural test says which.
    """
    totals: dict[str, dict[str, float]] = {}
    biggest: dict[str, dict[str, float]] = {}
    for proj in graph.projections:
        syn = graph.expand(proj)
        if len(syn) == 0:
            continue
        fan_in = int(np.bincount(syn.post).max())
        w_max = float(np.abs(syn.weight).max())
        t = totals.setdefault(proj.post, {})
        t[proj.receptor] = t.get(proj.receptor, 0.0) + w_max * fan_in
        b = biggest.setdefault(proj.post, {})
        b[proj.receptor] = max(b.get(proj.receptor, 0.0), w_max)
    shifts = {}
    for name, pop in graph.populations.items():
        if pop.is_source:
            continue
        shifts[name] = {r: _power(max(totals.get(name, {}).get(r, 0.0), biggest.get(name, {}).get(r, 0.0)))
                        for r in pop.model.receptors}
    return shifts


def weight_scale(shift: int) -> float:
    """Float weight (nA) -> 16-bit synaptic word: ``rint(w * 2^(15 - shift))``."""
    return float(2 ** (FRAC - shift))


def quantise_weights(weights: np.ndarray, shift: int) -> np.ndarray:
    """The 16-bit weights sPyNNaker writes (``rint(|w| * scale) & 0xFFFF``)."""
    return (np.rint(np.abs(weights) * weight_scale(shift)).astype(np.int64) & 0xFFFF)


def stored_weights(weights: np.ndarray, shift: int) -> np.ndarray:
    """The weights (nA) a board actually uses."""
    return quantise_weights(weights, shift) / weight_scale(shift)


class FixedNeurons:
    """State of one LIF or TDE population in S16.15 integers (same interface as the float one)."""

    def __init__(self, pop, dt: float, shifts: dict[str, int]):
        self.name = pop.name
        self.n = pop.size
        self.c = fixed_constants(pop, dt)
        self.tde = isinstance(pop.model, TDE)
        self.receptors = pop.model.receptors
        self.shifts = shifts
        self.reset()

    def reset(self):
        n = self.n
        self.v_bits = np.full(n, self.c.v_init, dtype=np.int64)
        self.refract = np.zeros(n, dtype=np.int64)
        self.I = {r: np.zeros(n, dtype=np.int64) for r in self.receptors}
        self.m = np.zeros(n, dtype=np.int64)
        self.trig_old = np.zeros(n, dtype=np.int64)

    @property
    def v(self) -> np.ndarray:
        return self.v_bits / ONE

    def update(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        c = self.c
        # 1. ring buffer -> synapse: saturating 16-bit sum, shifted to S16.15, times init (U0.32)
        for r, w in inputs.items():
            ring = np.minimum(np.rint(w).astype(np.int64), RING_MAX)
            self.I[r] += ((ring << self.shifts[r]) * c.init[r]) >> 32
        # 2. drive, membrane, threshold
        if self.tde:
            trig = self.I["trigger"]
            arm = (trig >= LATCH_BITS) & (self.m == 0) & (self.trig_old == 0)
            self.m = np.where(arm, self.I["facilitation"], self.m)
            self.m = np.where(trig < LATCH_BITS, 0, self.m)
            self.trig_old = trig.copy()
            drive = (((trig * self.m) >> FRAC) * c.scaling_factor) >> FRAC
        else:
            drive = self.I["excitatory"]
        current = drive - self.I["inhibitory"] + c.i_offset
        alpha = ((current * c.R + (1 << (FRAC - 1))) >> FRAC) + c.v_rest
        active = self.refract <= 0
        v_new = alpha - ((c.exp_tc * (alpha - self.v_bits) + (1 << (FRAC - 1))) >> FRAC)
        self.v_bits = np.where(active, v_new, self.v_bits)
        self.refract = np.where(active, self.refract, self.refract - 1)
        spiked = self.v_bits >= c.v_thresh
        self.v_bits[spiked] = c.v_reset
        self.refract[spiked] = c.T_refract
        # 3. truncating decay: reaches exactly 0 by itself
        for r in self.receptors:
            self.I[r] = (self.I[r] * c.decay[r]) >> 32
        return np.flatnonzero(spiked)

