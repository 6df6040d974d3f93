"""The neuron models as Norse functional steps: ``step(input, state, p, dt) -> (z, state)``.

As ``norse.torch.functional.lif`` writes them: a pure function, ``State`` and ``Parameters``
NamedTuples, the spike through Norse's ``threshold(x, p.method, p.alpha)`` so that its surrogate
gradients (``super``, ``triangle``, ``tanh``, ``circ``, ``heavi_erfc``; ``heaviside``: none) carry
the error back. What differs from Norse's own ``lif_feed_forward_step`` is the arithmetic, which
is the reference's (``backends/reference/semantics.py``, the rule of the same name), operation for
operation, so that a float64 run is the reference's bit for bit:

- ``input`` is a tuple of the summed arriving weights per receptor (model receptor order), and the
  currents step by the discrete constants of ``snn_graph`` (``I += w init``, later ``I *= decay``,
  then the 2**-15 flush), where Norse's forward Euler computes ``i + (-dt/tau) i``;
- the membrane takes sPyNNaker's closed form ``alpha - exp_tc (alpha - v)``, not ``v + dt/tau (...)``;
- a membrane *on* the threshold fires (``v >= v_th``, the board's), where Norse's ``heaviside`` of
  ``v - v_th`` does not; the surrogate is Norse's, on the same ``v - v_th``;
- the refractory countdown ``rho`` holds v as sPyNNaker does (Norse's ``lif_refrac`` also counts
  ``rho`` down by one a step).

Gradients flow through the currents, the membrane (not through its reset, as Norse's ``lif_step``
detaches the reset) and, by the surrogate, through every spike; through the TDE's gated product
``trigger x latched facilitation`` to both of its receptors.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from norse.torch.functional.threshold import threshold

from snn_graph.models import FLUSH_THRESHOLD, LATCH_THRESHOLD, Izhikevich

#: Norse's threshold methods (``norse.torch.functional.threshold``); ``heaviside`` has no gradient
SURROGATES = ("super", "triangle", "tanh", "circ", "heavi_erfc", "heaviside")


class LIFParameters(NamedTuple):
    """One population's discrete-time constants (``snn_graph.models.Constants``) as tensors, and Norse's
    surrogate (``method``, ``alpha``). Fields past ``alpha`` belong to one model each."""

    init: tuple  # per receptor: I += w * init
    decay: tuple  # per receptor: I *= decay
    R: torch.Tensor
    v_leak: torch.Tensor  # v_rest
    exp_tc: torch.Tensor
    v_th: torch.Tensor
    v_reset: torch.Tensor
    i_offset: torch.Tensor
    rho_reset: torch.Tensor  # T_refract (int64)
    method: str = "super"
    alpha: float = 100.0
    scaling_factor: torch.Tensor | None = None  # TDE
    e_rev_E: torch.Tensor | None = None  # CondLIF
    e_rev_I: torch.Tensor | None = None
    a: torch.Tensor | None = None  # Izhikevich
    b: torch.Tensor | None = None
    d: torch.Tensor | None = None


class LIFState(NamedTuple):
    """LIF, DeltaLIF, CondLIF: ``i`` one current (conductance) per receptor, ``rho`` steps left refractory."""

    v: torch.Tensor
    i: tuple
    rho: torch.Tensor


class TDEState(NamedTuple):
    """sEMD: ``i`` = (facilitation, trigger, inhibitory); ``m`` the latched facilitation; ``trig_old``
    the trigger current of the step before."""

    v: torch.Tensor
    i: tuple
    rho: torch.Tensor
    m: torch.Tensor
    trig_old: torch.Tensor


class IzhikevichState(NamedTuple):
    v: torch.Tensor
    i: tuple
    u: torch.Tensor  # recovery
    h: torch.Tensor  # this step's length: dt, 1.85 dt after a spike


class AlphaState(NamedTuple):
    """sPyNNaker's alpha synapse per receptor: linear term, exponential term, last input; ``i`` = lin * exp."""

    v: torch.Tensor
    i: tuple
    rho: torch.Tensor
    lin: tuple
    exp: tuple
    q: tuple


def spike(x: torch.Tensor, method: str, alpha: float) -> torch.Tensor:
    """``x >= 0`` as 0/1 (x = v - v_th: a membrane on the threshold fires) with the gradient of Norse's
    ``threshold(x, method, alpha)``: its value added and taken away, so the forward value is exact."""
    hard = (x >= 0).to(x.dtype)
    if method == "heaviside" or not (x.requires_grad and torch.is_grad_enabled()):
        return hard
    soft = threshold(x, method, alpha)
    return hard + (soft - soft.detach())


def _arrive(i: tuple, inputs: tuple, init: tuple) -> tuple:
    return tuple(c + w * k for c, w, k in zip(i, inputs, init))


def _decay(i: tuple, decay: tuple) -> tuple:
    """Each current decays; below one S16.15 unit it is exactly 0 (the flush the latch re-arms on)."""
    out = []
    for c, k in zip(i, decay):
        c = c * k
        out.append(torch.where(c.abs() < FLUSH_THRESHOLD, torch.zeros_like(c), c))
    return tuple(out)


