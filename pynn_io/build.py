"""The declared PyNN network -> one IR graph, and the source spikes it is driven by.

Each Population becomes an IR population of shape ``(size,)`` named by its label; its parameters must
be one value per population (the IR's models are homogeneous); its initial v (and u) may differ per
neuron (the IR population's ``initial``). Each Projection
becomes one IR projection per (pre population, post population) it joins — a PopulationView or an
Assembly resolved to the populations behind it — with a ``Sparse`` connector holding PyNN's own
connections: the weight magnitudes as factors (the receptor gives the sign) and the delays in ms,
rounded to the step as NEST and sPyNNaker round them (with a warning). A projection that closes a
cycle is marked recurrent. ``SpikeSourceArray`` and ``SpikeSourcePoisson`` become ``SpikeSource``
populations whose spikes the :class:`Plan` hands to the program as events, one run() at a time.
"""

from __future__ import annotations

import itertools
import warnings

import networkx as nx
import numpy as np
from pyNN.parameters import Sequence

from snn_graph.connectors import Sparse
from snn_graph.errors import GraphError
from snn_graph.graph import Graph, Population as IRPopulation, Projection as IRProjection, StepCurrent
from snn_graph.models import AlphaLIF, Izhikevich as IRIzhikevich, make_model
from snn_graph.program import make_events

from .cells import CELLS, SpikeSourceArray, SpikeSourcePoisson
from .errors import PyNNError, Refused


def _one_value(pop, name: str, values) -> float:
    a = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(a) and not np.all(a == a[0]):
        raise Refused(f"population {pop.label!r}: {name} varies across its neurons ({a.min():g} to {a.max():g}); an "
                      "IR population holds one value per parameter", where=pop._where,
                      fix=f"give {name} one value, or split the population into populations of one value each")
    return float(a[0])


def ir_model(pop, dialect: str):
    """The IR model of one PyNN population (its parameters and initial values, one value each)."""
    row = CELLS[type(pop.celltype)]
    if row.model is IRIzhikevich and dialect != "spynnaker":
        raise Refused(f"population {pop.label!r}: PyNN's Izhikevich has delta synapses; the IR's is sPyNNaker's "
                      "IZK_curr_exp (exponential current synapses)", where=pop._where,
                      fix="run it as a pyNN.spiNNaker script (setup(dialect='spynnaker')), whose Izhikevich this is")
    if row.model.kind == "SpikeSource":
        return make_model("SpikeSource", {})
    params = {name: _one_value(pop, name, values) for name, values in pop._parameters.items() if name != "i_offset"}
    params["i_offset"] = 0.0 if bias_currents(pop) else _one_value(pop, "i_offset", pop._parameters["i_offset"])
    for var, value in pop._initial.items():
        if var in row.initial:
            params[row.initial[var]] = float(np.asarray(value, dtype=np.float64).reshape(-1)[0])
        elif np.any(np.asarray(value) != 0):
            raise Refused(f"population {pop.label!r}: initial {var} other than 0; the IR starts every current at 0",
                          where=pop._where, fix=f"leave {var} at 0")
    try:
        return make_model(row.model.kind, params)
    except GraphError as e:
        raise e.at(pop._where) from None


def bias_currents(pop) -> list[StepCurrent]:
    """A population whose ``i_offset`` differs per neuron: one constant current from step 0 per distinct
    nonzero value, into the neurons that have it (the bias each step is then ``0 + value``, bit for bit the
    value an ``i_offset`` of its own gives); [] where every neuron has the same."""
    if "i_offset" not in pop._parameters:
        return []
    a = np.broadcast_to(np.asarray(pop._parameters["i_offset"], dtype=np.float64), (pop.size,))
    if np.all(a == a[0]):
        return []
    return [StepCurrent(pop._ir_name, [0], [value], np.flatnonzero(a == value),
                        name=f"i_offset {value:g} nA of some neurons of {pop._ir_name}")
            for value in np.unique(a) if value != 0.0]


def ir_initial(pop) -> dict:
    """Per-neuron initial state (v, u) of a population whose neurons start apart; {} where they start alike."""
    row = CELLS[type(pop.celltype)]
    out = {}
    for var in row.initial:
        a = np.asarray(pop._initial[var], dtype=np.float64).reshape(-1)
        if len(a) and not np.all(a == a[0]):
            out[var] = a
    return out


def members(x) -> list:
    """(population, indices in it) of a Population, PopulationView or Assembly, in its own order."""
    if hasattr(x, "populations"):  # Assembly
        return [m for p in x.populations for m in members(p)]
    if hasattr(x, "grandparent"):  # PopulationView
        return [(x.grandparent, np.asarray(x.index_in_grandparent(np.arange(x.size)), dtype=np.int64))]
    return [(x, np.arange(x.size, dtype=np.int64))]


def _resolve(x, idx: np.ndarray):
    """Indices into ``x`` -> (population per index as a member number, index in that population, members)."""
    members_ = members(x)
    offsets = np.cumsum([0] + [len(i) for _, i in members_])
    which = np.searchsorted(offsets, idx, side="right") - 1
    local = np.empty(len(idx), dtype=np.int64)
    for m, (_, inds) in enumerate(members_):
        sel = which == m
        local[sel] = inds[idx[sel] - offsets[m]]
    return which, local, members_


