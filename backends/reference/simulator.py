"""Reference simulator: exactly the discrete-time rules of DESIGN.md.

Every other backend is tested against this file. It follows sPyNNaker's C
implementation (``neuron_impl_standard.h``, ``neuron_model_lif_impl.h``,
``synapse_types_semd_impl.h``, ``exp_synapse_utils.h``). At step t:

1. For each population and receptor, the weights of the spikes emitted at
   step t - delay are summed (projections in declaration order, synapses in
   expansion order, as the board's ring buffer sums them), then
   ``I_r += sum * init_r``.
2. The model's step (``semantics.RULES``): the TDE latch and the LIF membrane update, threshold,
   reset, refractory; the Izhikevich midpoint step, threshold, reset.
3. ``I_r *= decay_r`` and currents below one S16.15 unit flush to exactly 0.

Spikes of SpikeSource populations at step t are their input events of step t.

``precision="fixed"`` swaps in sPyNNaker's S16.15 / U0.32 arithmetic and
16-bit weights (:mod:`backends.reference.fixed_point`) to predict a board run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snn_graph.graph import Graph, csr_indptr, current_offsets
from snn_graph.errors import GraphError
from snn_graph.program import Program, Recording, check_record_syn, check_record_v

from .semantics import RULES, Neurons, add_input, route_input


@dataclass
class _Route:
    """Synapses of one projection with one delay, in CSR order by pre neuron."""

    pre: str
    post: str
    receptor: str
    delay: int
    indptr: np.ndarray
    targets: np.ndarray
    weights: np.ndarray

    def input_from(self, spiking: np.ndarray, n_post: int) -> np.ndarray:
        """Summed weight per post neuron from the spiking pre neurons."""
        return route_input(self.indptr, self.targets, self.weights, spiking, n_post)


def _routes(graph: Graph) -> list[_Route]:
    routes = []
    for proj in graph.projections:
        syn = graph.expand(proj)
        n_pre = graph.populations[proj.pre].size
        for d, pre, post, weight in syn.by_delay():
            indptr = csr_indptr(pre, n_pre)
            routes.append(_Route(proj.pre, proj.post, proj.receptor, d, indptr, post, weight))
    return routes


#: steps of injected currents the reference expands at a time
CURRENT_BLOCK = 1024


class _Neurons(Neurons):
    """State of one population (its model's rule: :data:`backends.reference.semantics.RULES`)."""

    def __init__(self, pop, dt: float):
        if pop.model.kind not in RULES:
            raise GraphError(f"population {pop.name!r}: model {pop.model.kind!r} has no rule in the reference",
                             fix=f"add its step to RULES in backends/reference/semantics.py (known: {', '.join(RULES)})")
        super().__init__(pop.size, pop.constants(dt), pop.model.kind, pop.model.receptors, pop.initial)


class ReferenceProgram(Program):
    """The graph simulated step by step in float64 numpy."""

    target = "reference"

    PRECISIONS = ("float64", "fixed")

    def __init__(self, graph: Graph, record_v=(), progress: bool | None = None, precision: str = "float64",
                 ring_buffer_shifts: dict | None = None, record_syn=()):
        super().__init__(graph)
        if precision not in self.PRECISIONS:
            raise GraphError(f"unknown precision {precision!r} of the reference",
                             fix="use float64 (the specification) or fixed (sPyNNaker's S16.15 arithmetic)")
        self.precision = precision
        self.routes = _routes(graph)
        if precision == "fixed" and graph.currents:
            raise GraphError(f"current {graph.currents[0].label!r}: the fixed-point prediction has no current sources "
                             "(the board's current_source_*.h are not modelled)", fix="run it with precision float64")
        if precision == "fixed":
            from .fixed_point import FixedNeurons, pynn_weight_factor, quantise_weights, ring_buffer_shifts as shifts_of

            self.shifts = ring_buffer_shifts or shifts_of(graph)
            for r in self.routes:  # the 16-bit words of the PyNN weights the board sums (as float64 integers)
                pynn = r.weights * pynn_weight_factor(graph, r.post)
                r.weights = quantise_weights(pynn, self.shifts[r.post][r.receptor]).astype(np.float64)
            self.neurons = {n: FixedNeurons(p, self.dt, self.shifts[n])
                            for n, p in graph.populations.items() if not p.is_source}
        else:
            self.neurons = {n: _Neurons(p, self.dt) for n, p in graph.populations.items() if not p.is_source}
        self.record_v = check_record_v(graph, record_v)
        self.record_syn = check_record_syn(graph, record_syn)
        if self.record_syn and precision == "fixed":
            raise GraphError("recording the synapses is offered at precision float64 (the fixed-point state is the "
                             "board's words)", fix="record spikes and v, or run with precision float64")
        self.progress = progress
        self.max_delay = max((r.delay for r in self.routes), default=1)
        self.reset()

    def reset(self):
        self.t = 0
        for pop in self.neurons.values():
            pop.reset()
        # Spike history: ring of the last max_delay steps' spiking indices per population.
        empty = np.zeros(0, dtype=np.int64)
        self.history = {n: [empty] * (self.max_delay + 1) for n in self.graph.populations}

    def _advance(self, spikes, n_steps):
        from tqdm import tqdm

        (spikes,) = spikes  # one stream
        L = self.max_delay + 1
        # Source spikes grouped by step.
        src = {}
        for name, (steps, idx) in spikes.items():
            bounds = np.searchsorted(steps, np.arange(self.t, self.t + n_steps + 1))
            src[name] = (bounds, idx)
        out = {n: ([], []) for n in self.graph.populations}
        v_trace = {n: np.zeros((n_steps, self.neurons[n].n)) for n in self.record_v}
        syn_trace = {n: np.zeros((n_steps, 2, self.neurons[n].n)) for n in self.record_syn}
        injected = {}  # population -> its injected currents for steps k0 .. k0 + CURRENT_BLOCK - 1
        sizes = {n: p.size for n, p in self.graph.populations.items()}
        empty = np.zeros(0, dtype=np.int64)
        for k in tqdm(range(n_steps), desc="reference", unit="step", disable=self._no_bar(n_steps), leave=False):
            t = self.t + k
            inputs = {n: {} for n in self.neurons}
            for route in self.routes:
                if t - route.delay < 0:
                    continue
                fired = self.history[route.pre][(t - route.delay) % L]
                if len(fired) == 0:
                    continue
                w = route.input_from(fired, sizes[route.post])
                add_input(inputs[route.post], route.receptor, w)
            fired_now = {}
            for name, (bounds, idx) in src.items():
                fired_now[name] = idx[bounds[k]:bounds[k + 1]]
            if self.graph.currents and k % CURRENT_BLOCK == 0:  # a block at a time: a long run holds no dense array
                block = min(CURRENT_BLOCK, n_steps - k)
                injected = {n: off for n in self.neurons
                            if (off := current_offsets(self.graph, n, t, block)) is not None}
            for name, off in injected.items():
                self.neurons[name].bias = self.neurons[name].c.i_offset + off[k % CURRENT_BLOCK]
            for name, pop in self.neurons.items():
                fired_now[name] = pop.update(inputs[name])
                if name in v_trace:
                    v_trace[name][k] = pop.v
                if name in syn_trace:
                    syn_trace[name][k] = pop.I["excitatory"], pop.I["inhibitory"]
            for name, fired in fired_now.items():
                self.history[name][t % L] = fired
                if len(fired):
                    out[name][0].append(np.full(len(fired), t, dtype=np.int64))
                    out[name][1].append(fired.astype(np.int64))
            for name in self.graph.populations:
                if name not in fired_now:
                    self.history[name][t % L] = empty
        rec = {n: (np.concatenate(ts) if ts else empty.copy(), np.concatenate(ix) if ix else empty.copy())
               for n, (ts, ix) in out.items()}
        return [Recording(self.dt, self.t, n_steps, rec, v_trace, syn_trace)]

    def _no_bar(self, n_steps: int):
        if self.progress is None:
            return True if n_steps < 2000 else None  # None: tqdm shows it only on a terminal
        return not self.progress


def compile_reference(graph: Graph, **options) -> ReferenceProgram:
    return ReferenceProgram(graph, **options)
