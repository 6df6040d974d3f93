"""The graph as PyTorch tensors: batched, streaming, CPU or CUDA.

On a CPU with numba the default ``kernel="engine"`` hands the whole run to
the exact event-driven engine of :mod:`.engine` (no tensors at all); what
follows describes the tensor path (``kernel="torch"``, CUDA's) and the fused
window kernel (``kernel="cpu"``).

Lowering. Populations are grouped into *stages* by depth in the graph of
strongly connected components: a stage's inputs come from earlier stages or,
through recurrent projections, from itself. Populations of one model in one
stage form a *block* (the 8 DS populations are one TDE block of 3,612 cells)
with per-neuron parameter vectors.

Execution. Time is processed in windows of up to ``chunk`` steps. For each
stage in order, the feed-forward input of the whole window is computed at
once (one convolution over steps x streams), then the stage's blocks are
stepped through the window with the cell functions of :mod:`.cells`, adding
recurrent input step by step. Every delay is >= 1 step, so a stage never needs
its own spikes of the current step. Each population keeps a spike history of
``max_delay`` steps across windows (the per-projection ring buffer), so
windows and streaming packages of any length give identical results.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import torch

from snn_graph.errors import GraphError
from snn_graph.graph import Graph, current_offsets
from snn_graph.program import Program, Recording, check_record_syn, check_record_v, source_spikes

from . import cells, cpu_kernel, engine
from .models import model_of
from .ops import SequentialDenseOp, lower

DTYPES = {"float64": torch.float64, "float32": torch.float32}
#: auto: the engine on a CPU with numba, else the cells; engine: exact event-driven engine
#: (:mod:`.engine`); cpu: the fused window kernel (:mod:`.cpu_kernel`); torch: the Norse-style cells
KERNELS = ("auto", "engine", "cpu", "torch")


@dataclass
class _Block:
    pops: list  # population names, in order
    slices: dict  # name -> slice in the block
    n: int
    params: object = None
    state: object = None
    receptors: tuple = ()
    model: object = None  # its row (backends/torch/models.py)

    @property
    def kind(self) -> str:
        return self.model.name

    @property
    def tde(self) -> bool:  # the fused window kernel's TDE branch
        return self.model.kernel == "TDE"


@dataclass
class _Stage:
    blocks: list
    pops: list
    ff: list = field(default_factory=list)  # (op, pre, post, receptor index, block)
    rec: list = field(default_factory=list)
    fused: bool = False  # stepped by the CPU kernel


def _stages(graph: Graph) -> list[list[str]]:
    g = graph.topology()
    cond = nx.condensation(nx.DiGraph(g))
    depth = {}
    for c in nx.topological_sort(cond):
        preds = list(cond.predecessors(c))
        depth[c] = 1 + max((depth[p] for p in preds), default=-1)
    order = list(graph.populations)
    by_depth: dict[int, list[str]] = {}
    for c, d in depth.items():
        by_depth.setdefault(d, []).extend(cond.nodes[c]["members"])
    return [sorted(by_depth[d], key=order.index) for d in sorted(by_depth)]


class TorchProgram(Program):
    """A graph compiled to PyTorch. ``dtype`` float64 is exact against the
    reference; float32 is faster and close. ``batch`` independent streams
    share the network."""

    target = "torch"

    def __init__(self, graph: Graph, dtype: str = "float64", device: str = "cpu", batch: int = 1,
                 connectivity: str = "auto", kernel: str = "auto", chunk_elements: int = 1 << 24,
                 progress: bool | None = None, record_v=(), record_syn=()):
        super().__init__(graph)
        self.record_v = check_record_v(graph, record_v)
        self.record_syn = check_record_syn(graph, record_syn)
        if (self.record_v or self.record_syn) and kernel in ("engine", "cpu"):
            raise GraphError(f"recording v or the synapses needs the tensor path, not kernel {kernel!r} (its neurons' "
                             "state is not stepped where it could be read every step)", fix="use kernel='torch' (or auto)")
        if graph.currents and kernel in ("engine", "cpu"):
            raise GraphError(f"current {graph.currents[0].label!r}: injected currents run on the tensor path, not "
                             f"kernel {kernel!r}", fix="use kernel='torch' (or auto)")
        if dtype not in DTYPES:
            raise GraphError(f"unknown dtype {dtype!r} for the torch target", fix="use float64 or float32")
        if str(device).startswith("cuda") and not torch.cuda.is_available():
            raise GraphError(f"device {device!r} asked for, but this torch sees no CUDA GPU",
                             fix="use --device cpu, or install a CUDA build of torch on a machine with a GPU")
        if not (isinstance(batch, int) and batch >= 1):
            raise GraphError(f"batch must be a positive integer, got {batch!r}", fix="use batch=1 or more")
        if connectivity not in ("auto", "event", "structured"):
            raise GraphError(f"unknown connectivity {connectivity!r}", fix="use auto, event or structured")
        self.dtype = DTYPES[dtype]
        self.device = torch.device(device)
        self.connectivity = connectivity if connectivity != "auto" else (
            "structured" if self.device.type == "cuda" else "event")
        if kernel not in KERNELS:
            raise GraphError(f"unknown kernel {kernel!r}", fix=f"use one of {', '.join(KERNELS)}")
        if kernel in ("engine", "cpu") and (self.device.type != "cpu" or not cpu_kernel.available()):
            raise GraphError(f"kernel {kernel!r} needs device cpu and numba",
                             fix="use kernel='torch' or install numba")
        if kernel == "auto":
            compiled = all(model_of(p).engine is not None for p in graph.populations.values() if not p.is_source)
            kernel = "engine" if self.device.type == "cpu" and cpu_kernel.available() and not self.record_v \
                and not self.record_syn \
                and not graph.currents and compiled else "torch"
        self.kernel = kernel
        if kernel == "cpu":
            self.connectivity = "event"  # the CPU kernel delivers spikes itself, event by event
        self.batch = batch
        self.progress = progress
        largest = max(p.size for p in graph.populations.values())
        self.chunk = int(max(1, min(4096, chunk_elements // (batch * largest))))
        if kernel == "engine":
            self.net = engine.Network(graph, np.float64 if self.dtype == torch.float64 else np.float32)
            self.streams = [engine.Stream(self.net) for _ in range(batch)]
            # a pipelined run of one stream steps the network in two parts on two threads, where it can be cut
            self._cut = engine.pipeline_cut(self.net) if _CORES > 1 else None
            if self._cut is not None:
                self._cut_reads = np.zeros(len(self.net.names), np.bool_)  # what the second part is handed
                self._cut_reads[self.net.r_pre_pop[~self._cut[self.net.r_post_pop]]] = True
                self._cut_reads &= self._cut
            self.stages, self.max_delay = [], self.net.max_delay
        else:
            self._build()
        self.reset()

    # ------------------------------------------------------------------ lowering
    def _t(self, values, dtype=None):
        return torch.tensor(np.asarray(values), dtype=dtype or self.dtype, device=self.device)

    def _build(self):
        g = self.graph
        self.stage_of = {}
        self.block_of = {}
        self.stages = []
        for k, names in enumerate(_stages(g)):
            blocks = []
            rows = {}  # row name -> (row, its populations), in order of first appearance
            for n in names:
                if not g.populations[n].is_source:
                    row = model_of(g.populations[n])
                    rows.setdefault(row.name, (row, []))[1].append(n)
            for kind, (row, pops) in rows.items():
                slices, start = {}, 0
                for n in pops:
                    slices[n] = slice(start, start + g.populations[n].size)
                    start += g.populations[n].size
                block = _Block(pops, slices, start, model=row)
                block.receptors = g.populations[pops[0]].model.receptors
                block.params = self._params(block)
                blocks.append(block)
                for n in pops:
                    self.block_of[n] = block
            for n in names:
                self.stage_of[n] = k
            self.stages.append(_Stage(blocks, names))
        self.max_delay = 1
        for p in g.projections:
            recurrent = self.stage_of[p.pre] == self.stage_of[p.post]
            ops = lower(g, p, self.dtype, self.device, self.connectivity, recurrent)
            for op in ops:
                self.max_delay = max(self.max_delay, op.delay)
                block = self.block_of[p.post]
                entry = (op, p.pre, p.post, block.receptors.index(p.receptor), block)
                stage = self.stages[self.stage_of[p.post]]
                (stage.rec if recurrent else stage.ff).append(entry)
        for stage in self.stages:
            stage.fused = self.kernel == "cpu" and bool(stage.blocks) and all(
                b.model.kernel is not None for b in stage.blocks) and (
                not stage.rec or (len(stage.blocks) == 1 and all(isinstance(e[0], SequentialDenseOp)
                                                                  for e in stage.rec)))
            for b in stage.blocks:
                if stage.fused:
                    self._fuse(b, [e for e in stage.rec if e[4] is b])
        # Receptors of a population fed by several feed-forward projections: each is summed apart.
        feeds = {}
        for stage in self.stages:
            for op, pre, post, r, block in stage.ff:
                feeds[(post, r)] = feeds.get((post, r), 0) + 1
        self.shared = {key for key, count in feeds.items() if count > 1}
        self._tmp = np.zeros(max(p.size for p in g.populations.values()),
                             np.float64 if self.dtype == torch.float64 else np.float32)

    def _fuse(self, block: _Block, rec: list):
        """Numpy views and recurrent tables for the CPU kernel."""
        np_dtype = np.float64 if self.dtype == torch.float64 else np.float32
        p = block.params
        n = block.n
        init = [t.numpy() for t in p.init] + [np.zeros(n, np_dtype)] * (3 - len(p.init))
        decay = [t.numpy() for t in p.decay] + [np.ones(n, np_dtype)] * (3 - len(p.decay))
        scaling = p.scaling_factor.numpy() if block.tde else np.zeros(n, np_dtype)
        R, v_rest, i_off, thr = p.R.numpy(), p.v_rest.numpy(), p.i_offset.numpy(), p.v_thresh.numpy()
        zero = np.zeros(n, np_dtype)
        rest = ((zero - zero) + i_off) * R + v_rest  # alpha with nothing arriving, in the working precision
        rest = np.where(rest < thr, rest, np.nan).astype(np_dtype)  # a resting point above threshold is none
        meta, weights, off = [], [], 0
        for op, pre, post, r, _ in rec:
            w = op.matrix.numpy()
            ps, qs = block.slices[pre], block.slices[post]
            meta.append((ps.start, ps.stop - ps.start, qs.start, qs.stop - qs.start, r, op.delay, off))
            weights.append(w.ravel())
            off += w.size
        block.kernel_args = dict(
            init=init, decay=decay, scaling=scaling, rest=rest,
            rec_meta=np.array(meta, dtype=np.int64).reshape(-1, 7),
            rec_w=np.concatenate(weights).astype(np_dtype) if weights else np.zeros(0, np_dtype),
            dummy_in=np.zeros((1, 1, 1), np_dtype))

    def _params(self, block: _Block):
        consts = [self.graph.populations[n].constants(self.dt) for n in block.pops]
        sizes = [self.graph.populations[n].size for n in block.pops]

        def vec(get, dtype=None):
            return self._t(np.concatenate([np.full(s, get(c)) for c, s in zip(consts, sizes)]), dtype)

        common = dict(
            init=tuple(vec(lambda c, r=r: c.init[r]) for r in block.receptors),
            decay=tuple(vec(lambda c, r=r: c.decay[r]) for r in block.receptors),
            R=vec(lambda c: c.R), v_rest=vec(lambda c: c.v_rest), exp_tc=vec(lambda c: c.exp_tc),
            v_thresh=vec(lambda c: c.v_thresh), v_reset=vec(lambda c: c.v_reset),
            i_offset=vec(lambda c: c.i_offset), T_refract=vec(lambda c: c.T_refract, torch.int64),
        )
        pops = [self.graph.populations[n] for n in block.pops]

        def start(var, get):  # each neuron's initial state: the population's per-neuron values, else the constants'
            return self._t(np.concatenate([p.initial_array(var, get(c)) for p, c in zip(pops, consts)]))

        block.v_init = start("v", lambda c: c.v_init)
        params = {k: start(k[:-len("_init")], get) if k.endswith("_init") else vec(get)
                  for k, get in block.model.params.items()}
        return cells.Params(**common, **params)

    # ------------------------------------------------------------------ state
    def _run(self, events, duration_ms: float):
        """As Program's; one stream of many events on the engine is converted to spikes in pieces on a
        second core while the engine steps the piece before (``_run_pipelined``)."""
        if (self.kernel == "engine" and self.batch == 1 and _CORES > 1 and isinstance(events, np.ndarray)
                and events.dtype.names and len(events) >= PIPELINE_EVENTS and len(self._sources) == 1):
            recs = self._run_pipelined(events, duration_ms)
            if recs is not None:
                return recs
        return self.step(events, duration_ms)

    def _run_pipelined(self, events, duration_ms: float):
        """The run, from the fresh state, in pieces of PIPELINE_PIECE steps: piece k + 1's events become spikes
        (source_spikes, on the pool's thread) while the engine steps piece k; both release the GIL, and the pool's
        thread also splits each stepped piece's spikes by population. Where the network can be cut in two
        (``engine.pipeline_cut``), piece 0 is stepped in the two parts and timed, and where two parts split the
        work better (``_two_parts_pay``) the run goes on in them (``_run_in_parts``). For events in time order
        on whole-µs steps only (None otherwise: the caller runs the plain way, which also says what is wrong
        with an input). The spikes are the plain run's: each piece's events are exactly its steps' (cut where
        the steps' times begin), and the engine's state carries over between calls."""
        dt_us = self.dt * 1000.0
        n_steps = int(round(duration_ms / self.dt))
        if dt_us != int(dt_us) or abs(duration_ms / self.dt - n_steps) > 1e-9:
            return None
        src = self._sources[0]
        off = self.net.offsets[src.name]
        bounds = np.arange(0, n_steps + PIPELINE_PIECE, PIPELINE_PIECE).clip(max=n_steps)
        cuts = np.empty(len(bounds), np.int64)
        if not _time_cuts(events["t"], bounds * int(dt_us), cuts):
            return None

        def spikes(k):
            steps, idx = source_spikes(events[cuts[k]:cuts[k + 1]], src, self.dt)
            return steps, idx + off

        net, stream, start = self.net, self.streams[0], 0
        src_t, src_i, splits = [], [], []  # the source's spikes as converted; the others' split piece by piece
        bar = self._engine_bar(n_steps)
        if self._cut is not None and len(bounds) > 3:
            # piece 0 in the two parts, stage by stage on this thread, timed: the run goes on in two parts
            # where that is the faster split of the three stages over two cores (see _two_parts_pay)
            first, second = stream.parts(self._cut)
            first.returning(first.out_pop | self._cut_reads)  # and the sources the second part reads
            n0 = int(bounds[1])
            c0 = time.perf_counter()
            steps, gidx = spikes(0)
            c1 = time.perf_counter()
            o1 = first.advance(0, n0, steps, gidx)
            c2 = time.perf_counter()
            o2 = second.advance(0, n0, *self._handed(*o1))
            c3 = time.perf_counter()
            if bar is not None:
                bar.update(n0)
            if _two_parts_pay(c1 - c0, c2 - c1, c3 - c2):
                return self._run_in_parts(spikes, bounds, n_steps, first, second, (steps, gidx), o1, o2, bar)
            stream.join((first, second), self._cut)
            src_t, src_i, splits, start = [steps], [gidx], [self._split(*o1), self._split(*o2)], 1
        pool = _pool()
        stream.returning(net.kind > 0)  # the source's spikes are those converted
        try:
            nxt = pool.submit(spikes, start)
            for k in range(start, len(bounds) - 1):
                steps, gidx = nxt.result()
                src_t.append(steps)
                src_i.append(gidx)
                if k + 2 < len(bounds):
                    nxt = pool.submit(spikes, k + 1)
                ot, oi = stream.advance(int(bounds[k]), int(bounds[k + 1] - bounds[k]), steps, gidx)
                splits.append(pool.submit(self._split, ot, oi))  # on the converting core, the less busy one
                if bar is not None:
                    bar.update(int(bounds[k + 1] - bounds[k]))
        finally:
            stream.returning(np.ones(len(net.names), np.bool_))
            if bar is not None:
                bar.close()
        splits = [x if isinstance(x, tuple) else x.result() for x in splits]
        if start:  # piece 0 ran in two parts: each population's spikes of it are its part's
            spikes_of = self._gathered(splits[2:], splits[:2], self._cut)
        else:
            spikes_of = self._gathered(splits)
        spikes_of[src.name] = (_joined(src_t), _joined(src_i) - off)  # the only source
        rec = Recording(self.dt, self.t, n_steps, spikes_of)
        self.t = n_steps
        return rec

    def _gathered(self, pieces, head=None, owned=None):
        """Each population's spikes end to end (step, local index) from the pieces' splits by population
        (``_split``); ``head``: piece 0's split in the two parts (the first's, the second's), each population's
        taken from the part that ``owned`` it (a mask: the first)."""
        out = {}
        for k, name in enumerate(self.net.names):
            first = [head[0] if owned[k] else head[1]] if head else []
            out[name] = (_joined([t[c[k]:c[k + 1]] for t, _, c in first + pieces]),
                         _joined([i[c[k]:c[k + 1]] for _, i, c in first + pieces]))
        return out

    def _handed(self, times, gidx):
        """Of the first part's spikes, those the second part reads."""
        pop_of = self.net.pop_of
        return engine.select_populations(times, gidx, pop_of, self._cut_reads, engine.buffer(len(gidx)),
                                         engine.buffer(len(gidx)))

    def _run_in_parts(self, spikes, bounds, n_steps, first, second, src0, o1, o2, bar):
        """The pipelined run on from piece 1 with the network cut in two (``engine.pipeline_cut``): the pool's
        thread makes piece k's source spikes and steps the first part over it; the calling thread steps the
        second part over piece k - 1, handed the first part's spikes that it reads. The spikes are the plain
        run's: every route is delivered by the part that owns its post population, in the same order.
        ``src0``, ``o1`` and ``o2``: piece 0's source spikes and the two parts' spikes of it."""
        net, owned = self.net, self._cut
        stream = self.streams[0]
        handed = queue.SimpleQueue()
        stop = threading.Event()

        def run_first():
            try:
                ts, ix, src_t, src_i = [o1[0]], [o1[1]], [src0[0]], [src0[1]]
                for k in range(1, len(bounds) - 1):
                    if stop.is_set():
                        return None
                    t0, n = int(bounds[k]), int(bounds[k + 1] - bounds[k])
                    steps, gidx = spikes(k)
                    ot, oi = first.advance(t0, n, steps, gidx)
                    src_t.append(steps)
                    src_i.append(gidx)
                    ts.append(ot)
                    ix.append(oi)
                    handed.put(self._handed(ot, oi))
                return self._split(_joined(ts), _joined(ix)), (_joined(src_t), _joined(src_i))
            except BaseException as exc:  # the calling thread waits on the queue: hand it the error
                handed.put(exc)
                raise

        future = _pool().submit(run_first)
        pieces = [self._split(*o2)]  # the second part's spikes split by population piece by piece, while it waits
        try:
            for k in range(1, len(bounds) - 1):
                item = handed.get()
                if isinstance(item, BaseException):
                    raise item
                t0, n = int(bounds[k]), int(bounds[k + 1] - bounds[k])
                pieces.append(self._split(*second.advance(t0, n, *item)))
                if bar is not None:
                    bar.update(n)
        finally:
            stop.set()
            if bar is not None:
                bar.close()
        (t_out, i_out, cuts), (src_t, src_i) = future.result()
        stream.join((first, second), owned)
        spikes_of = self._gathered(pieces)  # the second part's populations (the first's are empty there)
        for k, name in enumerate(net.names):
            if owned[k]:
                spikes_of[name] = (t_out[cuts[k]:cuts[k + 1]], i_out[cuts[k]:cuts[k + 1]])
        spikes_of[self._sources[0].name] = (src_t, src_i - net.offsets[self._sources[0].name])  # the only source
        rec = Recording(self.dt, self.t, n_steps, spikes_of)
        self.t = n_steps
        return rec

    def _split(self, times, gidx):
        net = self.net
        t_out, i_out = engine.buffer(len(gidx)), engine.buffer(len(gidx))
        return engine.split_by_population(times, gidx, net.pop_of, net.pop_off, t_out, i_out)

    def reset(self):
        self.t = 0
        if self.kernel == "engine":
            for st in self.streams:
                st.reset()
            return
        for stage in self.stages:
            for b in stage.blocks:
                b.state = b.model.initial(b, self.batch)
        M = self.max_delay
        self.tail = {n: torch.zeros(M, self.batch, p.size, dtype=self.dtype, device=self.device)
                     for n, p in self.graph.populations.items() if not p.is_source}
        empty = np.zeros(0, np.int64)
        self.src_recent = {p.name: (empty, empty, empty) for p in self.graph.sources()}

    # ------------------------------------------------------------------ running
    def _advance(self, spikes, n_steps):
        if self.kernel == "engine":
            return self._advance_engine(spikes, n_steps)
        from tqdm import tqdm

        parts = [[] for _ in range(self.batch)]
        starts = range(self.t, self.t + n_steps, self.chunk)
        bar = tqdm(total=n_steps, desc=f"torch {str(self.device)}", unit="step", leave=False,
                   disable=True if self.progress is False or (self.progress is None and n_steps < 2000) else None)
        for start in starts:
            T = min(self.chunk, self.t + n_steps - start)
            window = self._window(spikes, start, T)
            for b in range(self.batch):
                parts[b].append(self._record(window, b, start, T))
            bar.update(T)
        bar.close()
        if not parts[0]:
            return [Recording.empty(self.dt, self.t, self.graph.populations) for _ in range(self.batch)]
        return [Recording.concatenate(p) for p in parts]

    def _advance_engine(self, spikes, n_steps):
        """One compiled call per stream and piece of up to ENGINE_PIECE steps (the progress bar's
        granularity); streams run on threads (the engine releases the GIL). A call of one piece (a closed
        loop's package) is one compiled call per stream that also splits the spikes by population."""
        offsets = self.net.offsets
        src = []
        for sp in spikes:  # source spikes in the global index space, sorted by step then index
            if len(sp) == 1:  # one source: already sorted so
                (name, (steps, idx)), = sp.items()
                src.append((steps.astype(np.int64, copy=False), (idx + offsets[name]).astype(np.int64, copy=False)))
                continue
            steps = np.concatenate([s for s, _ in sp.values()] + [np.zeros(0, np.int64)]).astype(np.int64)
            idx = np.concatenate([i + offsets[n] for n, (_, i) in sp.items()] + [np.zeros(0, np.int64)])
            order = np.lexsort((idx, steps))
            src.append((steps[order], idx[order].astype(np.int64)))
        if n_steps <= ENGINE_PIECE:  # one piece (a closed loop's package): one compiled call per stream
            return _parallel(lambda b: self._split_recording(
                *self.streams[b].advance_split(self.t, n_steps, *src[b]), n_steps), self.batch)
        bar = self._engine_bar(n_steps)
        outs = [([], []) for _ in range(self.batch)]

        def piece(b, t0, n, last):
            s, i = src[b]
            lo, hi = np.searchsorted(s, [t0, t0 + n])
            ot, oi = self.streams[b].advance(t0, n, s[lo:hi], i[lo:hi])
            outs[b][0].append(ot)
            outs[b][1].append(oi)
            if last:  # the stream's recording, in the same task (one hand-over per piece, none more)
                ts, ix = outs[b]
                return self._engine_recording(_joined(ts), _joined(ix), n_steps)

        starts = range(self.t, self.t + n_steps, ENGINE_PIECE)
        for t0 in starts:
            n = min(ENGINE_PIECE, self.t + n_steps - t0)
            recs = _parallel(lambda b: piece(b, t0, n, t0 == starts[-1]), self.batch)
            if bar is not None:
                bar.update(n)
        if bar is not None:
            bar.close()
        return recs

    def _engine_bar(self, n_steps):
        """The engine's progress bar over ``n_steps``, or None: a short call makes no bar at all (building
        one costs as much as a package)."""
        if self.progress is False or (self.progress is None and n_steps < 2000):
            return None
        from tqdm import tqdm

        return tqdm(total=n_steps, desc="torch engine", unit="step", leave=False, disable=None)

    def _map(self, fn, items):
        """The streams' source spikes on the engine's threads (a batch's conversion is per stream too)."""
        if self.kernel != "engine":
            return [fn(x) for x in items]
        return _parallel(lambda b: fn(items[b]), len(items))

    def _engine_recording(self, times, gidx, n_steps):
        return self._split_recording(*self._split(times, gidx), n_steps)

    def _split_recording(self, t_out, i_out, cuts, n_steps):
        c = cuts.tolist()  # Python ints slice faster than numpy's
        spikes = {n: (t_out[c[k]:c[k + 1]], i_out[c[k]:c[k + 1]]) for k, n in enumerate(self.net.names)}
        return Recording(self.dt, self.t, n_steps, spikes)

    def _window(self, spikes, start, T):
        M, B = self.max_delay, self.batch
        self._bufs = {}  # fused blocks' spike buffers: name -> (array, column offset)
        self._traces = {}  # record_v populations: name -> (T, B, n) membrane after each step
        self._syn_traces = {}  # record_syn populations: name -> (T, B, 2, n) synaptic state after each step
        hist = {}  # name -> (M + T, B, n): M steps of history, then this window
        src = {}  # source name -> (step, stream, neuron) of its spikes in steps start - M .. start + T - 1
        for p in self.graph.sources():
            parts = [self.src_recent[p.name]]
            for b, sp in enumerate(spikes):
                steps, idx = sp[p.name]
                lo, hi = np.searchsorted(steps, [start, start + T])
                parts.append((steps[lo:hi], np.full(hi - lo, b), idx[lo:hi]))
            src[p.name] = tuple(np.concatenate([q[i] for q in parts]) for i in range(3))
            keep = src[p.name][0] >= start + T - M
            self.src_recent[p.name] = tuple(a[keep] for a in src[p.name])
            if self.connectivity == "structured":
                x = torch.zeros(M + T, B, p.size, dtype=self.dtype, device=self.device)
                s, b, i = src[p.name]
                dev = self.device
                x[torch.as_tensor(s - start + M, device=dev), torch.as_tensor(b, device=dev),
                  torch.as_tensor(i, device=dev)] = 1.0
                hist[p.name] = x
        for stage in self.stages:
            if not stage.blocks:
                continue
            for n in stage.pops:
                if self.graph.populations[n].is_source:
                    continue  # a source can share a stage with bias-driven populations
                x = torch.empty(M + T, B, self.graph.populations[n].size, dtype=self.dtype, device=self.device)
                x[:M] = self.tail[n]
                hist[n] = x
            # Feed-forward input of the whole window, per block and receptor.
            inputs = {id(b): [None] * len(b.receptors) for b in stage.blocks}
            events = {}  # (pre, delay) -> spike list of the window's shifted input, shared by its ops
            for op, pre, post, r, block in ([] if stage.fused else stage.ff):
                if op.needs == "events":
                    key = (pre, op.delay)
                    if key not in events:
                        events[key] = self._events(pre, op.delay, hist, src, start, T)
                    contrib = op(events[key], T * B).reshape(T, B, -1)
                else:
                    contrib = op(hist[pre][M - op.delay:M - op.delay + T].reshape(T * B, -1)).reshape(T, B, -1)
                acc = inputs[id(block)]
                if acc[r] is None:
                    acc[r] = torch.zeros(T, B, block.n, dtype=self.dtype, device=self.device)
                acc[r][:, :, block.slices[post]] += contrib
            if stage.fused:
                self._deliver_fused(stage, inputs, hist, src, start, T)
                self._run_fused(stage, inputs, hist, T)
                continue
            traces = {n: torch.empty(T, B, self.graph.populations[n].size, dtype=self.dtype, device=self.device)
                      for n in stage.pops if n in self.record_v}
            syn = {n: torch.empty(T, B, 2, self.graph.populations[n].size, dtype=self.dtype, device=self.device)
                   for n in stage.pops if n in self.record_syn}
            biases = {id(b): bias for b in stage.blocks if (bias := self._biases(b, start, T)) is not None}
            for k in range(T):
                step_in = {}
                for b in stage.blocks:
                    step_in[id(b)] = [None if a is None else a[k] for a in inputs[id(b)]]
                for op, pre, post, r, block in stage.rec:
                    x = hist[pre][M + k - op.delay]
                    if op.needs == "events":
                        nz = torch.nonzero(x)
                        contrib = op((nz[:, 0], nz[:, 1]), B)
                    else:
                        contrib = op(x)
                    cur = step_in[id(block)]
                    cur[r] = contrib.new_zeros(B, block.n) if cur[r] is None else cur[r].clone()
                    cur[r][:, block.slices[post]] += contrib
                for b in stage.blocks:
                    params = b.params if id(b) not in biases else b.params._replace(i_offset=biases[id(b)][k])
                    s, b.state = b.model.step(tuple(step_in[id(b)]), b.state, params)
                    s = s.to(self.dtype)
                    for n in b.pops:
                        hist[n][M + k] = s[:, b.slices[n]]
                        if n in traces:
                            traces[n][k] = b.state.v[:, b.slices[n]]
                        if n in syn:  # LIF and CondLIF: I = (excitatory, inhibitory)
                            syn[n][k, :, 0] = b.state.I[0][:, b.slices[n]]
                            syn[n][k, :, 1] = b.state.I[1][:, b.slices[n]]
            self._traces.update(traces)
            self._syn_traces.update(syn)
        for n, x in hist.items():
            if n in self.tail:
                self.tail[n] = x[-M:].clone()
        return {n: x[M:] for n, x in hist.items()}, src

    def _biases(self, block, start, T):
        """(T, n) bias of a block's neurons over a window, i_offset plus the injected currents; None without any."""
        parts = [current_offsets(self.graph, n, start, T) for n in block.pops]
        if all(p is None for p in parts):
            return None
        off = np.concatenate([np.zeros((T, self.graph.populations[n].size)) if p is None else p
                              for n, p in zip(block.pops, parts)], axis=1)
        return block.params.i_offset + self._t(off)

    def _deliver_fused(self, stage, inputs, hist, src, start, T):
        """Feed-forward input of a fused stage, delivered by the CPU kernel."""
        M, B = self.max_delay, self.batch
        events = {}  # (pre, delay) -> (row, neuron) spike list, shared by the projections of pre
        for op, pre, post, r, block in stage.ff:
            acc = inputs[id(block)]
            if acc[r] is None:
                acc[r] = torch.zeros(T, B, block.n, dtype=self.dtype)
            out = acc[r].numpy().reshape(T * B, block.n)
            key = (pre, op.delay)
            if key not in events:
                if pre in src:
                    events[key] = self._source_events(pre, op.delay, src, start, T)
                else:
                    buf, off = self._buffer_of(pre, hist)
                    events[key] = cpu_kernel.spike_list(buf, M - op.delay, M - op.delay + T, off,
                                                        self.graph.populations[pre].size)
            rows, idx = events[key]
            cpu_kernel.deliver_list(rows, idx, op.indptr.numpy(), op.post.numpy(), op.weight.numpy(), out,
                                    block.slices[post].start, self.graph.populations[post].size,
                                    (post, r) in self.shared, self._tmp)

    def _buffer_of(self, name, hist):
        """The numpy spike buffer holding population ``name`` and its column offset there."""
        if name in self._bufs:
            return self._bufs[name]
        return hist[name].contiguous().numpy(), 0

    def _source_events(self, pre, delay, src, start, T):
        """Spikes of source ``pre`` delayed by ``delay`` as (row, neuron), row = window step * batch +
        stream, sorted by row then neuron (the reference's summation order)."""
        s, b, i = src[pre]
        k = s + delay - start
        keep = (k >= 0) & (k < T)
        rows = k[keep] * self.batch + b[keep]
        order = np.lexsort((i[keep], rows))
        return rows[order].astype(np.int64), i[keep][order].astype(np.int64)

    def _run_fused(self, stage, inputs, hist, T):
        M, B = self.max_delay, self.batch
        for b in stage.blocks:
            a = b.kernel_args
            buf = torch.empty(M + T, B, b.n, dtype=self.dtype)
            for n in b.pops:
                buf[:M, :, b.slices[n]] = self.tail[n]
            st, p = b.state, b.params
            I = [t.numpy() for t in st.I] + [np.zeros((B, b.n), a["rest"].dtype)] * (3 - len(st.I))
            tde = b.tde
            m = st.m.numpy() if tde else np.zeros((B, b.n), a["rest"].dtype)
            trig_old = st.trig_old.numpy() if tde else m
            ins = [None if x is None else x.numpy() for x in inputs[id(b)]] + [None] * (3 - len(b.receptors))
            cpu_kernel.window_kernel(
                buf.numpy(), M, *[a["dummy_in"] if x is None else x for x in ins], *[x is not None for x in ins],
                tde, st.v.numpy(), st.refract.numpy(), I[0], I[1], I[2], m, trig_old,
                *a["init"], *a["decay"], p.R.numpy(), p.v_rest.numpy(), p.exp_tc.numpy(), p.v_thresh.numpy(),
                p.v_reset.numpy(), p.i_offset.numpy(), p.T_refract.numpy(), a["scaling"], a["rest"],
                a["rec_meta"], a["rec_w"])
            for n in b.pops:
                hist[n] = buf[:, :, b.slices[n]]
                self._bufs[n] = (buf.numpy(), b.slices[n].start)

    def _events(self, pre, delay, hist, src, start, T):
        """As :meth:`_source_events`, as tensors, for any population (the torch path)."""
        if pre in src:
            rows, idx = self._source_events(pre, delay, src, start, T)
            return torch.as_tensor(rows, device=self.device), torch.as_tensor(idx, device=self.device)
        M = self.max_delay
        nz = torch.nonzero(hist[pre][M - delay:M - delay + T].reshape(T * self.batch, -1))
        return nz[:, 0], nz[:, 1]

    def _record(self, window, b, start, T):
        hist, src = window
        spikes = {}
        for n in self.graph.populations:
            if n in src:
                s, bs, i = src[n]
                keep = (bs == b) & (s >= start) & (s < start + T)
                order = np.lexsort((i[keep], s[keep]))
                spikes[n] = (s[keep][order].astype(np.int64), i[keep][order].astype(np.int64))
            elif n in self._bufs:
                buf, off = self._bufs[n]
                rows, i = cpu_kernel.spike_list(buf[:, b:b + 1], self.max_delay, self.max_delay + T, off,
                                                self.graph.populations[n].size)
                spikes[n] = (rows + start, i)
            else:
                nz = torch.nonzero(hist[n][:, b, :]).cpu().numpy()
                spikes[n] = (nz[:, 0].astype(np.int64) + start, nz[:, 1].astype(np.int64))
        v = {n: self._traces[n][:, b, :].cpu().numpy().astype(np.float64) for n in self.record_v}
        syn = {n: self._syn_traces[n][:, b].cpu().numpy().astype(np.float64) for n in self.record_syn}
        return Recording(self.dt, start, T, spikes, v, syn)


ENGINE_PIECE = 2048  # steps per compiled engine call
PIPELINE_EVENTS = 200_000  # a run of one stream with this many events converts them while it steps
PIPELINE_PIECE = 32  # steps per converted piece


def _time_cuts_py(t, starts, cuts) -> bool:
    """Whether the times ``t`` are in time order and, if so, where each of the ascending ``starts`` cuts them
    (``cuts[k]``: the first index with t >= starts[k], as a left searchsorted), in one pass over t."""
    j = 0
    for k in range(t.shape[0]):
        if k and t[k] < t[k - 1]:
            return False
        while j < starts.shape[0] and t[k] >= starts[j]:
            cuts[j] = k
            j += 1
    cuts[j:] = t.shape[0]
    return True


try:
    from numba import njit

    _time_cuts = njit(cache=True, nogil=True)(_time_cuts_py)
except ImportError:
    _time_cuts = _time_cuts_py


def _two_parts_pay(convert: float, first: float, second: float) -> bool:
    """Whether a pipelined run is faster with the network in two parts: (converting and the first part on one
    core, the second part on the other) against (converting on one, the whole network on the other), from
    the three stages' times on piece 0. Dense input makes converting the slow stage (1,000 Hz/px: 74 ms of
    a 441 ms run here, against 80 ms for the first part and 42 for the second), a ball alone the network."""
    return max(convert + first, second) < max(convert, first + second)


def _joined(arrays: list[np.ndarray]) -> np.ndarray:
    """int64 arrays end to end, in the engine's memory (``engine.buffer``)."""
    return np.concatenate(arrays, out=engine.buffer(sum(len(a) for a in arrays)))


def stream_shares(n: int) -> list[range]:
    """How batched engine runs split ``n`` streams over the cores: one contiguous share per core."""
    k = min(_CORES, n) or 1
    return [range(n * c // k, n * (c + 1) // k) for c in range(k)]


def _parallel(fn, n: int) -> list:
    """``[fn(b) for b in range(n)]`` on all cores: the streams cut into one contiguous share per core, the
    calling thread running the first share and the pool's threads the others. Shares, not a queue of
    streams: a queue lets a thread that woke first take a second stream while a core sits idle."""
    parts = stream_shares(n) if n > 1 else [range(n)]  # n = 1: a closed loop's package, every package
    if len(parts) == 1:
        return [fn(b) for b in range(n)]
    pool = _pool()
    share = lambda c: [fn(b) for b in parts[c]]  # noqa: E731
    futures = [pool.submit(share, c) for c in range(1, len(parts))]
    out = share(0)
    for f in futures:
        out += f.result()
    return out


def _pool():
    """The engine's threads beside the calling one (one per other core), made on first use."""
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=_CORES - 1, thread_name_prefix="snn-engine")
    return _POOL


_POOL = None
_CORES = os.cpu_count() or 1  # asked once: the call reads /sys, ~3 µs, and a closed loop steps per package


def compile_torch(graph: Graph, **options) -> TorchProgram:
    return TorchProgram(graph, **options)
