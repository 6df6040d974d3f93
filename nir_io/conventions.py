"""How NIR's continuous-time neurons and our discrete-time models map onto each other.

NIR (time in seconds): ``CubaLIF``  ``tau_syn dI/dt = -I + w_in S``,
``tau_mem dv/dt = (v_leak - v) + r I``; ``LIF``  ``tau dv/dt = (v_leak - v) + r S``;
``IF``  ``dv/dt = r S``; a spike at ``v > v_threshold`` (frameworks differ on ``>=``)
sets ``v = v_reset``. ``S`` is the weighted input. What one spike is differs:

- ``dirac`` (NIR's own reading, Sinabs, our exports): a spike is a unit Dirac impulse.
  A CubaLIF current jumps by ``W w_in / tau_syn``; a LIF membrane by ``W r / tau``; an
  IF membrane by ``W r``. Time constants are kept (``tau[ms] = 1e3 tau[s]``) and our
  exact per-step integration (sPyNNaker's) is used.
- ``per-step`` (snnTorch, Norse): a spike is a pulse of height 1 over one step ``dt``
  and the ODEs are integrated by forward Euler: ``decay = 1 - dt / tau``, so the
  imported time constant is ``-dt / ln(1 - dt / tau)`` (our decay then equals the
  framework's), jumps are multiplied by ``dt``, and a CubaLIF jump is divided by our
  ``init`` factor so that the current after one step is exactly the framework's.

Biases (``Affine.bias``, ``Conv2d.bias``) are a constant input. NIR's biases may differ
per neuron, our ``i_offset`` is one value per population, so an imported network gets a
``bias`` neuron that fires every step and a projection whose weights give each neuron its
bias per step (what constant input adds in one step: ``w_in b dt / tau_syn`` to a current,
``(1 - exp_tc) r b`` or ``r b dt`` to a membrane).

Every function returns IR parameters (ms, nF, mV, nA) plus the factors from NIR weights to
IR weights, or NIR parameters plus the factor from IR weights to NIR weights.
"""

from __future__ import annotations

import math

import numpy as np

from snn_graph.errors import GraphError

#: NIR's spiking neuron nodes, the ones this module maps (``cubalif_to_lif``, ``lif_to_delta``, ``if_to_delta``)
NEURON_TYPES = ("CubaLIF", "LIF", "IF")
SPIKE_CONVENTIONS = ("dirac", "per-step")
PROFILES = ("exact", "snntorch", "norse")
#: snnTorch's importer and exporter hard-code one step = 1e-4 s.
SNNTORCH_DT_S = 1e-4
#: A leak-free NIR IF becomes a DeltaLIF with this membrane time constant (ms) unless told
#: otherwise: SpiNNaker-1 has no leak-free neuron and keeps exp(-dt/tau_m) in S16.15, where
#: 1 - 2**-15 is the largest value below 1, so tau_m must stay below ~32,768 steps.
IF_TAU_MS = 10_000.0


class NIRError(GraphError):
    """A NIR file, or a graph to write as one, that cannot be represented."""


def _euler_tau_ms(tau_s: np.ndarray, dt_s: float, what: str, node: str, file: str | None) -> np.ndarray:
    """The time constant (ms) whose exact per-step decay equals forward Euler's ``1 - dt/tau``."""
    tau_s = np.asarray(tau_s, dtype=np.float64)
    if (tau_s <= dt_s).any():
        raise NIRError(f"node {node!r}: {what} {tau_s.min():g} s is not longer than the step {dt_s:g} s: "
                       f"forward Euler's decay 1 - dt/tau would be <= 0", _where(file),
                       "pass a smaller --nir-dt, or --nir-spike dirac")
    return -(dt_s * 1e3) / np.log1p(-dt_s / tau_s)


def _where(file):
    from snn_graph.errors import Location

    return Location(file)