def _delay_ms(prj, dt: float) -> np.ndarray:
    steps = np.round(prj._delay / dt)
    if np.any(np.abs(prj._delay / dt - steps) > 1e-9):
        warnings.warn(f"projection {prj.label!r}: delays rounded to whole steps of {dt:g} ms, as NEST and sPyNNaker "
                      "round them", stacklevel=2)
    if len(steps) and steps.min() < 1:
        raise PyNNError(f"projection {prj.label!r}: a delay of {prj._delay.min():g} ms is shorter than one step "
                        f"({dt:g} ms)", where=prj._where, fix=f"use delays of {dt:g} ms or more")
    return steps * dt


def weight_unit(post, graph_pop, receptor: str, dt: float, dialect: str) -> float:
    """IR weight per PyNN weight onto ``post``'s ``receptor``: 1 (nA, µS, or mV for PyNN's IF_curr_delta),
    except sPyNNaker's IF_curr_delta, whose weight adds ``weight / dt`` nA to the membrane's closed form:
    ``1 / (init dt)`` mV."""
    if dialect == "spynnaker" and CELLS[type(post.celltype)].model.kind == "DeltaLIF":
        return 1.0 / (graph_pop.constants(dt).init["excitatory"] * dt)
    return 1.0


def ir_projections(prj, dt: float, ff: nx.DiGraph, pops: dict, dialect: str) -> list[IRProjection]:
    """The IR projections of one PyNN projection, between the populations it joins."""
    pre_m, pre_i, pre_members = _resolve(prj.pre, prj._pre)
    post_m, post_i, post_members = _resolve(prj.post, prj._post)
    delay = _delay_ms(prj, dt)
    out = []
    groups = prj.receptor_groups()
    for (a, (pre_pop, _)), (b, (post_pop, _)), (receptor_type, signed) in \
            itertools.product(enumerate(pre_members), enumerate(post_members), groups):
        sel = (pre_m == a) & (post_m == b) & signed
        if not sel.any():
            continue
        if CELLS[type(post_pop.celltype)].model is AlphaLIF and dialect != "spynnaker":
            raise Refused(f"projection {prj.label!r} onto IF_curr_alpha {post_pop.label!r}: PyNN's (NEST's) alpha "
                          "current of one input peaks at its weight; the IR's is sPyNNaker's alpha synapse, which "
                          "peaks at weight / (e tau_syn) and approximates the sum of several inputs",
                          where=prj._where,
                          fix="run it as a pyNN.spiNNaker script (setup(dialect='spynnaker')) to get the board's, "
                              "or use IF_curr_exp")
        receptor = CELLS[type(post_pop.celltype)].receptors[receptor_type]
        pre, post = pre_pop._ir_name, post_pop._ir_name
        recurrent = pre == post or (post in ff and pre in ff and nx.has_path(ff, post, pre))
        if not recurrent:
            ff.add_edge(pre, post)
        name = prj.label if len(pre_members) * len(post_members) == 1 else f"{prj.label}[{pre}->{post}]"
        if len(groups) > 1:
            name = f"{name}[{receptor_type}]"
        factor = np.abs(prj._weight[sel]) * weight_unit(post_pop, pops[post], receptor, dt, dialect)
        out.append(IRProjection(pre, post, Sparse(pre_i[sel], post_i[sel], factor, delay[sel]),
                                receptor, 1.0, float(delay[sel].min()), name=name, recurrent=recurrent,
                                where=prj._where))
    return out


class Plan:
    """The spikes of the network's spike sources, handed out as events one run() at a time, and the
    currents of its current sources, lowered up to the end of each run."""

    def __init__(self, pops, dt: float, seed: int, current_sources=()):
        self.dt, self.seed = dt, seed
        self.pops = list(pops)
        self.current_sources = list(current_sources)
        self.read_arrays(pops)
        self.poisson = [p for p in pops if isinstance(p.celltype, SpikeSourcePoisson)]
        self.rewind()

    def read_arrays(self, pops) -> None:
        """The SpikeSourceArrays' spikes, as their times are now (they may change between runs)."""
        self.arrays = {p._ir_name: _spike_array(p, self.dt) for p in pops if isinstance(p.celltype, SpikeSourceArray)}

    def rewind(self) -> None:
        """Back to t = 0: the same Poisson spikes again."""
        self.rngs = {p._ir_name: np.random.default_rng([self.seed, k]) for k, p in enumerate(self.poisson)}

    def currents(self, until: int) -> list[StepCurrent]:
        """Every (source, population) pair's StepCurrent for the steps below ``until`` (a noisy source's
        draws come from its own generator, the same whatever the runs' lengths)."""
        out = [c for p in self.pops for c in bias_currents(p)]
        for k, source in enumerate(self.current_sources):
            steps, amps = source.lower(self.dt, until, np.random.default_rng([self.seed, 1 << 20, k]))
            for pop, idx in source._targets:
                whole = len(idx) == pop.size and np.array_equal(idx, np.arange(pop.size))
                try:
                    out.append(StepCurrent(pop._ir_name, steps, amps, None if whole else idx,
                                           name=f"{type(source).__name__}[{k}]->{pop._ir_name}"))
                except GraphError as e:
                    raise e.at(source._where) from None
        return out

    def events(self, start: int, stop: int) -> dict:
        out = {}
        for name, (steps, idx) in self.arrays.items():
            sel = (steps >= start) & (steps < stop)
            out[name] = _events(steps[sel], idx[sel], self.dt)
        for p in self.poisson:
            out[p._ir_name] = _events(*self._poisson(p, start, stop), self.dt)
        return out

    def _poisson(self, p, start: int, stop: int):
        t = np.arange(start, stop)[:, None] * self.dt
        rate, t0, dur = (np.broadcast_to(np.asarray(p._parameters[k], dtype=np.float64), (p.size,))
                         for k in ("rate", "start", "duration"))
        prob = np.where((t >= t0) & (t < t0 + dur), rate * self.dt / 1000.0, 0.0)
        fired = self.rngs[p._ir_name].random((stop - start, p.size)) < prob
        steps, idx = np.nonzero(fired)
        return steps + start, idx