def _membrane(current, v, rho, p: LIFParameters):
    """sPyNNaker's closed form outside the refractory period, the threshold, the reset."""
    alpha = current * p.R + p.v_leak  # the membrane's target for this step's current
    active = rho <= 0
    v = torch.where(active, alpha - p.exp_tc * (alpha - v), v)  # exact integration over one step
    rho = torch.where(active, rho, rho - 1)  # refractory: v held, one step counted off
    z = spike(v - p.v_th, p.method, p.alpha)
    fired = z.detach() > 0
    v = torch.where(fired, p.v_reset, v)
    rho = torch.where(fired, p.rho_reset, rho)
    return z, v, rho


def lif_step(input: tuple, state: LIFState, p: LIFParameters, dt: float):
    """PyNN IF_curr_exp (and IF_curr_delta, whose constants make one-step currents)."""
    i = _arrive(state.i, input, p.init)  # step 1: this step's arrivals
    z, v, rho = _membrane(i[0] - i[1] + p.i_offset, state.v, state.rho, p)  # step 2
    return z, LIFState(v, _decay(i, p.decay), rho)  # step 3


def cond_step(input: tuple, state: LIFState, p: LIFParameters, dt: float):
    """PyNN IF_cond_exp: the conductances times the driving force at this step's v, then the LIF membrane."""
    g = _arrive(state.i, input, p.init)
    exc = g[0] * (p.e_rev_E - state.v)
    inh = -g[1] * (p.e_rev_I - state.v)
    z, v, rho = _membrane(exc - inh + p.i_offset, state.v, state.rho, p)
    return z, LIFState(v, _decay(g, p.decay), rho)


def tde_step(input: tuple, state: TDEState, p: LIFParameters, dt: float):
    """sPyNNaker IF_curr_exp_sEMD: the latch, then the LIF membrane with drive trigger x m x scaling."""
    i = _arrive(state.i, input, p.init)
    fac, trig, inh = i
    arm = (trig >= LATCH_THRESHOLD) & (state.m == 0.0) & (state.trig_old == 0.0)
    m = torch.where(arm, fac, state.m)  # the facilitation latched at the trigger's onset
    m = torch.where(trig < LATCH_THRESHOLD, torch.zeros_like(m), m)  # released when the trigger fades
    drive = trig * m * p.scaling_factor  # the gated product; the facilitation itself injects nothing
    z, v, rho = _membrane(drive - inh + p.i_offset, state.v, state.rho, p)
    return z, TDEState(v, _decay(i, p.decay), rho, m, trig)


def izhikevich_step(input: tuple, state: IzhikevichState, p: LIFParameters, dt: float):
    """PyNN Izhikevich as sPyNNaker's IZK_curr_exp: the midpoint step of length h, v >= 30 fires, v = c, u += d;
    the step after a spike is 1.85 dt long."""
    i = _arrive(state.i, input, p.init)
    current = i[0] - i[1] + p.i_offset
    v, u, h = state.v, state.u, state.h
    pre = 140.0 + current - u
    alpha = pre + (5.0 + 0.04 * v) * v
    eta = v + h * alpha * 0.5  # the midpoint
    beta = h * (p.b * v - u) * p.a * 0.5
    v = v + h * (pre - beta + (5.0 + 0.04 * eta) * eta)
    u = u + p.a * h * (-u - beta + p.b * eta)
    z = spike(v - p.v_th, p.method, p.alpha)
    fired = z.detach() > 0
    v = torch.where(fired, p.v_reset, v)
    u = torch.where(fired, u + p.d, u)
    h = torch.where(fired, torch.full_like(h, dt * Izhikevich.TQ_OFFSET), torch.full_like(h, dt))
    return z, IzhikevichState(v, _decay(i, p.decay), u, h)


def alpha_step(input: tuple, state: AlphaState, p: LIFParameters, dt: float):
    """PyNN IF_curr_alpha as sPyNNaker's alpha synapse: a positive input sets q, bumps exp and lin (times
    1 - 1/exp); the current is lin x exp; the LIF membrane; then lin grows by q dt/tau^2 and exp decays."""
    lin, ex, q = list(state.lin), list(state.exp), list(state.q)
    for r, w in enumerate(input):
        pos = w > 0.0
        q[r] = torch.where(pos, w, q[r])
        ex[r] = torch.where(pos, ex[r] * p.decay[r] + 1.0, ex[r])
        safe = torch.where(pos, ex[r], torch.ones_like(ex[r]))  # exp >= 1 where an input came
        lin[r] = torch.where(pos, (lin[r] + w * p.init[r]) * (1.0 - 1.0 / safe), lin[r])
    i = tuple(a * b for a, b in zip(lin, ex))
    z, v, rho = _membrane(i[0] - i[1] + p.i_offset, state.v, state.rho, p)
    lin = tuple(a + b * k for a, b, k in zip(lin, q, p.init))
    return z, AlphaState(v, i, rho, lin, _decay(tuple(ex), p.decay), tuple(q))
