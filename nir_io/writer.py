"""An IR graph -> a NIR file.

One node per population (``Input`` for a SpikeSource, ``CubaLIF`` for a LIF, NIR ``LIF``
for a DeltaLIF, with ``--nir-extensions`` a subgraph for a TDE), one weight node per
projection and delay: ``Conv2d`` for the spatial connectors (a symmetric-padding
``Conv2d``, ``SumPool2d`` as a constant kernel, ``Neighbour`` as a one-hot kernel) where
both ends keep their grid, otherwise an exact dense ``Linear``; a ``Delay`` node after it
where the delay exceeds the one step every IR synapse has. Weights are signed (inhibitory
negative). What NIR cannot hold (dt, refractory period, reset rule, v_init, tau_syn_I, the
structured connectors) is kept as JSON in each node's ``snn_compile`` metadata.

A population keeps its grid (NIR shape ``(C, H, W)``, ``(1, H, W)`` for an IR 2-D grid)
when every projection into it is spatial and comes from a population that keeps its grid;
otherwise it is written flat, and the projections into it are dense.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from snn_graph.atomic import atomic_path
from snn_graph.connectors import Conv2d, Neighbour, Sparse, SumPool2d, kernel_array
from snn_graph.errors import Location
from snn_graph.graph import Graph
from snn_graph.models import TDE
from snn_graph.yaml_io import plain

from .conventions import PROFILES, NIRError, delta_to_lif, lif_to_cubalif
from .reader import META


def _json(d) -> dict:
    return {META: json.dumps(plain(d))}


def _spatial_kernel(proj, graph: Graph):
    """The (k, k) kernel, stride and (ph, pw) padding of a connector NIR's Conv2d expresses, else None.
    Square kernels only: nir 1.0.8 infers a Conv2d's output from the kernel height alone, so a
    non-square kernel (a horizontal or vertical Neighbour pair) would not read back."""
    k = _kernel(proj, graph)
    if k is None or k[0].shape[0] != k[0].shape[1]:
        return None
    return k


def _kernel(proj, graph: Graph):
    c = proj.connector
    pre = graph.populations[proj.pre].shape
    post = graph.populations[proj.post].shape
    if len(pre) != 2 or len(post) != 2:
        return None
    if isinstance(c, Conv2d):
        t, b, l, r = c.padding
        if t != b or l != r:
            return None
        return kernel_array(c.kernel), c.stride, (t, l)
    if isinstance(c, SumPool2d):
        t, b, l, r = c.padding
        if t != b or l != r:
            return None
        return np.ones(c.size), c.size, (t, l)
    if isinstance(c, Neighbour):
        k = np.zeros((pre[0] - post[0] + 1, pre[1] - post[1] + 1))
        k[c.dy, c.dx] = 1.0
        return k, (1, 1), (0, 0)
    return None


class _Export:
    def __init__(self, graph: Graph, profile: str, extensions: bool, file: str):
        import nir

        if profile not in PROFILES:
            raise NIRError(f"unknown NIR profile {profile!r}", Location(file),
                           f"use --nir-profile {' or '.join(PROFILES)}")
        tde = [n for n, p in graph.populations.items() if isinstance(p.model, TDE)]
        if tde and not extensions:
            raise NIRError(f"NIR has no Time-Difference Encoder: population(s) {', '.join(tde)} cannot be written "
                           f"as standard NIR", Location(file),
                           "add --nir-extensions (a subgraph stock NIR reads, with the TDE in metadata) or remove them")
        if tde and profile != "exact":
            raise NIRError(f"{profile} has no TDE: population(s) {', '.join(tde)}", Location(file),
                           "use --nir-profile exact --nir-extensions")
        self.nir, self.g, self.profile, self.file = nir, graph, profile, file
        self.nodes, self.edges = {}, []
        self.scale = {}  # population -> factor IR weight -> NIR weight
        self.rows = {}  # TDE population -> receptor order of its input blocks
        self._shapes()

    # ------------------------------------------------------------- shapes
    def _shapes(self):
        g = self.g
        spatial = {n: len(p.shape) >= 2 for n, p in g.populations.items()}
        changed = True
        while changed:
            changed = False
            for p in g.projections:
                if spatial[p.post] and (_spatial_kernel(p, g) is None or not spatial[p.pre]):
                    spatial[p.post] = False
                    changed = True
        self.spatial = spatial
        self.shape = {}
        for n, p in g.populations.items():
            if spatial[n]:
                self.shape[n] = tuple(p.shape) if len(p.shape) == 3 else (1,) + tuple(p.shape)
            else:
                self.shape[n] = (p.size,)

    def _in_shape(self, name):
        """NIR shape of what flows into population ``name`` (k receptor blocks for a TDE)."""
        s = self.shape[name]
        if name in self.rows:
            k = len(self.rows[name])
            return (k,) + s[1:] if self.spatial[name] else (k * s[0],)
        return s

    # ------------------------------------------------------------- nodes
    def populations(self):
        nir = self.nir
        for name, pop in self.g.populations.items():
            shape = self.shape[name]
            meta = {"population": name, "shape": list(pop.shape), "model": pop.model.kind,
                    "params": pop.model.to_dict()}
            if pop.is_source:
                self.nodes[name] = nir.Input(input_type=np.array(shape), metadata=_json(meta))
                continue
            m = pop.model
            if isinstance(m, TDE):
                self.rows[name] = [r for r in m.receptors
                                   if r != "inhibitory" or any(p.post == name and p.receptor == r
                                                               for p in self.g.projections)]
                params, factor = lif_to_cubalif(name, m, self.g.dt, "exact")
                self.scale[name] = factor
                meta.update(receptors=self.rows[name], weight_scale=1.0 / factor, reset="value",
                            tau_syn_E2=m.tau_syn_E2, scaling_factor=m.scaling_factor)
                self.nodes[name] = self._tde_subgraph(name, params, meta)
                continue
            if m.kind == "LIF":  # not a subclass's: CondLIF and AlphaLIF shape their inputs otherwise
                params, factor = lif_to_cubalif(name, m, self.g.dt, self.profile)
                cls = nir.CubaLIF
            elif m.kind == "DeltaLIF":
                params, factor = delta_to_lif(name, m, self.g.dt, self.profile)
                cls = nir.LIF
            else:
                raise NIRError(f"population {name!r}: model {m.kind} has no NIR node", Location(self.file),
                               "NIR holds LIF (CubaLIF) and DeltaLIF (LIF) populations")
            self.scale[name] = factor
            meta.update(weight_scale=1.0 / factor, reset="value")
            self.nodes[name] = cls(**{k: np.full(shape, v, dtype=np.float64) for k, v in params.items()},
                                   metadata=_json(meta))

    def _tde_subgraph(self, name, params, meta):
        nir = self.nir
        shape = self.shape[name]
        k = len(self.rows[name])
        signs = np.array([-1.0 if r == "inhibitory" else 1.0 for r in self.rows[name]])
        if self.spatial[name]:
            merge = nir.Conv2d(input_shape=np.array(shape[1:]), weight=signs.reshape(1, k, 1, 1),
                               stride=np.array([1, 1]), padding=np.array([0, 0]), dilation=np.array([1, 1]),
                               groups=1, bias=np.zeros(1))
            inner = (k,) + shape[1:]
        else:
            n = shape[0]
            merge = nir.Linear(weight=np.hstack([s * np.eye(n) for s in signs]))
            inner = (k * n,)
        lif = nir.CubaLIF(**{key: np.full(shape, v, dtype=np.float64) for key, v in params.items()})
        nodes = {"input": nir.Input(input_type=np.array(inner)), "receptors": merge, "placeholder": lif,
                 "output": nir.Output(output_type=np.array(shape))}
        edges = [("input", "receptors"), ("receptors", "placeholder"), ("placeholder", "output")]
        return nir.NIRGraph(nodes=nodes, edges=edges, metadata=_json(meta))

    # ------------------------------------------------------------- projections
    def projections(self):
        nir = self.nir
        g = self.g
        for k, proj in enumerate(g.projections):
            syn = g.expand(proj)
            sign = -1.0 if proj.receptor == "inhibitory" else 1.0
            factor = sign * self.scale[proj.post]
            meta = {"projection": k, "pre": proj.pre, "post": proj.post, "receptor": proj.receptor,
                    "weight": proj.weight, "delay": proj.delay, "name": proj.name, "recurrent": proj.recurrent}
            if not isinstance(proj.connector, Sparse):
                meta["connector"] = proj.connector.to_dict()
            post_in = self._in_shape(proj.post)
            block = self.rows[proj.post].index(proj.receptor) if proj.post in self.rows else 0
            spatial = _spatial_kernel(proj, g)
            label = f"w{k}_{proj.pre}_{proj.post}"
            if spatial is not None and self.spatial[proj.pre] and self.spatial[proj.post]:
                kern, stride, pad = spatial
                cout = post_in[0]
                W = np.zeros((cout, 1) + kern.shape)
                W[block, 0] = kern * proj.weight * factor
                pre_hw = g.populations[proj.pre].shape
                node = nir.Conv2d(input_shape=np.array(pre_hw), weight=W, stride=np.array(stride),
                                  padding=np.array(pad), dilation=np.array([1, 1]), groups=1,
                                  bias=np.zeros(cout), metadata=_json(meta))
                delays = {int(syn.delay[0]) if len(syn) else int(round(proj.delay / g.dt)): node}
            else:
                delays = {}
                n_pre = g.populations[proj.pre].size
                n_post = g.populations[proj.post].size
                height = int(np.prod(post_in))
                for d in (np.unique(syn.delay) if len(syn) else [int(round(proj.delay / g.dt))]):
                    sel = syn.delay == d
                    W = np.zeros((height, n_pre))
                    np.add.at(W, (syn.post[sel] + block * n_post, syn.pre[sel]), syn.weight[sel] * factor)
                    delays[int(d)] = nir.Linear(weight=W, metadata=_json(meta))
            source = proj.pre
            if len(self.shape[proj.pre]) > 1 and not isinstance(next(iter(delays.values())), nir.Conv2d):
                flat = f"flatten_{proj.pre}"
                if flat not in self.nodes:
                    self.nodes[flat] = nir.Flatten(input_type={"input": np.array(self.shape[proj.pre])},
                                                   start_dim=0, end_dim=-1)
                    self.edges.append((proj.pre, flat))
                source = flat
            for d, node in delays.items():
                name = label if len(delays) == 1 else f"{label}_d{d}"
                self.nodes[name] = node
                self.edges.append((source, name))
                last = name
                if d > 1:
                    self.nodes[name + "_delay"] = nir.Delay(delay=np.full(post_in, (d - 1) * g.dt * 1e-3))
                    self.edges.append((name, name + "_delay"))
                    last = name + "_delay"
                self.edges.append((last, proj.post))

    def outputs(self):
        """An Output after every population that feeds no other; NIR needs at least one, so a network whose
        every population feeds another (a loop to the end) gets one after its last layer in feed-forward order."""
        sinks = [n for n in self.g.populations if not any(p.pre == n and p.post != n for p in self.g.projections)
                 and not self.g.populations[n].is_source]
        if not sinks:
            sinks = [n for n in self.g.layer_order() if not self.g.populations[n].is_source][-1:]
        for n in sinks:
            name = "output" if len(sinks) == 1 else f"output_{n}"
            self.nodes[name] = self.nir.Output(output_type=np.array(self.shape[n]))
            self.edges.append((n, name))

    def graph(self):
        meta = {"dt": self.g.dt, "name": self.g.name, "metadata": self.g.metadata,
                "populations": list(self.g.populations), "profile": self.profile}
        if self.profile == "snntorch":
            meta["time"] = "one snnTorch step of 1e-4 s per IR step"
        elif self.profile == "norse":
            meta["time"] = f"Norse's from_nir(dt={self.g.dt * 1e-3:g}) steps with the IR"
        try:
            return self.nir.NIRGraph(nodes=self.nodes, edges=self.edges, metadata=_json(meta))
        except Exception as e:  # nir's type inference
            raise NIRError(f"NIR refused the graph: {str(e).splitlines()[0]}", Location(self.file),
                           "report this network: the exporter built inconsistent shapes") from None


def write_nir(graph: Graph, path, profile: str = "exact", extensions: bool = False):
    """Write ``graph`` as a NIR file at ``path`` and read it back as a check; returns the NIRGraph.

    ``profile``: ``exact`` (Dirac spikes, our time constants, NIR's continuous-time
    reading), ``snntorch`` (per-step coefficients snnTorch's importer takes, one IR step
    = one snnTorch step of 1e-4 s) or ``norse`` (what Norse's ``from_nir`` takes, at our dt). ``extensions`` writes TDE populations as metadata
    subgraphs."""
    import nir

    path = Path(path)
    apart = [p.name for p in graph.populations.values() if p.initial]
    if apart:
        raise NIRError(f"population {apart[0]!r} starts its neurons at different {', '.join(sorted(graph.populations[apart[0]].initial))}: "
                       "NIR has no initial state", Location(str(path)),
                       "give the population one initial value (its model's v_init), or keep the network as YAML")
    ex = _Export(graph, profile, extensions, str(path))
    ex.populations()
    ex.projections()
    ex.outputs()
    ng = ex.graph()
    with atomic_path(path) as tmp:  # published only once whole and read back
        nir.write(tmp, ng)
        try:
            nir.read(tmp)
        except Exception as e:
            raise NIRError(f"the written file does not read back with nir.read: {str(e).splitlines()[0]}",
                           Location(str(path)), "report this network") from None
    return ng
