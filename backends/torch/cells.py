"""Neuron cells as pure step functions, in the style of Norse.

``step(inputs, state, params) -> (spikes, state)`` with ``State`` and
``Params`` NamedTuples of tensors (params broadcast over the batch). The
update order is sPyNNaker's (DESIGN.md, and the reference simulator):
arriving weights, TDE latch, membrane closed form / refractory countdown,
threshold and reset, then current decay with flush to zero. Every operation
is the same IEEE operation, in the same order, as the numpy reference, so
float64 results are bit-identical.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from snn_graph.models import FLUSH_THRESHOLD, LATCH_THRESHOLD, Izhikevich

IZH_TQ_OFFSET = Izhikevich.TQ_OFFSET


class Params(NamedTuple):
    """Per-neuron constants of a block (tensors of shape (n,)), from snn_graph's Constants."""

    init: tuple  # per receptor, in the model's receptor order
    decay: tuple
    R: torch.Tensor
    v_rest: torch.Tensor
    exp_tc: torch.Tensor
    v_thresh: torch.Tensor
    v_reset: torch.Tensor
    i_offset: torch.Tensor
    T_refract: torch.Tensor  # int64
    scaling_factor: torch.Tensor | None = None  # TDE only
    a: torch.Tensor | None = None  # Izhikevich only: a, b, d and the step dt
    b: torch.Tensor | None = None
    d: torch.Tensor | None = None
    dt: torch.Tensor | None = None
    u_init: torch.Tensor | None = None
    e_rev_E: torch.Tensor | None = None  # CondLIF only: the reversal potentials
    e_rev_I: torch.Tensor | None = None


class LIFState(NamedTuple):
    v: torch.Tensor
    refract: torch.Tensor  # int64
    I: tuple  # per receptor (excitatory, inhibitory)


class TDEState(NamedTuple):
    v: torch.Tensor
    refract: torch.Tensor
    I: tuple  # (facilitation, trigger, inhibitory)
    m: torch.Tensor  # latched facilitation (the "multiplicator")
    trig_old: torch.Tensor


class IzhState(NamedTuple):
    v: torch.Tensor
    refract: torch.Tensor  # stays 0: the model has no refractory period
    I: tuple  # (excitatory, inhibitory)
    u: torch.Tensor  # recovery variable
    h: torch.Tensor  # this step's length (1.85 dt after a spike)


class AlphaState(NamedTuple):
    v: torch.Tensor
    refract: torch.Tensor
    I: tuple  # per receptor (excitatory, inhibitory): this step's current lin * exp
    lin: tuple  # per receptor: sPyNNaker's linear term, exponential term and last input
    exp: tuple
    q: tuple


def _arrive(I: tuple, inputs: tuple, init: tuple) -> tuple:
    return tuple(i if w is None else i + w * k for i, w, k in zip(I, inputs, init))


def _membrane(drive, inh, v, refract, p):
    """Closed-form LIF outside refractoriness, threshold, reset."""
    current = drive - inh + p.i_offset
    alpha = current * p.R + p.v_rest
    active = refract <= 0
    v = torch.where(active, alpha - p.exp_tc * (alpha - v), v)
    refract = torch.where(active, refract, refract - 1)
    spikes = v >= p.v_thresh
    v = torch.where(spikes, p.v_reset, v)
    refract = torch.where(spikes, p.T_refract, refract)
    return spikes, v, refract


def _decay(I: tuple, decay: tuple) -> tuple:
    out = []
    for i, d in zip(I, decay):
        i = i * d
        out.append(torch.where(i.abs() < FLUSH_THRESHOLD, torch.zeros_like(i), i))
    return tuple(out)


def lif_step(inputs: tuple, state: LIFState, p: Params):
    """PyNN IF_curr_exp; ``inputs`` = summed arriving weights per receptor (or None)."""
    I = _arrive(state.I, inputs, p.init)
    spikes, v, refract = _membrane(I[0], I[1], state.v, state.refract, p)
    return spikes, LIFState(v, refract, _decay(I, p.decay))


def cond_step(inputs: tuple, state: LIFState, p: Params):
    """PyNN IF_cond_exp: the conductances times the driving force at this step's v, then the LIF membrane."""
    I = _arrive(state.I, inputs, p.init)
    exc = I[0] * (p.e_rev_E - state.v)
    inh = -I[1] * (p.e_rev_I - state.v)
    spikes, v, refract = _membrane(exc, inh, state.v, state.refract, p)
    return spikes, LIFState(v, refract, _decay(I, p.decay))


