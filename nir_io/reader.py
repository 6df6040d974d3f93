"""A NIR file -> an IR graph.

Neuron nodes (``CubaLIF``, ``LIF``, ``IF``, our ``TDE`` extension subgraph) and ``Input``
nodes become populations. Everything between two of them (``Affine``, ``Linear``,
``Conv2d``, ``SumPool2d``, ``AvgPool2d``, ``Scale``, ``Flatten``, ``Delay``, subgraph
boundaries) is a linear map: every path of such nodes is composed into one sparse matrix
per delay, the matrices of parallel paths are summed (NIR sums the edges into a node), and
the result becomes projections: positive entries excitatory, negative ones inhibitory, as
:class:`~snn_graph.connectors.Sparse` connectors. A path's delay is one step (the IR's
minimum; NIR's nodes are instantaneous, so each layer runs one step behind the last) plus
its ``Delay`` nodes. Biases are delivered by a ``bias`` neuron that fires every step (see
:mod:`nir_io.conventions`), delayed to reach each layer when its first input does.

A file we wrote carries ``snn_compile`` metadata (JSON) on its nodes: the populations'
exact parameters and the projections' structured connectors, restored when the weights
in the file still match them. NIR says backends must not rely on metadata; without it the
file imports from its weights and parameters alone.

The file itself is read by :mod:`nir_io.hdf5` (checked before ``nir.read`` sees it); each
linear node's matrix comes from the table ``LAYERS`` of :mod:`nir_io.layers`.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from snn_graph.connectors import Sparse, make_connector
from snn_graph.errors import GraphError, Location
from snn_graph.graph import Graph, Population, Projection
from snn_graph.models import LIF, DeltaLIF, SpikeSource, make_model

from . import hdf5
from .conventions import (IF_TAU_MS, NEURON_TYPES, SPIKE_CONVENTIONS, NIRError, cubalif_to_lif, if_to_delta,
                          lif_to_delta, uniform)
from .layers import LAYERS, layer, shape_of, size, unsupported

META = "snn_compile"
UNSUPPORTED = {
    "LI": "a leaky integrator that never spikes (a readout layer); the IR has spiking neurons only",
    "CubaLI": "a current-based leaky integrator that never spikes; the IR has spiking neurons only",
    "I": "an integrator that never spikes; the IR has spiking neurons only",
    "Threshold": "a threshold without a membrane; the IR's neurons integrate",
    "Conv1d": "a 1-D convolution; write it as a Conv2d of height 1",
}
RESETS = ("zero", "subtract")
#: caps on the child process that reads a file first (:mod:`nir_io.hdf5`); tests shrink them
PROBE_TIMEOUT_S = 30.0
PROBE_MEMORY_BYTES = 4 * 2 ** 30


def _meta(node) -> dict:
    m = getattr(node, "metadata", None) or {}
    raw = m.get(META)
    if isinstance(raw, bytes):
        raw = raw.decode()
    if not isinstance(raw, str):
        return {}
    try:
        d = json.loads(raw)
    except ValueError:
        return {}
    return d if isinstance(d, dict) else {}


def _flatten(graph, prefix: str = ""):
    """Nodes by dotted name and edges of a graph whose subgraphs are inlined (their Input and
    Output nodes become pass-throughs). Our TDE extension subgraphs stay whole."""
    import nir

    nodes, edges, passthrough = {}, [], set()
    ins, outs = {}, {}  # subgraph name -> its inner input / output node names
    for name, node in graph.nodes.items():
        full = prefix + name
        if isinstance(node, nir.NIRGraph) and _meta(node).get("model") != "TDE":
            n2, e2, p2 = _flatten(node, full + ".")
            nodes.update(n2)
            edges += e2
            passthrough |= p2
            ins[full] = [full + "." + k for k, v in node.nodes.items() if isinstance(v, nir.Input)]
            outs[full] = [full + "." + k for k, v in node.nodes.items() if isinstance(v, nir.Output)]
            passthrough |= set(ins[full]) | set(outs[full])
        else:
            nodes[full] = node
    for a, b in graph.edges:
        a, b = prefix + a, prefix + b
        for x in outs.get(a, [a]):
            for y in ins.get(b, [b]):
                edges.append((x, y))
    return nodes, edges, passthrough


# --------------------------------------------------------------------------- the importer

class _Import:
    def __init__(self, path, dt_s, spike, reset, if_tau_ms, name):
        self.path = Path(path)
        self.file = str(path)
        if spike not in SPIKE_CONVENTIONS:
            raise NIRError(f"unknown spike convention {spike!r}", Location(self.file),
                           f"use --nir-spike {' or '.join(SPIKE_CONVENTIONS)}")
        if reset is not None and reset not in RESETS:
            raise NIRError(f"unknown reset {reset!r}", Location(self.file), f"use --nir-reset {' or '.join(RESETS)}")
        self.spike, self.reset, self.if_tau_ms, self.name = spike, reset, float(if_tau_ms), name
        self.dt_s = dt_s
        self.notes: list[str] = []
        self.skipped: set[str] = set()

    def where(self):
        return Location(self.file)

    # ------------------------------------------------------------- nodes
    def run(self) -> Graph:
        import nir

        g, no_reset, relaxed = hdf5.read(self.path, PROBE_TIMEOUT_S, PROBE_MEMORY_BYTES)
        if no_reset and self.reset is None:
            self.notes.append(f"{', '.join(no_reset)}: the file (older than NIR 1.0) does not say how the neurons "
                              f"reset; assumed reset to 0 (if the model resets by subtraction, say --nir-reset "
                              f"subtract and the import will refuse it)")
        if relaxed:
            self.notes.append(f"read without nir's type check ({relaxed}); shapes checked here instead")
        gmeta = _meta(g)
        self.dt_ms = (self.dt_s * 1e3 if self.dt_s is not None else float(gmeta.get("dt", 1.0)))
        if not self.dt_ms > 0:
            raise NIRError(f"--nir-dt must be > 0, got {self.dt_ms * 1e-3:g} s", self.where(), "e.g. --nir-dt 1e-3")
        nodes, edges, passthrough = _flatten(g)
        self.nodes, self.passthrough = nodes, passthrough
        self.succ = defaultdict(list)
        for a, b in edges:
            self.succ[a].append(b)
        pops = {}
        self.weight_scale, self.bias_scale, self.receptor_rows = {}, {}, {}
        for name, node in nodes.items():
            t = type(node).__name__
            if name in passthrough:
                continue
            if t in UNSUPPORTED:
                raise NIRError(f"node {name!r}: {t} is {UNSUPPORTED[t]}", self.where(),
                               "replace it by a spiking layer (LIF, CubaLIF, IF) before exporting")
            if t == "Input":
                if "populations" in gmeta and not _meta(node):
                    # nir adds an Input before every node without incoming edges (our bias-driven
                    # populations): not one of the file's populations
                    self.skipped.add(name)
                    continue
                pops[name] = self._source(name, node)
            elif t in NEURON_TYPES or (isinstance(node, nir.NIRGraph) and _meta(node).get("model") == "TDE"):
                pops[name] = self._neurons(name, node)
            elif t == "Output" or t in LAYERS:
                continue
            else:
                raise unsupported(name, t, self.file)
        if not any(p.is_source for p in pops.values()):
            raise NIRError("the graph has no Input node", self.where(), "give it an Input node feeding its first layer")
        if not any(not p.is_source for p in pops.values()):
            raise NIRError("the graph has no neuron node (CubaLIF, LIF, IF)", self.where(),
                           "NIR graphs without spiking neurons have nothing to run here")
        self.pops = pops
        projections, biases = self._connections()
        return self._graph(gmeta, projections, biases)

    def _source(self, name, node) -> Population:
        shape = shape_of(node.input_type["input"], name, self.path)
        meta = _meta(node)
        if meta.get("model") == "SpikeSource":
            return Population(meta.get("population", name), tuple(meta["shape"]),
                              make_model("SpikeSource", meta.get("params", {})))
        if len(shape) > 3:
            raise NIRError(f"input {name!r} has shape {list(shape)}; the IR takes up to channels x height x width",
                           self.where(), "export the input without a batch or time axis")
        if len(shape) == 3:
            if shape[0] == 2:
                return Population(name, shape, SpikeSource("channels"))
            if shape[0] == 1:
                return Population(name, shape, SpikeSource("both"))
            raise NIRError(f"input {name!r} has {shape[0]} channels; an event camera gives 2 polarities",
                           self.where(), "use 1 (both polarities) or 2 (OFF, ON) input channels")
        return Population(name, shape, SpikeSource("both"))

    def _params(self, node, fields):
        out = {}
        for f in fields:
            v = getattr(node, f, None)
            out[f] = None if v is None else np.asarray(v, dtype=np.float64).ravel()
        return out

    def _reset_of(self, name, node) -> str:
        m = getattr(node, "metadata", None) or {}
        said = _meta(node).get("reset") or m.get("reset_mechanism") or m.get("reset")
        if isinstance(said, bytes):
            said = said.decode()
        if said is not None and "sub" in str(said).lower():
            return "subtract"
        return self.reset or "zero"

    def _neurons(self, name, node) -> Population:
        import nir

        meta = _meta(node)
        if meta.get("model") in ("LIF", "TDE", "DeltaLIF") and "params" in meta:
            model = make_model(meta["model"], meta["params"])
            pop = Population(meta.get("population", name), tuple(meta["shape"]), model)
            self.weight_scale[name] = np.full(pop.size, float(meta.get("weight_scale", 1.0)))
            self.bias_scale[name] = None
            if isinstance(node, nir.NIRGraph):
                self.receptor_rows[name] = list(meta["receptors"])
            return pop
        if isinstance(node, nir.NIRGraph):
            raise NIRError(f"node {name!r}: a TDE extension subgraph without its parameters", self.where(),
                           "write it with snn-compile --to-nir --nir-extensions")
        t = type(node).__name__
        if self._reset_of(name, node) == "subtract":
            raise NIRError(f"node {name!r}: reset by subtraction (v -= v_threshold) has no IR model; the IR's neurons "
                           f"reset to v_reset", self.where(),
                           "retrain or re-export the layer with reset to zero (snnTorch reset_mechanism='zero')")
        if t == "CubaLIF":
            p = self._params(node, ("tau_syn", "tau_mem", "r", "v_leak", "v_threshold", "v_reset", "w_in"))
            params, w, b = cubalif_to_lif(self._filled(p), self.dt_ms, self.spike, name, self.file)
            cls = LIF
        elif t == "LIF":
            p = self._params(node, ("tau", "r", "v_leak", "v_threshold", "v_reset"))
            params, w, b = lif_to_delta(self._filled(p), self.dt_ms, self.spike, name, self.file)
            cls = DeltaLIF
        else:
            p = self._params(node, ("r", "v_threshold", "v_reset"))
            params, w, b = if_to_delta(self._filled(p), self.dt_ms, self.spike, name, self.file, self.if_tau_ms)
            cls = DeltaLIF
        shape = self._neuron_shape(name, node, p)
        values = {k: uniform(v, k, name, self.file) for k, v in params.items()}
        try:
            model = cls(**values)
        except GraphError as e:
            raise NIRError(f"node {name!r}: {e.what}", self.where(), e.fix) from None
        n = size(shape)
        self.weight_scale[name] = np.broadcast_to(w, (n,)).astype(np.float64)
        self.bias_scale[name] = np.broadcast_to(b, (n,)).astype(np.float64)
        return Population(name, shape, model)

    def _filled(self, p: dict) -> dict:
        size = max(v.size for v in p.values() if v is not None)
        out = {}
        for k, v in p.items():
            if v is None:
                v = np.zeros(size)
            out[k] = np.broadcast_to(v, (size,)).astype(np.float64) if v.size in (1, size) else v
        return out

    def _neuron_shape(self, name, node, p) -> tuple:
        it = getattr(node, "input_type", None) or {}
        shape = None
        if "input" in it and it["input"] is not None and np.size(it["input"]):
            shape = shape_of(it["input"], name, self.path)
        if not shape:
            arr = np.asarray(getattr(node, "v_threshold"))
            shape = shape_of(arr.shape, name, self.path) if arr.shape else (1,)
        if len(shape) > 3:
            raise NIRError(f"node {name!r} has shape {list(shape)}; the IR takes up to 3 dimensions", self.where(),
                           "flatten the layer")
        return shape

    # ------------------------------------------------------------- connections
    def _connections(self):
        """(path records, bias vectors) of every population's outgoing linear paths."""
        records = []  # (pre, post, {delay_steps: matrix}, via)
        self.out_shape, self.node_bias, self.ops = {}, {}, {}
        for pre, pop in self.pops.items():
            if pre in self.skipped:
                continue
            start = {0: sp.identity(pop.size, format="csr")}
            stack = [(nxt, start, pop.shape, (pre,)) for nxt in self.succ[pre]]
            while stack:
                name, state, shape, via = stack.pop()
                if name in self.pops:
                    n_post = self.pops[name].size
                    if size(shape) != n_post and name not in self.receptor_rows:
                        raise NIRError(f"node {name!r} has {n_post} neurons (shape {list(self.pops[name].shape)}), "
                                       f"but the path {' -> '.join(via + (name,))} delivers {size(shape)} values "
                                       f"(shape {list(shape)})", self.where(),
                                       "the shapes of the layers do not chain: check the node before it")
                    records.append((pre, name, state, via[1:]))
                    continue
                node = self.nodes[name]
                if type(node).__name__ == "Output" and name not in self.passthrough:
                    continue
                if name in via:
                    raise NIRError(f"nodes {' -> '.join(via[via.index(name):] + (name,))} form a loop without "
                                   f"neurons", self.where(), "every loop must pass through a neuron node")
                out_shape, M, bias, delays = self._op(name, shape)
                prev = self.out_shape.get(name)
                if prev is not None and prev != out_shape:
                    raise NIRError(f"node {name!r} receives inputs of different shapes", self.where(),
                                   "every edge into a node must carry the same shape")
                self.out_shape[name] = out_shape
                if bias is not None:
                    self.node_bias[name] = bias
                if delays is None:
                    new = {d: (M @ m).tocsr() for d, m in state.items()}
                else:
                    steps = delays / (self.dt_ms * 1e-3)
                    whole = np.round(steps)
                    if (np.abs(steps - whole) > 1e-6).any() or (whole < 0).any():
                        raise NIRError(f"node {name!r}: delay {delays[np.argmax(np.abs(steps - whole))]:g} s is not "
                                       f"a whole number of steps of {self.dt_ms * 1e-3:g} s", self.where(),
                                       "pass --nir-dt that divides every delay")
                    new = defaultdict(lambda: None)
                    for d, m in state.items():
                        for k in np.unique(whole).astype(int):
                            part = (sp.diags((whole == k).astype(np.float64)) @ m).tocsr()
                            new[d + k] = part if new[d + k] is None else new[d + k] + part
                    new = dict(new)
                stack += [(nxt, new, out_shape, via + (name,)) for nxt in self.succ[name]]
        biases = self._biases()
        return records, biases

    def _op(self, name: str, shape: tuple):
        """A linear node's (out shape, matrix, bias, delays) for one input shape, built once."""
        key = (name, tuple(shape))
        if key not in self.ops:
            self.ops[key] = layer(self.nodes[name], name, shape, self.file, name in self.passthrough)
        return self.ops[key]

    def _biases(self) -> dict:
        """Per population, the summed constant input of every biased linear node upstream of it
        (each node's bias counted once, however many paths pass through it)."""
        out = {}
        for name, vec in self.node_bias.items():
            stack = [(nxt, vec, self.out_shape[name]) for nxt in self.succ[name]]
            while stack:
                nxt, v, shape = stack.pop()
                if nxt in self.pops:
                    out[nxt] = out.get(nxt, 0.0) + v
                    continue
                if type(self.nodes[nxt]).__name__ == "Output" and nxt not in self.passthrough:
                    continue
                out_shape, M, _, _ = self._op(nxt, shape)
                stack += [(n3, v if M is None else M @ v, out_shape) for n3 in self.succ[nxt]]
        return out

    # ------------------------------------------------------------- the graph
    def _restored(self, pre, post, recs):
        """Projections rebuilt from our own metadata when every path of this (pre, post) pair came from
        one of our weight nodes and the weights still match; else None."""
        metas = []
        for _, _, state, via in recs:
            m = [(_meta(self.nodes[v]), v) for v in via if "projection" in _meta(self.nodes[v])]
            if len(m) != 1:
                return None
            metas.append(m[0][0])
        by_index = {}
        for m in metas:
            by_index.setdefault(int(m["projection"]), m)
        projs = []
        for k, m in sorted(by_index.items()):
            try:
                projs.append((k, Projection(m["pre"], m["post"], make_connector(m["connector"]), m["receptor"],
                                            float(m["weight"]), float(m["delay"]), m.get("name", ""),
                                            bool(m.get("recurrent", False)))))
            except (GraphError, KeyError, TypeError, ValueError):
                return None
        # the weights in the file must still be these projections'
        expect = self._matrices_of([p for _, p in projs], pre, post)
        got = self._summed(recs, post)
        if expect is None or set(expect) != set(got):
            return None
        for d in got:
            diff = abs(expect[d] - got[d])
            if diff.nnz and diff.max() > 1e-9 * max(1.0, abs(got[d]).max()):
                return None
        return projs

    def _matrices_of(self, projs, pre, post):
        n_pre, n_post = self.pops[pre].size, self.pops[post].size
        rows = self.receptor_rows.get(post)
        out = {}
        for p in projs:
            if p.pre != self.pops[pre].name or p.post != self.pops[post].name:
                return None
            try:
                ex = p.connector.expand(self.pops[pre].shape, self.pops[post].shape)
            except GraphError:
                return None
            dms = ex.delay if ex.delay is not None else np.full(len(ex), p.delay)
            steps = np.round(dms / self.dt_ms).astype(int) - 1
            sign = -1.0 if p.receptor == "inhibitory" else 1.0
            off = rows.index(p.receptor) * n_post if rows else 0
            height = n_post * len(rows) if rows else n_post
            for d in np.unique(steps):
                sel = steps == d
                M = sp.csr_matrix((sign * p.weight * ex.factor[sel], (ex.post[sel] + off, ex.pre[sel])),
                                  shape=(height, n_pre))
                out[int(d)] = out[int(d)] + M if int(d) in out else M
        return out

    def _summed(self, recs, post):
        """Path matrices of one (pre, post) pair summed per delay, in NIR weights times the import scale."""
        out = {}
        scale = self.weight_scale[post]
        rows = self.receptor_rows.get(post)
        if rows:
            scale = np.tile(scale, len(rows))
        for _, _, state, _ in recs:
            for d, m in state.items():
                m = (sp.diags(scale) @ m).tocsr()
                out[d] = out[d] + m if d in out else m
        for d in list(out):
            out[d].eliminate_zeros()
            if out[d].nnz == 0:
                del out[d]
        return out

    def _graph(self, gmeta, records, biases) -> Graph:
        by_pair = defaultdict(list)
        for r in records:
            by_pair[(r[0], r[1])].append(r)
        restored, made = [], []
        for (pre, post), recs in by_pair.items():
            projs = self._restored(pre, post, recs)
            if projs is not None:
                restored += projs
                continue
            made += self._from_weights(pre, post, self._summed(recs, post))
        pops = {}
        order = gmeta.get("populations")
        names = list(self.pops)
        if isinstance(order, list) and set(order) == {p.name for p in self.pops.values()}:
            by_name = {p.name: p for p in self.pops.values()}
            pops = {n: by_name[n] for n in order}
        else:
            pops = {self.pops[n].name: self.pops[n] for n in names}
        projections = [p for _, p in sorted(restored, key=lambda kp: kp[0])] + made
        projections += self._bias_projections(biases, pops, projections)
        projections = self._mark_recurrent(pops, projections)
        name = self.name or gmeta.get("name") or self.path.stem
        try:
            return Graph(pops, projections, self.dt_ms, name, dict(gmeta.get("metadata", {})),
                         source_file=self.file)
        except GraphError as e:
            raise NIRError(f"the imported network is not valid: {e.what}", self.where(), e.fix) from None

    def _from_weights(self, pre, post, mats) -> list:
        out = []
        rows = self.receptor_rows.get(post) or [None]
        n_post = self.pops[post].size
        pre_name, post_name = self.pops[pre].name, self.pops[post].name
        for k, receptor in enumerate(rows):
            parts = {"excitatory": [], "inhibitory": []}
            for d, m in sorted(mats.items()):
                m = m[k * n_post:(k + 1) * n_post] if receptor else m
                coo = m.tocoo()
                for sign, rec in ((1, "excitatory"), (-1, "inhibitory")):
                    sel = sign * coo.data > 0
                    if sel.any():
                        parts[rec].append((coo.col[sel], coo.row[sel], np.abs(coo.data[sel]), d))
            for rec, chunks in parts.items():
                if not chunks:
                    continue
                target = rec if receptor is None else receptor
                if receptor is not None and receptor != "inhibitory" and rec == "inhibitory":
                    raise NIRError(f"node {post!r}: negative weights onto its {receptor} input", self.where(),
                                   "a TDE's facilitation and trigger weights are positive")
                if receptor == "inhibitory":
                    target = "inhibitory"
                pre_i = np.concatenate([c[0] for c in chunks])
                post_i = np.concatenate([c[1] for c in chunks])
                factor = np.concatenate([c[2] for c in chunks])
                delays = np.concatenate([np.full(len(c[0]), (1 + c[3]) * self.dt_ms) for c in chunks])
                one = len(chunks) == 1
                con = Sparse(pre_i, post_i, factor, None if one else delays)
                out.append(Projection(pre_name, post_name, con, target, 1.0,
                                      float(delays[0]) if one else self.dt_ms,
                                      f"{pre_name}->{post_name}:{target}"))
        return out

    def _depths(self, pops, projections) -> dict:
        depth = {n: 0 for n, p in pops.items() if p.is_source}
        frontier = list(depth)
        while frontier:
            nxt = []
            for u in frontier:
                for p in projections:
                    if p.pre == u and p.post not in depth:
                        depth[p.post] = depth[u] + 1
                        nxt.append(p.post)
            frontier = nxt
        return depth

    def _bias_projections(self, biases, pops, projections) -> list:
        if not biases:
            return []
        name = "bias"
        while name in pops:
            name += "_"
        dt = self.dt_ms
        # fires every step: v = (1 - e^-1) * 2 = 1.26 >= 1 from the first step on, reset to 0, no refractory time
        pops[name] = Population(name, (1,), LIF(tau_m=dt, cm=1.0, v_rest=0.0, v_reset=0.0, v_thresh=1.0,
                                                tau_refrac=0.0, tau_syn_E=dt, tau_syn_I=dt, i_offset=2.0 / dt))
        depth = self._depths(pops, projections)
        out = []
        for key, b in biases.items():
            pop = self.pops[key]
            scale = self.bias_scale.get(key)
            if scale is None:  # our own export: a population's constant input is its i_offset
                continue
            w = np.broadcast_to(b, (pop.size,)) * scale
            for sign, rec in ((1, "excitatory"), (-1, "inhibitory")):
                sel = np.flatnonzero(sign * w > 0)
                if len(sel):
                    out.append(Projection(name, pop.name, Sparse(np.zeros(len(sel), np.int64), sel, np.abs(w[sel])),
                                          rec, 1.0, max(1, depth.get(pop.name, 1)) * dt, f"{name}->{pop.name}:{rec}"))
        if not out:
            del pops[name]
        return out

    def _mark_recurrent(self, pops, projections) -> list:
        depth = self._depths(pops, projections)
        out = []
        for p in projections:
            back = p.pre == p.post or depth.get(p.post, 0) <= depth.get(p.pre, 0)
            if back and not p.recurrent and not pops[p.pre].is_source:
                p = Projection(p.pre, p.post, p.connector, p.receptor, p.weight, p.delay, p.name, True)
            out.append(p)
        return out


