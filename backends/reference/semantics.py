"""The step rules of DESIGN.md in numpy float64, with nothing else of the project.

This module imports numpy only, so that a process in another interpreter (the Lava
runner, in its own Python 3.10 / numpy 1.26 environment) executes the very same
operations as the reference, in the same order: the same sums, the same products,
no ``exp`` (the constants come in computed). The reference simulator uses it; so
does ``backends/lava/models``.
"""

from __future__ import annotations

import numpy as np

#: One unit of sPyNNaker's S16.15 ``accum`` (= ``snn_graph.models.FLUSH_THRESHOLD``).
FLUSH_THRESHOLD = 2.0**-15
#: The board's 0.001k (= ``snn_graph.models.LATCH_THRESHOLD``).
LATCH_THRESHOLD = 33 * 2.0**-15


def route_input(indptr: np.ndarray, targets: np.ndarray, weights: np.ndarray, spiking: np.ndarray,
                n_post: int) -> np.ndarray:
    """Summed weight per post neuron from the spiking pre neurons of one route (CSR by pre
    neuron): rows in spike order, synapses in expansion order within a row."""
    starts = indptr[spiking]
    lengths = indptr[spiking + 1] - starts
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(n_post)
    # Positions of all synapses of the spiking rows, rows in spike order.
    offsets = np.repeat(starts - np.cumsum(lengths) + lengths, lengths) + np.arange(total)
    return np.bincount(targets[offsets], weights=weights[offsets], minlength=n_post)


def add_input(acc: dict, receptor: str, w: np.ndarray) -> None:
    """Routes onto one receptor are summed in route order."""
    acc[receptor] = acc[receptor] + w if receptor in acc else w


class Neurons:
    """State of one population of a stateful model. ``c`` has the fields of ``snn_graph.models.Constants``
    (``init`` and ``decay`` dicts by receptor); ``kind`` picks the model's row of :data:`RULES`."""

    def __init__(self, n: int, c, kind: str, receptors: tuple, initial: dict | None = None):
        self.n = n
        self.c = c
        self.rule = rule(kind)
        self.receptors = tuple(receptors)
        self.initial = dict(initial or {})  # per-neuron initial state (v, u) where the population gives one
        self.reset()

    def reset(self):
        n = self.n
        start = self.initial
        self.v = np.array(start["v"], dtype=np.float64) if "v" in start else np.full(n, self.c.v_init)
        self.refract = np.zeros(n, dtype=np.int64)
        self.I = {r: np.zeros(n) for r in self.receptors}
        #: this step's bias: i_offset, plus the injected currents where a graph has them (set per step)
        self.bias = self.c.i_offset
        for var, initial in self.rule.state.items():
            setattr(self, var, np.array(start[var], dtype=np.float64) if var in start else np.full(n, initial(self.c)))

    def update(self, inputs: dict) -> np.ndarray:
        """One step: this step's arriving weights (step 1), the model's drive and membrane (step 2),
        the currents' decay and flush (step 3); a model whose synapses are shaped otherwise brings its own
        arrival and shaping (Rule.arrive, Rule.shape). Returns the indices that fired."""
        c = self.c
        if self.rule.arrive is not None:
            self.rule.arrive(self, inputs, c)
        else:
            for r, w in inputs.items():
                self.I[r] += w * c.init[r]
        spiked = self.rule.step(self, c)
        if self.rule.shape is not None:
            self.rule.shape(self, c)
            return np.flatnonzero(spiked)
        for r in self.receptors:
            I = self.I[r] * c.decay[r]
            I[np.abs(I) < FLUSH_THRESHOLD] = 0.0
            self.I[r] = I
        return np.flatnonzero(spiked)


def _lif_membrane(n: Neurons, c, current: np.ndarray) -> np.ndarray:
    """sPyNNaker's closed form outside the refractory period, threshold, reset (neuron_model_lif_impl.h)."""
    alpha = current * c.R + c.v_rest
    active = n.refract <= 0
    n.v = np.where(active, alpha - c.exp_tc * (alpha - n.v), n.v)
    n.refract = np.where(active, n.refract, n.refract - 1)
    spiked = n.v >= c.v_thresh
    n.v[spiked] = c.v_reset
    n.refract[spiked] = c.T_refract
    return spiked


def lif_step(n: Neurons, c) -> np.ndarray:
    """LIF and DeltaLIF: the excitatory current drives the membrane."""
    return _lif_membrane(n, c, n.I["excitatory"] - n.I["inhibitory"] + n.bias)


def cond_step(n: Neurons, c) -> np.ndarray:
    """CondLIF: the conductances times the driving force at this step's v (input_type_conductance.h),
    then the LIF membrane."""
    exc = n.I["excitatory"] * (c.e_rev_E - n.v)
    inh = -n.I["inhibitory"] * (c.e_rev_I - n.v)
    return _lif_membrane(n, c, exc - inh + n.bias)


