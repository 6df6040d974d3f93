"""The IR: what a network is, independent of any simulator."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from . import limits
from .connectors import Connector, ConnectorError, Expansion, LateralInhibition
from .errors import GraphError, Location, suggest
from .models import LIF, SpikeSource, TDE, Constants, ALL_RECEPTORS


@dataclass(frozen=True)
class Population:
    """``shape`` like (128, 128) or (channels, height, width); neuron index is row-major
    (``y * width + x``, then ``c * height * width``)."""

    name: str
    shape: tuple[int, ...]
    model: object  # SpikeSource | LIF | TDE
    where: Location | None = field(default=None, compare=False, repr=False)
    #: per-neuron initial state where it differs across the population: ``{"v": array}`` (and ``"u"`` of an
    #: Izhikevich population), each one value per neuron; else every neuron starts at the model's v_init / u_init
    initial: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        if not self.shape or not all(isinstance(s, int) and s > 0 for s in self.shape) or len(self.shape) > 3:
            raise GraphError(f"population {self.name!r}: shape must be 1 to 3 positive integers, got "
                             f"{list(self.shape)}", self.where,
                             "write shape: [64, 64], shape: [8] or shape: [channels, height, width]")
        if limits.over("neurons", math.prod(self.shape)):
            raise GraphError(f"population {self.name!r}: shape {list(self.shape)} is {math.prod(self.shape):,} "
                             f"neurons, more than the limit of {limits.limit('neurons'):,}", self.where,
                             limits.how_to_raise("neurons"))
        self._check_initial()
        if getattr(self.model, "polarity", None) == "channels" and (len(self.shape) != 3 or self.shape[0] != 2):
            raise GraphError(f"population {self.name!r}: a polarity-channels source has shape [2, height, width], "
                             f"got {list(self.shape)}", self.where,
                             "write shape: [2, H, W], or use polarity: both for a single-channel grid")

    def _check_initial(self) -> None:
        allowed = [var for var, param in self.INITIAL.items() if hasattr(self.model, param)]
        arrays = {}
        for var, values in self.initial.items():
            if var not in allowed:
                raise GraphError(f"population {self.name!r}: no initial state {var!r} for {self.model.kind}", self.where,
                                 f"its per-neuron initial state: {', '.join(allowed) or 'none (a source)'}")
            a = np.asarray(values, dtype=np.float64).reshape(-1)
            if len(a) != math.prod(self.shape) or not np.isfinite(a).all():
                raise GraphError(f"population {self.name!r}: initial {var} needs {math.prod(self.shape)} finite values, "
                                 f"got {len(a)}", self.where, f"give one {var} per neuron")
            arrays[var] = a
        object.__setattr__(self, "initial", arrays)

    #: per-neuron initial state variable -> the model parameter it overrides
    INITIAL = {"v": "v_init", "u": "u_init"}

    def initial_array(self, var: str, default: float) -> np.ndarray:
        """Each neuron's initial ``var`` (v, u): from ``initial`` where given, else ``default`` (the constants')."""
        return self.initial[var].copy() if var in self.initial else np.full(self.size, float(default))

    @property
    def size(self) -> int:
        return math.prod(self.shape)  # not np.prod: a closed loop asks once per package, and numpy costs µs

    @property
    def params(self) -> dict:
        return self.model.to_dict()

    @property
    def is_source(self) -> bool:
        return isinstance(self.model, SpikeSource)

    def constants(self, dt: float) -> Constants:
        return self.model.constants(dt)


@dataclass(frozen=True)
class Synapses:
    """Explicit synapses of one projection: the ground truth backends agree on."""

    pre: np.ndarray
    post: np.ndarray
    weight: np.ndarray  # magnitude (nA); the receptor gives the sign
    delay: np.ndarray  # whole steps >= 1

    def __len__(self) -> int:
        return len(self.pre)

    def delay_groups(self):
        """(delay, synapse indices) per distinct delay, ascending, the indices in CSR order (by pre
        neuron, expansion order within one): the summation order every exact backend follows."""
        for d in np.unique(self.delay):
            sel = np.flatnonzero(self.delay == d)
            yield int(d), sel[np.argsort(self.pre[sel], kind="stable")]

    def by_delay(self):
        """(delay, pre, post, weight) per distinct delay, ascending, synapses in CSR order (:meth:`delay_groups`)."""
        for d, order in self.delay_groups():
            yield d, self.pre[order], self.post[order], self.weight[order]


def csr_indptr(pre: np.ndarray, n_pre: int) -> np.ndarray:
    """Row pointers of synapses sorted by pre neuron (``by_delay``'s order): neuron i's synapses
    are ``indptr[i]:indptr[i + 1]``."""
    indptr = np.zeros(n_pre + 1, dtype=np.int64)
    np.cumsum(np.bincount(pre, minlength=n_pre), out=indptr[1:])
    return indptr


@dataclass(frozen=True)
class Projection:
    """``pre`` -> ``post`` through ``connector``; effective weight per synapse
    is ``weight * connector factor``; ``delay`` in ms (a whole number of steps)."""

    pre: str
    post: str
    connector: Connector
    receptor: str = "excitatory"
    weight: float = 1.0
    delay: float = 1.0
    name: str = ""
    recurrent: bool = False
    where: Location | None = field(default=None, compare=False, repr=False)

    @property
    def label(self) -> str:
        return self.name or f"{self.pre}->{self.post}"


def delay_steps(delay_ms, dt: float, what: str, where: Location | None = None) -> np.ndarray:
    """Delays in ms -> whole steps >= 1, refusing anything else."""
    d = np.atleast_1d(np.asarray(delay_ms, dtype=np.float64))
    steps = np.round(d / dt)
    if (d <= 0).any():
        bad = d[d <= 0][0]
        raise GraphError(f"{what}: delay {bad:g} ms is not positive", where,
                         f"delays are whole steps >= 1: use delay: {dt:g} or more")
    off = np.abs(d / dt - steps) > 1e-9
    if off.any():
        bad = d[off][0]
        raise GraphError(f"{what}: delay {bad:g} ms is not a whole number of steps of dt = {dt:g} ms", where,
                         f"use a multiple of {dt:g}, e.g. {max(1, round(bad / dt)) * dt:g}")
    return steps.astype(np.int64)


def _at(p: Projection, key: str) -> Location | None:
    """The line of one field of a projection loaded from YAML, else the projection's."""
    return getattr(p, "_lines", {}).get(key, p.where)


@dataclass(frozen=True, eq=False)
class StepCurrent:
    """A current (nA) injected into ``neurons`` (None: all) of ``population``: ``amplitudes[k]`` from step
    ``steps[k]`` until the next change, 0 before the first. PyNN's DC, step, AC and noisy current sources
    all become this (an AC or noisy one changes every step). Each step, a neuron's bias is its model's
    ``i_offset`` plus the sum of its currents' amplitudes (``current_offsets``), added to the synaptic drive
    where ``i_offset`` is (sPyNNaker's ``current_source_get_offset``)."""

    population: str
    steps: np.ndarray
    amplitudes: np.ndarray
    neurons: np.ndarray | None = None
    name: str = ""

    def __post_init__(self):
        steps = np.asarray(self.steps).reshape(-1)
        amps = np.asarray(self.amplitudes, dtype=np.float64).reshape(-1)
        what = f"current {self.label!r}"
        if len(steps) != len(amps):
            raise GraphError(f"{what}: {len(steps)} steps but {len(amps)} amplitudes", fix="give one amplitude per step")
        if len(steps) and (np.any(steps != np.round(steps)) or steps.min() < 0 or np.any(np.diff(steps) <= 0)):
            raise GraphError(f"{what}: steps must be whole, >= 0 and increasing", fix="sort the change times")
        if not np.isfinite(amps).all():
            raise GraphError(f"{what}: amplitudes must be finite numbers (nA)", fix="check the amplitudes")
        object.__setattr__(self, "steps", steps.astype(np.int64))
        object.__setattr__(self, "amplitudes", amps)
        if self.neurons is not None:
            object.__setattr__(self, "neurons", np.asarray(self.neurons, dtype=np.int64).reshape(-1))

    @property
    def label(self) -> str:
        return self.name or f"current->{self.population}"

    def values(self, t0: int, n_steps: int) -> np.ndarray:
        """The amplitude in each step t0 .. t0 + n_steps - 1."""
        k = np.searchsorted(self.steps, np.arange(t0, t0 + n_steps), side="right") - 1
        return np.where(k >= 0, self.amplitudes[np.maximum(k, 0)], 0.0)


def current_offsets(graph: "Graph", name: str, t0: int, n_steps: int) -> np.ndarray | None:
    """Each neuron's injected current in steps t0 .. t0 + n_steps - 1, shape (n_steps, size), summed in
    the graph's order of currents (from 0.0); None where no current reaches the population."""
    mine = [c for c in graph.currents if c.population == name]
    if not mine:
        return None
    out = np.zeros((n_steps, graph.populations[name].size))
    for c in mine:
        v = c.values(t0, n_steps)[:, None]
        if c.neurons is None:
            out += v
        else:
            np.add.at(out, (slice(None), c.neurons), v)
    return out


@dataclass
class Graph:
    """Named populations and projections, plus ``dt`` (ms) and free metadata.

    ``metadata["allow_unreached"] = True`` lets a population that nothing drives stand (refused
    otherwise, as a likely mistake in a YAML file); the PyNN front end sets it, since a script may
    record a population at rest."""

    populations: dict[str, Population]
    projections: list[Projection]
    dt: float = 1.0
    name: str = "network"
    metadata: dict = field(default_factory=dict)
    source_file: str | None = field(default=None, compare=False, repr=False)
    #: currents injected into neurons (PyNN's current sources), in the order their amplitudes are summed
    currents: list = field(default_factory=list, compare=False)

    def __post_init__(self):
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise GraphError(f"dt must be a positive number of ms, got {self.dt!r}",
                             Location(self.source_file), "write dt: 1.0")
        for key, pop in self.populations.items():  # backends name a population by either: they must agree
            if pop.name != key:
                raise GraphError(f"the population under the key {key!r} is named {pop.name!r}",
                                 Location(self.source_file), "key each population by its own name")
        if limits.over("neurons", self.n_neurons):
            raise GraphError(f"the network has {self.n_neurons:,} neurons, more than the limit of "
                             f"{limits.limit('neurons'):,}", Location(self.source_file), limits.how_to_raise("neurons"))
        for p in self.projections:
            self._check_projection(p)
        for c in self.currents:
            self._check_current(c)
        self._check_topology()

    def _check_current(self, c: "StepCurrent") -> None:
        if c.population not in self.populations:
            raise GraphError(f"current {c.label!r}: unknown population {c.population!r}", None,
                             suggest(c.population, self.populations))
        pop = self.populations[c.population]
        if pop.is_source:
            raise GraphError(f"current {c.label!r}: {c.population!r} is a SpikeSource and takes no current", None,
                             "inject into a population of a neuron model")
        if c.neurons is not None and len(c.neurons) and (c.neurons.min() < 0 or c.neurons.max() >= pop.size):
            raise GraphError(f"current {c.label!r}: a neuron index is not in 0..{pop.size - 1}", None,
                             f"{c.population!r} has {pop.size} neurons")

    def _check_projection(self, p: Projection) -> None:
        where = p.where
        for end in ("pre", "post"):
            name = getattr(p, end)
            if name not in self.populations:
                raise GraphError(f"projection {p.label!r}: unknown {end} population {name!r}", _at(p, end),
                                 suggest(name, self.populations))
        post = self.populations[p.post]
        if post.is_source:
            raise GraphError(f"projection {p.label!r}: {p.post!r} is a SpikeSource and cannot receive synapses",
                             where, "project onto a population of a neuron model")
        receptors = post.model.receptors
        if p.receptor not in receptors:
            raise GraphError(
                f"projection {p.label!r}: receptor {p.receptor!r} does not exist on {post.model.kind} "
                f"population {p.post!r}", _at(p, "receptor"),
                f"{post.model.kind} receptors are: {', '.join(receptors)}",
            )
        if isinstance(p.weight, bool) or not isinstance(p.weight, (int, float)) or not math.isfinite(p.weight):
            raise GraphError(f"projection {p.label!r}: weight must be a number, got {p.weight!r}", _at(p, "weight"),
                             "write weight: 0.5")
        if p.weight < 0:
            raise GraphError(f"projection {p.label!r}: negative weight {p.weight}", _at(p, "weight"),
                             "weights are magnitudes; the receptor gives the sign: "
                             "use receptor: inhibitory with a positive weight")
        delay_steps(p.delay, self.dt, f"projection {p.label!r}", _at(p, "delay"))
        if isinstance(p.connector, LateralInhibition) and p.pre != p.post:
            raise GraphError(f"projection {p.label!r}: LateralInhibition must connect a population to itself",
                             where, f"set post: {p.pre}")
        pre_shape = self.populations[p.pre].shape
        try:
            p.connector.check(pre_shape, post.shape)
        except ConnectorError as e:
            raise ConnectorError(f"projection {p.label!r}: {e.what}", _at(p, "connector"), e.fix) from None
        n_syn = p.connector.max_synapses(pre_shape, post.shape)
        if limits.over("synapses", n_syn):
            raise ConnectorError(f"projection {p.label!r}: {p.connector.kind} from {list(pre_shape)} to "
                                 f"{list(post.shape)} makes up to {n_syn:,} synapses, more than the limit of "
                                 f"{limits.limit('synapses'):,}", _at(p, "connector"), limits.how_to_raise("synapses"))

    def topology(self) -> nx.MultiDiGraph:
        g = nx.MultiDiGraph()
        g.add_nodes_from(self.populations)
        for i, p in enumerate(self.projections):
            g.add_edge(p.pre, p.post, key=i, recurrent=p.recurrent)
        return g

    def _feedforward(self) -> nx.DiGraph:
        g = nx.DiGraph()
        g.add_nodes_from(self.populations)
        g.add_edges_from((p.pre, p.post) for p in self.projections if not p.recurrent)
        return g

    def _check_topology(self) -> None:
        ff = self._feedforward()
        try:
            cycle = nx.find_cycle(ff)
        except nx.NetworkXNoCycle:
            cycle = None
        if cycle:
            names = [u for u, _ in cycle]
            first = next(p for p in self.projections if not p.recurrent and (p.pre, p.post) == cycle[0][:2])
            raise GraphError(
                f"projections form a cycle {' -> '.join(names + [names[0]])} that is not declared recurrent",
                first.where, "add recurrent: true to the projection that closes the loop",
            )
        if self.metadata.get("allow_unreached") is True:  # a PyNN script may declare a population nothing drives
            return
        # what can fire: the inputs, populations driven by their own bias current or an injected one, and
        # everything downstream of them
        driven = [n for n, p in self.populations.items() if p.is_source or getattr(p.model, "i_offset", 0.0) != 0.0
                  or any(c.population == n for c in self.currents)]
        reach, topology = set(driven), self.topology()
        for s in driven:
            reach |= nx.descendants(topology, s)
        for name, pop in self.populations.items():
            if name in reach:
                continue
            raise GraphError(f"population {name!r} is reached by no input and has no i_offset: it can never fire",
                             pop.where, "connect it from an input population, give it i_offset, or remove it")

    # ------------------------------------------------------------------ views
    def layer_order(self) -> list[str]:
        """Populations in feed-forward order (recurrent projections ignored)."""
        return list(nx.lexicographical_topological_sort(self._feedforward(),
                                                         key=list(self.populations).index))

    @property
    def n_neurons(self) -> int:
        return sum(p.size for p in self.populations.values())

    def sources(self) -> list[Population]:
        return [p for p in self.populations.values() if p.is_source]

    def expand(self, p: Projection) -> Synapses:
        """Explicit synapses of ``p``: pre, post, weight magnitude, delay in steps."""
        ex: Expansion = p.connector.expand(self.populations[p.pre].shape, self.populations[p.post].shape)
        weight = p.weight * ex.factor
        delay_ms = ex.delay if ex.delay is not None else np.full(len(ex), float(p.delay))
        delays = delay_steps(delay_ms, self.dt, f"projection {p.label!r}", p.where) if len(ex) else \
            np.zeros(0, dtype=np.int64)
        return Synapses(ex.pre.astype(np.int64), ex.post.astype(np.int64), weight.astype(np.float64), delays)

    def constants(self) -> dict[str, Constants]:
        return {n: p.constants(self.dt) for n, p in self.populations.items() if not p.is_source}
