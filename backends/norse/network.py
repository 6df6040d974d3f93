"""The graph as one ``torch.nn.Module`` of Norse cells and synapse modules, and back.

``NorseNetwork.step(inputs, state) -> (spikes, state)`` advances one step of ``dt`` as the
reference does (DESIGN.md): every projection delivers the spikes its pre population emitted
``delay`` steps before (summed per receptor in the graph's order of projections, synapses in CSR
order), then every population's cell steps. ``forward(x, state)`` runs the steps of a time-first
input ``(T, batch, n)``, as Norse's ``SNN`` modules do, and returns the spikes of every population.
The state is a :class:`NetworkState` NamedTuple, ``None`` at the start, as for any Norse module.

Weights chosen by ``trainable`` are ``torch.nn.Parameter``s: ``to_module`` builds the module,
``to_graph`` writes its weights back into a graph that YAML, NIR, the SpiNNaker deployment and the
fixed-point prediction then take like any other.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import torch

from snn_graph.connectors import Sparse
from snn_graph.errors import GraphError, suggest
from snn_graph.graph import Graph, current_offsets

from .functional import SURROGATES
from .models import NeuronCell

#: how a trainable projection's weights are parameters: one gain (a factor on the projection's weight), one factor
#: per post neuron (shared by every synapse onto it: the readout's 8 x 36 over the DS populations' projections),
#: or each synapse's weight
GRANULARITIES = ("gain", "post", "synapse")
DTYPES = {"float64": torch.float64, "float32": torch.float32}
#: pre x post entries up to which exact=False sums a projection as a dense matrix product
DENSE_LIMIT = 1 << 22


class NetworkState(NamedTuple):
    t: int  # the next step
    cells: dict  # population -> its cell's state
    spikes: dict  # population -> its last spikes, newest first, as many steps as its longest delay
    batch: int = 1  # the streams it holds


class Synapses(torch.nn.Module):
    """The synapses of one projection with one delay: ``out[b, post_k] += x[b, pre_k] w_k`` over the synapses
    k in CSR order, summed in that order (the reference's) into each post neuron. With ``exact=False`` and a
    small projection, one dense matrix product instead (faster to train; its rounding is the BLAS's)."""

    def __init__(self, k: int, pre: str, post: str, receptor: int, delay: int, index: np.ndarray, syn, n_pre: int,
                 n_post: int, exact: bool, device):
        super().__init__()
        self.projection, self.pre_pop, self.post_pop = k, pre, post
        self.receptor, self.delay, self.n_post = receptor, delay, n_post
        self.register_buffer("index", torch.as_tensor(index, device=device))  # into the projection's synapses
        self.register_buffer("pre", torch.as_tensor(syn.pre[index], device=device))
        self.register_buffer("post", torch.as_tensor(syn.post[index], device=device))
        self.dense = not exact and n_pre * n_post <= DENSE_LIMIT
        self.n_pre = n_pre
        self._flat = {}  # batch -> flat (batch x synapse) target indices

    def prepare(self, w: torch.Tensor) -> torch.Tensor:
        """What :meth:`forward` takes from this route's weights ``w`` (in its CSR order): ``w`` itself, or the
        dense (n_pre, n_post) matrix of a dense route (built once per forward of the network, not per step)."""
        if not self.dense:
            return w
        return w.new_zeros(self.n_pre, self.n_post).index_put((self.pre, self.post), w, accumulate=True)

    def forward(self, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """Summed arriving weight per post neuron (B, n_post) from spikes ``x`` (B, n_pre) through ``w``
        (:meth:`prepare`'s)."""
        if self.dense:
            return x @ w
        B = x.shape[0]
        if B not in self._flat:
            rows = torch.arange(B, device=x.device)[:, None] * self.n_post
            self._flat[B] = (rows + self.post[None, :]).reshape(-1)
        contrib = (x[:, self.pre] * w).reshape(-1)
        return x.new_zeros(B * self.n_post).index_add(0, self._flat[B], contrib).view(B, self.n_post)

    def extra_repr(self) -> str:
        return f"{self.pre_pop} -> {self.post_pop}, receptor {self.receptor}, delay {self.delay}, {len(self.pre)} synapses"


class NorseNetwork(torch.nn.Module):
    """A graph as Norse modules: ``cells`` (one :class:`~.models.NeuronCell` per population of a neuron model),
    ``routes`` (one :class:`Synapses` per projection and delay), ``weights`` (the trainable parameters, by
    projection label)."""

    def __init__(self, graph: Graph, dtype: str = "float64", device: str = "cpu", surrogate: str = "super",
                 alpha: float = 100.0, trainable=None, exact: bool = True):
        super().__init__()
        if dtype not in DTYPES:
            raise GraphError(f"unknown dtype {dtype!r} for the norse target", fix="use float64 or float32")
        if surrogate not in SURROGATES:
            raise GraphError(f"unknown surrogate {surrogate!r}", fix=f"use one of Norse's threshold methods: "
                                                                   f"{', '.join(SURROGATES)}")
        device = torch.device(device)
        if device.type == "cuda" and not torch.cuda.is_available():
            raise GraphError(f"device {str(device)!r} asked for, but this torch sees no CUDA GPU",
                             fix="use device cpu, or a CUDA build of torch on a machine with a GPU")
        self.graph, self.dt = graph, graph.dt
        self.dtype, self.device = DTYPES[dtype], device
        self.train_spec = _trainable(graph, trainable)
        self.cells = torch.nn.ModuleDict({n: NeuronCell(p, graph.dt, self.dtype, device, surrogate, alpha)
                                          for n, p in graph.populations.items() if not p.is_source})
        self.sources = [p.name for p in graph.sources()]
        self.weights = torch.nn.ParameterDict()
        self.routes = torch.nn.ModuleList()
        # trained projection -> its synapses' weights as built; a gain's connector factors; a factor's post neurons
        self._fixed, self._factor, self._post = {}, {}, {}
        sizes = {n: p.size for n, p in graph.populations.items()}
        for k, proj in enumerate(graph.projections):
            syn = graph.expand(proj)
            weight = torch.as_tensor(syn.weight, dtype=self.dtype, device=device)
            how = self.train_spec.get(k)
            if how is not None:
                self._fixed[k] = weight
            key = parameter_name(graph, k)
            if how == "gain":
                factor = proj.connector.expand(graph.populations[proj.pre].shape, graph.populations[proj.post].shape)
                self._factor[k] = torch.as_tensor(factor.factor, dtype=self.dtype, device=device)
                self.weights[key] = torch.nn.Parameter(torch.ones((), dtype=self.dtype, device=device))
            elif how == "post":
                self._post[k] = torch.as_tensor(syn.post, device=device)
                self.weights[key] = torch.nn.Parameter(torch.ones(sizes[proj.post], dtype=self.dtype, device=device))
            elif how == "synapse":
                self.weights[key] = torch.nn.Parameter(weight.clone())
            receptor = graph.populations[proj.post].model.receptors.index(proj.receptor)
            for d, index in syn.delay_groups():
                route = Synapses(k, proj.pre, proj.post, receptor, d, index, syn, sizes[proj.pre], sizes[proj.post],
                                 exact, device)
                if how is None:  # a route not trained holds what forward takes, once
                    route.register_buffer("fixed", route.prepare(weight[route.index]))
                self.routes.append(route)
        self.memory = {n: max((r.delay for r in self.routes if r.pre_pop == n), default=0) for n in graph.populations}
        self._initial = {key: theta.detach().clone() for key, theta in self.weights.items()}  # to_graph's "unchanged"
        self._currents = {c.population for c in graph.currents}

    def _apply(self, fn, recurse=True):
        """``.to()``, ``.cuda()``, ``.double()``: the cells' constants and the synapses' weights are made for one
        device and dtype, as Norse's parameter tuples are; moving part of them would compute nonsense."""
        raise GraphError("a NorseNetwork stays on the device and dtype it was built for",
                         fix="build it where you want it: to_module(graph, device='cuda', dtype='float32')")

    # ------------------------------------------------------------------ weights
    def projection_weights(self, k: int) -> torch.Tensor:
        """The weights of projection ``k``'s synapses in expansion order (``graph.expand``), as the module
        computes them: the trainable parameters where it has them (a projection not trained: its expansion, made
        again; the routes hold their own part of it)."""
        how = self.train_spec.get(k)
        if how is None:
            return torch.as_tensor(self.graph.expand(self.graph.projections[k]).weight, dtype=self.dtype,
                                   device=self.device)
        theta = self.weights[parameter_name(self.graph, k)]
        if how == "gain":  # (weight x gain) x factor: what the graph holds after to_graph, operation for operation
            return (self.graph.projections[k].weight * theta) * self._factor[k]
        if how == "post":
            return self._fixed[k] * theta[self._post[k]]
        return theta

    def clamp_(self) -> "NorseNetwork":
        """Keep every trained weight a magnitude (>= 0), as the graph's weights are: call after each optimiser
        step. A gain or a per-post factor scales non-negative weights, so it is clamped at 0 itself."""
        with torch.no_grad():
            for theta in self.weights.values():
                theta.clamp_(min=0.0)
        return self

    # ------------------------------------------------------------------ running
    def initial_state(self, batch: int) -> NetworkState:
        probe = (torch.zeros(batch, 1, dtype=self.dtype, device=self.device),)
        cells = {n: cell.initial_state(probe) for n, cell in self.cells.items()}
        spikes = {n: tuple(torch.zeros(batch, self.graph.populations[n].size, dtype=self.dtype, device=self.device)
                           for _ in range(m)) for n, m in self.memory.items()}
        return NetworkState(0, cells, spikes, batch)

    def route_weights(self) -> list:
        """What each route's forward takes (:meth:`Synapses.prepare`), from the parameters as they are now."""
        weights = {k: self.projection_weights(k) for k in self.train_spec}
        return [route.prepare(weights[route.projection][route.index]) if route.projection in weights else route.fixed
                for route in self.routes]

    def step(self, inputs: dict, state: NetworkState | None = None, weights: list | None = None):
        """One step: ``inputs`` maps each source population to its spikes (B, n) of this step (a missing source
        is silent). Returns the spikes (B, n) of every population and the new state. ``weights``: the routes'
        :meth:`route_weights`, where a caller stepping many times computes them once."""
        unknown = [n for n in inputs if n not in self.sources]
        if unknown:
            raise GraphError(f"input for {unknown[0]!r}, which is not a source population of the network",
                             fix=suggest(str(unknown[0]), self.sources))
        batch = state.batch if state is not None else next(iter(inputs.values())).shape[0] if inputs else 1
        bad = [n for n, x in inputs.items() if x.shape != (batch, self.graph.populations[n].size)]
        if bad:
            raise GraphError(f"input of {bad[0]!r} has shape {tuple(inputs[bad[0]].shape)}, the network steps "
                             f"({batch}, {self.graph.populations[bad[0]].size})",
                             fix="give each source (batch, its neurons) per step, the state's batch")
        state = self.initial_state(batch) if state is None else state
        weights = self.route_weights() if weights is None else weights
        arriving = {}  # (population, receptor) -> summed weights, routes added in the graph's order
        silent_skips = not torch.is_grad_enabled()  # a silent pre population adds only zeros (and, without
        for route, w in zip(self.routes, weights):  # gradients, nothing a surrogate could carry back)
            x = state.spikes[route.pre_pop][route.delay - 1]
            if silent_skips and not x.any():
                continue
            contrib = route(x, w)
            key = (route.post_pop, route.receptor)
            arriving[key] = contrib if key not in arriving else arriving[key] + contrib
        out = {}
        for name in self.sources:
            x = inputs.get(name)
            out[name] = torch.zeros(batch, self.graph.populations[name].size, dtype=self.dtype,
                                    device=self.device) if x is None else x.to(self.device, self.dtype)
        cells = {}
        for name, cell in self.cells.items():
            zero = None
            received = []
            for r in range(len(cell.receptors)):
                if (name, r) in arriving:
                    received.append(arriving[(name, r)])
                else:
                    zero = torch.zeros(batch, cell.n, dtype=self.dtype, device=self.device) if zero is None else zero
                    received.append(zero)
            p = cell.p
            if name in self._currents:  # this step's injected currents over the bias
                off = current_offsets(self.graph, name, state.t, 1)[0]
                p = p._replace(i_offset=p.i_offset + torch.as_tensor(off, dtype=self.dtype, device=self.device))
            out[name], cells[name] = cell.activation(tuple(received), state.cells[name], p, cell.dt)
        spikes = {n: ((out[n],) + state.spikes[n][:-1]) if m else () for n, m in self.memory.items()}
        return out, NetworkState(state.t + 1, cells, spikes, batch)

    def forward(self, x, state: NetworkState | None = None):
        """Steps over a time-first input: ``x`` a tensor (T, B, n) for the one source population, or a mapping
        source -> (T, B, n). Returns every population's spikes (T, B, n) and the last state."""
        if not isinstance(x, dict):
            if len(self.sources) != 1:
                raise GraphError(f"the network has {len(self.sources)} source populations; pass a mapping "
                                 "{source: (T, B, n) tensor}", fix=f"sources: {', '.join(self.sources)}")
            x = {self.sources[0]: x}
        steps = {len(v) for v in x.values()}
        if len(steps) != 1:
            raise GraphError(f"the inputs cover different numbers of steps ({sorted(steps)})",
                             fix="give every source the same T")
        outs, weights = [], self.route_weights()
        for t in range(steps.pop()):
            z, state = self.step({n: v[t] for n, v in x.items()}, state, weights)
            outs.append(z)
        return {n: torch.stack([z[n] for z in outs]) for n in self.graph.populations}, state


def _trainable(graph: Graph, trainable) -> dict:
    """``trainable`` as {projection index: granularity}, from a mapping {label or index: granularity}, a list of
    labels or indices (each ``synapse``), or None."""
    if trainable is None:
        return {}
    if isinstance(trainable, (str, int)):
        raise GraphError(f"trainable {trainable!r}: a mapping {{label or index: granularity}} or a list is wanted",
                         fix=f"write trainable=[{trainable!r}] (each synapse) or {{{trainable!r}: 'post'}}")
    spec = dict(trainable) if isinstance(trainable, dict) else {t: "synapse" for t in trainable}
    labels = [p.label for p in graph.projections]
    out = {}
    for key, how in spec.items():
        if isinstance(key, int) and not isinstance(key, bool):
            if not 0 <= key < len(labels):
                raise GraphError(f"trainable: projection index {key} is not in 0..{len(labels) - 1}",
                                 fix="give a projection's label or its index in the graph")
            k = key
        elif key not in labels:
            raise GraphError(f"trainable: the graph has no projection {key!r}", fix=suggest(str(key), labels))
        elif labels.count(key) > 1:
            raise GraphError(f"trainable: {labels.count(key)} projections are labelled {key!r}",
                             fix="give each a name (name: in YAML), or select it by its index in the graph")
        else:
            k = labels.index(key)
        if how not in GRANULARITIES:
            raise GraphError(f"trainable {key!r}: unknown granularity {how!r}",
                             fix=f"use one of {', '.join(GRANULARITIES)}")
        out[k] = how
    return out


def parameter_name(graph: Graph, k: int) -> str:
    """The key of projection ``k``'s parameter in ``NorseNetwork.weights``: its label (a '.' as '_', which torch's
    keys cannot hold), or ``projection_K`` where two labels would give one key."""
    keys = [p.label.replace(".", "_") for p in graph.projections]
    return keys[k] if keys.count(keys[k]) == 1 else f"projection_{k}"


def to_module(graph: Graph, surrogate: str = "super", trainable=None, *, alpha: float = 100.0,
              dtype: str = "float64", device: str = "cpu", exact: bool = True) -> NorseNetwork:
    """``graph`` as a :class:`NorseNetwork`. ``surrogate``: Norse's threshold method for the spikes' gradient
    (``heaviside``: none); ``alpha`` its sharpness. ``trainable``: projections whose weights become parameters,
    ``{label or index: "gain" | "post" | "synapse"}`` or a list of them (per synapse). ``exact=False`` lets small
    projections sum by dense matrix products (training speed; no longer bit-identical to the reference)."""
    return NorseNetwork(graph, dtype, device, surrogate, alpha, trainable, exact)


def to_graph(module: NorseNetwork, graph: Graph | None = None) -> Graph:
    """``graph`` (default: the module's own; else one equal to it) with the module's weights written in: a trained
    gain multiplies the projection's weight, trained factors or synapses become an explicit ``Sparse`` projection
    (the same synapses and delays, each its weight). A projection whose parameters did not change is kept."""
    graph = module.graph if graph is None else graph
    if graph.populations != module.graph.populations or graph.projections != module.graph.projections:
        raise GraphError("to_graph: the graph is not the one the module was built from (its populations or "
                         "projections differ)", fix="pass the graph given to to_module, or none")
    projections = list(graph.projections)
    for k, proj in enumerate(graph.projections):
        how = module.train_spec.get(k)
        key = parameter_name(graph, k)
        if how is None or torch.equal(module.weights[key].detach(), module._initial[key]):
            continue
        with torch.no_grad():
            w = module.projection_weights(k).detach().cpu().to(torch.float64).numpy()
        bad = (w < 0) | ~np.isfinite(w)
        if bad.any():
            raise GraphError(f"to_graph: projection {proj.label!r} has {int(bad.sum())} negative or non-finite "
                             "weights after training; weights are magnitudes, the receptor gives the sign",
                             fix="clamp the weights at 0 while training (module.clamp_()), or split the projection "
                                 "into an excitatory and an inhibitory one")
        if how == "gain":  # weight x gain in float64: the module's own product when it runs float64
            with torch.no_grad():
                weight = float(proj.weight * module.weights[key].detach().cpu().to(torch.float64))
            projections[k] = dataclasses.replace(proj, weight=weight)
        else:
            syn = graph.expand(proj)
            projections[k] = dataclasses.replace(proj, weight=1.0, connector=Sparse(
                syn.pre, syn.post, w, syn.delay.astype(np.float64) * graph.dt))
    return dataclasses.replace(graph, projections=projections)