def _spike_array(pop, dt: float):
    """(steps, neuron) of a SpikeSourceArray's spike times, sorted by step, one per neuron and step; a time
    off the grid goes to the next step (sPyNNaker's ``_as_numpy_ticks`` rounds up, NEST delivers it there)."""
    value = pop._parameters["spike_times"]
    seqs = [value] * pop.size if isinstance(value, Sequence) else list(value)  # one Sequence: every neuron's
    times = [np.asarray(s.value, dtype=np.float64) for s in seqs]
    idx = np.concatenate([np.full(len(t), k, dtype=np.int64) for k, t in enumerate(times)]) if times else \
        np.zeros(0, np.int64)
    t = np.concatenate(times) if times else np.zeros(0)
    if len(t) and (not np.isfinite(t).all() or t.min() < 0):
        raise PyNNError(f"SpikeSourceArray {pop.label!r}: spike times must be finite and >= 0 ms", where=pop._where,
                        fix="give times in ms from 0")
    exact = np.round(t / dt, 9)
    steps = np.ceil(exact).astype(np.int64)  # off the grid: the next step, as sPyNNaker's and NEST's sources do
    if np.any(steps != exact):
        warnings.warn(f"SpikeSourceArray {pop.label!r}: {int(np.sum(steps != exact))} spike time(s) off the grid of "
                      f"{dt:g} ms moved to the next step, as sPyNNaker and NEST move them", stacklevel=2)
    key = np.unique(steps * pop.size + idx)
    if len(key) < len(t):
        warnings.warn(f"SpikeSourceArray {pop.label!r}: {len(t) - len(key)} spike(s) fall in a step where the same "
                      f"neuron already fires and were merged (one spike per neuron per step of {dt:g} ms)",
                      stacklevel=2)
    return key // pop.size, key % pop.size


def _events(steps: np.ndarray, idx: np.ndarray, dt: float) -> np.ndarray:
    """Source spikes as the program's events: x = neuron, y = 0, t at the start of the step (µs)."""
    t_us = np.round(steps * dt * 1000.0).astype(np.int64)
    return make_events(idx, np.zeros(len(idx), np.int64), t_us, np.ones(len(idx), np.int64))


def build(state) -> tuple[Graph, Plan]:
    """The IR graph of everything declared, and the plan of its sources' spikes."""
    pops = {p._ir_name: IRPopulation(p._ir_name, (p.size,), ir_model(p, state.dialect), where=p._where,
                                     initial=ir_initial(p)) for p in state.populations}
    ff = nx.DiGraph()
    ff.add_nodes_from(pops)
    projections = [ir for prj in state.projections if len(prj)
                   for ir in ir_projections(prj, state.dt, ff, pops, state.dialect)]
    plan = Plan(state.populations, state.dt, state.seed, state.current_sources)
    graph = Graph(pops, projections, dt=state.dt, name=state.name,
                  metadata={"allow_unreached": True, "front_end": f"PyNN ({state.dialect})", "seed": state.seed},
                  currents=plan.currents(state.steps))
    return graph, plan


def compile_state(state) -> None:
    """Build the graph and compile it for the state's target (at the first run, or after a change)."""
    if state.compiler is None:
        raise PyNNError("no target to compile for: pynn_io builds the IR only",
                        fix="import snn_compile.pynn as sim (it compiles for sim.setup(target=...))")
    graph, plan = build(state)
    state.horizon = 0
    recorded = {key: [p._ir_name for p in state.populations
                      if any(v.name in names and ids for v, ids in p.recorder.recorded.items())]
                for key, names in (("record_v", ("v",)), ("record_syn", ("gsyn_exc", "gsyn_inh")))}
    options = dict(state.options, **{k: names for k, names in recorded.items() if names})
    state.program = state.compiler(graph, state.target, **options)
    state.graph, state.plan, state.changed = graph, plan, False