def alpha_state(v_init, batch: int) -> AlphaState:
    v = v_init.expand(batch, -1).clone()
    zeros = tuple(torch.zeros_like(v) for _ in range(2))
    return AlphaState(v, torch.zeros(v.shape, dtype=torch.int64, device=v.device), zeros, zeros, zeros, zeros)


def alpha_step(inputs: tuple, state: AlphaState, p: Params):
    """PyNN IF_curr_alpha as sPyNNaker's alpha synapse (snn_graph.models.AlphaLIF): a positive input sets q,
    bumps exp, and lin (times 1 - 1/exp); the current is lin * exp; then the LIF membrane; then lin grows by
    q, exp decays."""
    lin, ex, q = list(state.lin), list(state.exp), list(state.q)
    for r, w in enumerate(inputs):
        if w is None:
            continue
        pos = w > 0.0
        q[r] = torch.where(pos, w, q[r])
        ex[r] = torch.where(pos, ex[r] * p.decay[r] + 1.0, ex[r])
        safe = torch.where(pos, ex[r], torch.ones_like(ex[r]))
        lin[r] = torch.where(pos, (lin[r] + w * p.init[r]) * (1.0 - 1.0 / safe), lin[r])
    I = tuple(a * b for a, b in zip(lin, ex))
    spikes, v, refract = _membrane(I[0], I[1], state.v, state.refract, p)
    lin = tuple(a + b * k for a, b, k in zip(lin, q, p.init))
    ex = _decay(tuple(ex), p.decay)
    return spikes, AlphaState(v, refract, I, lin, ex, tuple(q))


def tde_step(inputs: tuple, state: TDEState, p: Params):
    """sPyNNaker IF_curr_exp_sEMD: the latch, then the LIF membrane."""
    I = _arrive(state.I, inputs, p.init)
    fac, trig, inh = I
    arm = (trig >= LATCH_THRESHOLD) & (state.m == 0.0) & (state.trig_old == 0.0)
    m = torch.where(arm, fac, state.m)
    m = torch.where(trig < LATCH_THRESHOLD, torch.zeros_like(m), m)
    drive = trig * m * p.scaling_factor
    spikes, v, refract = _membrane(drive, inh, state.v, state.refract, p)
    return spikes, TDEState(v, refract, _decay(I, p.decay), m, trig)


def izh_step(inputs: tuple, state: IzhState, p: Params):
    """PyNN Izhikevich as sPyNNaker's IZK_curr_exp: the midpoint step of length h, threshold, reset."""
    I = _arrive(state.I, inputs, p.init)
    current = I[0] - I[1] + p.i_offset
    v, u, h = state.v, state.u, state.h
    pre = 140.0 + current - u
    alpha = pre + (5.0 + 0.04 * v) * v
    eta = v + h * alpha * 0.5
    beta = h * (p.b * v - u) * p.a * 0.5
    v = v + h * (pre - beta + (5.0 + 0.04 * eta) * eta)
    u = u + p.a * h * (-u - beta + p.b * eta)
    spikes = v >= p.v_thresh
    v = torch.where(spikes, p.v_reset, v)
    u = torch.where(spikes, u + p.d, u)
    h = torch.where(spikes, p.dt * IZH_TQ_OFFSET, p.dt).expand_as(v)
    return spikes, IzhState(v, state.refract, _decay(I, p.decay), u, h)


def lif_state(v_init, batch: int, n_receptors: int) -> LIFState:
    # Distinct tensors: the fused CPU kernel updates state in place.
    v = v_init.expand(batch, -1).clone()
    return LIFState(v, torch.zeros(v.shape, dtype=torch.int64, device=v.device),
                    tuple(torch.zeros_like(v) for _ in range(n_receptors)))


def izh_state(p: Params, v_init, batch: int) -> IzhState:
    v = v_init.expand(batch, -1).clone()
    return IzhState(v, torch.zeros(v.shape, dtype=torch.int64, device=v.device),
                    tuple(torch.zeros_like(v) for _ in range(2)), p.u_init.expand(batch, -1).clone(),
                    p.dt.expand(batch, -1).clone())


def tde_state(v_init, batch: int) -> TDEState:
    v = v_init.expand(batch, -1).clone()
    return TDEState(v, torch.zeros(v.shape, dtype=torch.int64, device=v.device),
                    tuple(torch.zeros_like(v) for _ in range(3)), torch.zeros_like(v), torch.zeros_like(v))