def tde_step(n: Neurons, c) -> np.ndarray:
    """TDE: the sEMD latch (synapse_types_semd_impl.h) makes the drive, then the LIF membrane."""
    trig = n.I["trigger"]
    arm = (trig >= LATCH_THRESHOLD) & (n.m == 0.0) & (n.trig_old == 0.0)
    n.m = np.where(arm, n.I["facilitation"], n.m)
    n.m = np.where(trig < LATCH_THRESHOLD, 0.0, n.m)
    n.trig_old = trig.copy()
    drive = trig * n.m * c.scaling_factor
    return _lif_membrane(n, c, drive - n.I["inhibitory"] + n.bias)


def izh_step(n: Neurons, c) -> np.ndarray:
    """Izhikevich: sPyNNaker's midpoint step of length h (neuron_model_izh_impl.h), threshold, reset; the
    step after a spike is 1.85 dt long (snn_graph.models.Izhikevich)."""
    current = n.I["excitatory"] - n.I["inhibitory"] + n.bias
    v, u, h = n.v, n.u, n.h
    pre = 140.0 + current - u
    alpha = pre + (5.0 + 0.04 * v) * v
    eta = v + h * alpha * 0.5
    beta = h * (c.b * v - u) * c.a * 0.5
    v = v + h * (pre - beta + (5.0 + 0.04 * eta) * eta)
    u = u + c.a * h * (-u - beta + c.b * eta)
    spiked = v >= c.v_thresh
    n.v = np.where(spiked, c.v_reset, v)
    n.u = np.where(spiked, u + c.d, u)
    n.h = np.where(spiked, c.dt * IZH_TQ_OFFSET, c.dt)
    return spiked


def alpha_arrive(n: Neurons, inputs: dict, c) -> None:
    """sPyNNaker's add_input_alpha for each receptor with a positive summed input (q = input;
    exp <- exp decay + 1; lin <- (lin + input dt/tau^2) (1 - 1/exp), with the new exp), then each
    receptor's current lin * exp (synapse_types_alpha_impl.h)."""
    for r, short in (("excitatory", "exc"), ("inhibitory", "inh")):
        lin, ex, q = getattr(n, f"lin_{short}"), getattr(n, f"exp_{short}"), getattr(n, f"q_{short}")
        w = inputs.get(r)
        if w is not None:
            pos = w > 0.0
            q = np.where(pos, w, q)
            ex = np.where(pos, ex * c.decay[r] + 1.0, ex)
            safe = np.where(pos, ex, 1.0)  # exp >= 1 where an input came; no division elsewhere
            lin = np.where(pos, (lin + w * c.init[r]) * (1.0 - 1.0 / safe), lin)
        setattr(n, f"lin_{short}", lin)
        setattr(n, f"exp_{short}", ex)
        setattr(n, f"q_{short}", q)
        n.I[r] = lin * ex


def alpha_shape(n: Neurons, c) -> None:
    """sPyNNaker's alpha_shaping: the linear term grows by the last input, the exponential decays (flushed)."""
    for r, short in (("excitatory", "exc"), ("inhibitory", "inh")):
        setattr(n, f"lin_{short}", getattr(n, f"lin_{short}") + getattr(n, f"q_{short}") * c.init[r])
        ex = getattr(n, f"exp_{short}") * c.decay[r]
        ex[np.abs(ex) < FLUSH_THRESHOLD] = 0.0
        setattr(n, f"exp_{short}", ex)


class Rule:
    """A model's row: its state beyond v, the refractory timer and the currents (name -> initial value
    from the constants), its step (drive and membrane: step 2 of DESIGN.md), and, for synapses shaped
    otherwise than the exponential, its own arrival (step 1) and shaping (step 3)."""

    def __init__(self, step, arrive=None, shape=None, **state):
        self.step = step
        self.arrive, self.shape = arrive, shape
        self.state = state


#: The board's ``SIMPLE_TQ_OFFSET`` (= ``snn_graph.models.Izhikevich.TQ_OFFSET``).
IZH_TQ_OFFSET = 1.85

#: Model kind -> its rule: the specification every target's own table cites.
RULES = {
    "LIF": Rule(lif_step),
    "DeltaLIF": Rule(lif_step),
    "CondLIF": Rule(cond_step),
    "AlphaLIF": Rule(lif_step, alpha_arrive, alpha_shape,
                     **{f"{v}_{r}": (lambda c: 0.0) for r in ("exc", "inh") for v in ("lin", "exp", "q")}),
    "TDE": Rule(tde_step, m=lambda c: 0.0, trig_old=lambda c: 0.0),
    "Izhikevich": Rule(izh_step, u=lambda c: c.u_init, h=lambda c: c.dt),
}


def rule(kind: str) -> Rule:
    if kind not in RULES:
        raise ValueError(f"model {kind!r} has no rule in backends/reference/semantics.py (RULES: "
                         f"{', '.join(RULES)}): add its step there first")
    return RULES[kind]