def cubalif_to_lif(p: dict, dt_ms: float, spike: str, node: str, file: str | None):
    """NIR CubaLIF arrays -> (LIF params per neuron, weight factor per neuron, bias factor per neuron).

    ``p`` has float64 arrays tau_syn, tau_mem, r, v_leak, v_threshold, v_reset, w_in."""
    dt_s = dt_ms * 1e-3
    if (p["r"] <= 0).any():
        raise NIRError(f"node {node!r}: CubaLIF r must be > 0, got {p['r'].min():g}", _where(file),
                       "a neuron with r <= 0 ignores its input")
    if spike == "dirac":
        tau_syn = p["tau_syn"] * 1e3
        tau_m = p["tau_mem"] * 1e3
    else:
        tau_syn = _euler_tau_ms(p["tau_syn"], dt_s, "tau_syn", node, file)
        tau_m = _euler_tau_ms(p["tau_mem"], dt_s, "tau_mem", node, file)
    decay = np.exp(-dt_ms / tau_syn)
    init = (tau_syn / dt_ms) * (1.0 - decay)
    if spike == "dirac":
        w = p["w_in"] / p["tau_syn"]  # current jump per unit weight
        bias = p["w_in"] * (1.0 - decay) / init  # a spike every step: steady I = w_in b
    else:
        w = p["w_in"] * dt_s / p["tau_syn"] / init
        bias = w.copy()  # the framework adds b to the current every step, as it adds W x
    params = dict(tau_m=tau_m, cm=tau_m / p["r"], v_rest=p["v_leak"], v_reset=p["v_reset"],
                  v_thresh=p["v_threshold"], tau_refrac=np.zeros_like(tau_m), tau_syn_E=tau_syn,
                  tau_syn_I=tau_syn)
    return params, w, bias


def lif_to_delta(p: dict, dt_ms: float, spike: str, node: str, file: str | None):
    """NIR LIF arrays (tau, r, v_leak, v_threshold, v_reset) -> (DeltaLIF params, weight factor, bias factor)."""
    dt_s = dt_ms * 1e-3
    if (p["r"] <= 0).any():
        raise NIRError(f"node {node!r}: LIF r must be > 0, got {p['r'].min():g}", _where(file),
                       "a neuron with r <= 0 ignores its input")
    tau_m = p["tau"] * 1e3 if spike == "dirac" else _euler_tau_ms(p["tau"], dt_s, "tau", node, file)
    exp_tc = np.exp(-dt_ms / tau_m)
    w = p["r"] / p["tau"] if spike == "dirac" else p["r"] * dt_s / p["tau"]
    bias = (1.0 - exp_tc) * p["r"]
    params = dict(tau_m=tau_m, cm=tau_m / p["r"], v_rest=p["v_leak"], v_reset=p["v_reset"],
                  v_thresh=p["v_threshold"], tau_refrac=np.zeros_like(tau_m))
    return params, w, bias


def if_to_delta(p: dict, dt_ms: float, spike: str, node: str, file: str | None, if_tau_ms: float = IF_TAU_MS):
    """NIR IF arrays (r, v_threshold, v_reset) -> (DeltaLIF params with tau_m = ``if_tau_ms``, factors)."""
    dt_s = dt_ms * 1e-3
    if (p["r"] <= 0).any():
        raise NIRError(f"node {node!r}: IF r must be > 0, got {p['r'].min():g}", _where(file),
                       "a neuron with r <= 0 ignores its input")
    tau_m = np.full_like(p["r"], float(if_tau_ms))
    w = p["r"].copy() if spike == "dirac" else p["r"] * dt_s
    bias = p["r"] * dt_s
    params = dict(tau_m=tau_m, cm=np.ones_like(tau_m), v_rest=np.zeros_like(tau_m), v_reset=p["v_reset"],
                  v_thresh=p["v_threshold"], tau_refrac=np.zeros_like(tau_m))
    return params, w, bias


# --------------------------------------------------------------------------- export

def _per_step_requirements(name: str, model, c, who: str) -> None:
    problems = []
    if model.v_reset != model.v_rest:
        problems.append(f"v_reset ({model.v_reset:g}) != v_rest ({model.v_rest:g}); {who} resets to its zero")
    if model.i_offset != 0.0:
        problems.append(f"i_offset {model.i_offset:g} != 0; {who} has no constant current")
    if c.T_refract != 0:
        problems.append(f"tau_refrac {model.tau_refrac:g} ms is {c.T_refract} step(s); {who} has no refractory "
                        f"period")
    if len(set(c.decay.values())) > 1:
        problems.append(f"tau_syn_E != tau_syn_I; {who} has one synaptic time constant")
    if problems:
        raise NIRError(f"population {name!r} cannot be written for {who}: " + "; ".join(problems),
                       fix="set tau_refrac: 0, v_reset = v_rest, i_offset: 0 and one tau_syn, "
                           "or use --nir-profile exact")