def read_nir(path, dt: float | None = None, spike: str = "dirac", reset: str | None = None,
             if_tau_ms: float = IF_TAU_MS, name: str | None = None, notes: list | None = None) -> Graph:
    """Import a NIR file as an IR graph.

    ``dt`` is the step in seconds (default: the file's own ``snn_compile`` dt, else 1e-3 s);
    ``spike`` is ``dirac`` or ``per-step`` (see :mod:`nir_io.conventions`); ``reset`` says how
    neurons reset when the file does not (``zero``; ``subtract`` is refused: the IR cannot
    represent it); ``if_tau_ms`` is the membrane time constant given to leak-free IF neurons.
    What the import had to assume is appended to ``notes``."""
    imp = _Import(path, dt, spike, reset, if_tau_ms, name)
    try:
        graph = imp.run()
    except GraphError:
        raise
    except (TypeError, ValueError, OverflowError, ZeroDivisionError, MemoryError, KeyError, IndexError,
            AttributeError) as e:
        # a field of the wrong type or shape that the checks above did not name: still the project's error
        msg = str(e).splitlines()[0] if str(e) else ""
        raise NIRError(f"a node has fields of the wrong type or shape ({type(e).__name__}: {msg[:160]})",
                       Location(str(path)), "check the file with nir.read; re-export it with nir 1.0") from None
    if notes is not None:
        notes += imp.notes
    return graph