def lif_to_cubalif(name: str, model, dt_ms: float, profile: str) -> tuple[dict, float]:
    """An IR LIF -> (CubaLIF scalars, factor IR weight -> NIR weight)."""
    c = model.constants(dt_ms)
    if profile == "exact":
        tau_syn = model.tau_syn_E * 1e-3
        return dict(tau_syn=tau_syn, tau_mem=model.tau_m * 1e-3, r=c.R, v_leak=model.v_rest + c.R * model.i_offset,
                    v_threshold=model.v_thresh, v_reset=model.v_reset, w_in=tau_syn), 1.0
    alpha, beta = c.decay["excitatory"], c.exp_tc
    if profile == "norse":
        # Norse's from_nir: i += dt/tau_syn (w_in x - i), then v += dt/tau_mem (r i - v) (its LIFBox), with
        # dt = 1e-3 s by default; our step is the same dt. w_in = 1, r = R, the weight carries init.
        _per_step_requirements(name, model, c, "Norse")
        dt_s = dt_ms * 1e-3
        return dict(tau_syn=dt_s / (1.0 - alpha), tau_mem=dt_s / (1.0 - beta), r=c.R, v_leak=0.0,
                    v_threshold=model.v_thresh - model.v_rest, v_reset=0.0, w_in=1.0), \
            c.init["excitatory"] / (1.0 - alpha)
    _per_step_requirements(name, model, c, "snnTorch")
    dt_s = SNNTORCH_DT_S
    tau_syn, tau_mem = dt_s / (1.0 - alpha), dt_s / (1.0 - beta)
    return dict(tau_syn=tau_syn, tau_mem=tau_mem, r=tau_mem / dt_s, v_leak=0.0,
                v_threshold=model.v_thresh - model.v_rest, v_reset=0.0,
                w_in=tau_syn / dt_s), c.init["excitatory"] * (1.0 - beta) * c.R


def delta_to_lif(name: str, model, dt_ms: float, profile: str) -> tuple[dict, float]:
    """An IR DeltaLIF -> (NIR LIF scalars, factor IR weight -> NIR weight)."""
    c = model.constants(dt_ms)
    if profile == "exact":
        tau = model.tau_m * 1e-3
        return dict(tau=tau, r=c.R, v_leak=model.v_rest + c.R * model.i_offset, v_threshold=model.v_thresh,
                    v_reset=model.v_reset), tau / c.R
    if profile == "norse":
        # Norse's LIFBox ignores r: v += dt/tau (W x - v), so the weight carries 1 / (1 - exp_tc)
        _per_step_requirements(name, model, c, "Norse")
        dt_s = dt_ms * 1e-3
        return dict(tau=dt_s / (1.0 - c.exp_tc), r=1.0, v_leak=0.0, v_threshold=model.v_thresh - model.v_rest,
                    v_reset=0.0), 1.0 / (1.0 - c.exp_tc)
    _per_step_requirements(name, model, c, "snnTorch")
    dt_s = SNNTORCH_DT_S
    tau = dt_s / (1.0 - c.exp_tc)
    return dict(tau=tau, r=tau / dt_s, v_leak=0.0, v_threshold=model.v_thresh - model.v_rest, v_reset=0.0), 1.0


def uniform(values: np.ndarray, what: str, node: str, file: str | None, rtol: float = 1e-6) -> float:
    """The one value a per-neuron NIR parameter must hold for an IR population."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise NIRError(f"node {node!r}: {what} is empty", _where(file), "give the node at least one neuron")
    first = float(v[0])
    if not np.all(np.isfinite(v)):
        raise NIRError(f"node {node!r}: {what} is not finite", _where(file), "check the exporting framework's values")
    if np.any(np.abs(v - first) > rtol * max(abs(first), 1e-300)):
        raise NIRError(f"node {node!r}: {what} differs across its neurons ({np.unique(v).size} values, "
                       f"{v.min():g}..{v.max():g}); an IR population holds one value", _where(file),
                       "give every neuron of a layer the same value, or split the layer into several nodes")
    return first


def isclose(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300)
