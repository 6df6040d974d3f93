"""The exact event-driven CPU engine: the reference's arithmetic, only the necessary work.

One compiled call (numba, no fast-math, cached in ``__pycache__``) advances
one stream by a whole package or run. Per step it

1. delivers the spikes of step t - d along every route (projection x delay)
   in the reference's order — routes in declaration order, spiking pre
   neurons ascending, synapses in expansion (CSR) order — straight into the
   post neurons' receptor inputs: no dense per-window input arrays. A
   receptor fed by several routes sums each route apart first, as the
   reference does. A route whose every row reaches the same contiguous posts
   (all-to-all, population-to-one) adds each spike's row over that range at
   once, a vectorised add;
2. updates only the *active* neurons. A neuron becomes active when input
   reaches it and leaves the set once a step without input left its whole
   state (v, refractory timer, currents, TDE latch) unchanged: the no-input
   update is then a fixed point, and skipping it is exact. Exact rest is one
   such point; a membrane stuck a few ulps from rest (where
   ``alpha - exp_tc * (alpha - v)`` rounds back to v) is another. The few
   slots that fired or reached a fixed point are found 8 flags at a time;
3. puts each population's spikes in ascending order (few: an insertion sort;
   many against its size: marks read back in index order) so that the next
   delivery visits them in that order, and keeps the last ``max_delay``
   steps' spikes in a ring, population by population.

A call writes the spikes into buffers its caller sized (numpy's memory, from
the spikes per step seen so far); when they are full it stops after the step
and the caller goes on in larger ones, so the compiled code never allocates.
Two threads can step one stream together (``Stream.parts``): a feed-forward
cut (``pipeline_cut``) gives the first the sources and the layers before it,
the second the rest, a piece of steps behind, handed the first's spikes as
its sources; each delivers the routes into its own populations, in the same
order, so the spikes are those of one thread.

Neurons are indexed over all populations (sources included, so one index
space serves delivery and recording). Each population's active neurons sit
in contiguous *slots* within its own index range, updated in one branch-free
pass with the population's constants as scalars, which the compiler
vectorises; parked neurons keep their state in a per-neuron store, one cache
line each. Float32 runs the same code on float32 arrays (close, not exact).
"""

from __future__ import annotations

import copy

import numpy as np

from snn_graph.graph import Graph, csr_indptr
from snn_graph.errors import GraphError
from snn_graph.models import FLUSH_THRESHOLD, LATCH_THRESHOLD, Izhikevich

from .models import ENGINE_BRANCHES, model_of

try:
    from numba import njit
except ImportError:  # optional (cpu_kernel.available() says so): the torch cells are the fallback
    njit = None


#: the engine's branches (the ``engine`` column of backends/torch/models.py); 0 is a source
LIF, TDE, IZH, COND = (ENGINE_BRANCHES.index(k) for k in ("LIF", "TDE", "Izhikevich", "CondLIF"))
IZH_TQ_OFFSET = Izhikevich.TQ_OFFSET


class Network:
    """The graph as flat arrays: per-population constants and the routes in the reference's order.

    Neurons are indexed over all populations in declaration order (sources
    included), ``pop_off[k]`` being population k's first index."""

    CONSTANTS = ("init0", "init1", "init2", "dec0", "dec1", "dec2", "R", "v_rest", "exp_tc", "v_thresh",
                 "v_reset", "i_offset", "scaling", "a", "b", "d", "dt", "e_rev_E", "e_rev_I")

    def __init__(self, graph: Graph, np_dtype):
        self.graph = graph
        self.dtype = np.dtype(np_dtype)
        names = list(graph.populations)
        self.names = names
        P = len(names)
        sizes = np.array([graph.populations[n].size for n in names], np.int64)
        self.pop_off = np.zeros(P + 1, np.int64)
        np.cumsum(sizes, out=self.pop_off[1:])
        N = int(self.pop_off[-1])
        self.n = N
        self.offsets = {n: int(self.pop_off[k]) for k, n in enumerate(names)}
        self.pop_of = np.repeat(np.arange(P, dtype=np.int64), sizes)
        self.kind = np.zeros(P, np.int64)  # 0 source, else the model's branch (ENGINE_BRANCHES; torch/models.py)
        self.const = np.zeros((len(self.CONSTANTS), P), self.dtype)  # rows: CONSTANTS
        self.const[3:6] = 1.0  # unused receptors keep a zero current
        self.T_refract = np.zeros(P, np.int64)
        self.init = np.zeros((6, N), self.dtype)  # per neuron the state slots' values at a reset (v first)
        for k, name in enumerate(names):
            pop = graph.populations[name]
            if pop.is_source:
                continue
            c = pop.constants(graph.dt)
            model = model_of(pop)
            if model.engine is None:
                raise GraphError(f"population {name!r}: model {pop.model.kind!r} has no branch in the compiled engine",
                                 fix="use kernel='torch' (or auto, which picks it)")
            self.kind[k] = model.engine_code
            for r, rec in enumerate(pop.model.receptors):
                self.const[r, k] = c.init[rec]
                self.const[3 + r, k] = c.decay[rec]
            for row, attr in enumerate(("R", "v_rest", "exp_tc", "v_thresh", "v_reset", "i_offset"), start=6):
                self.const[row, k] = getattr(c, attr)
            for row, attr in enumerate(("scaling_factor", "a", "b", "d", "dt", "e_rev_E", "e_rev_I"), start=12):
                self.const[row, k] = getattr(c, attr)
            self.T_refract[k] = c.T_refract
            own = slice(self.pop_off[k], self.pop_off[k + 1])
            self.init[0, own] = pop.initial_array("v", c.v_init)
            for r, initial in (model.engine_state or {}).items():  # Izhikevich: u, h where the TDE keeps m, trig_old
                var = (model.engine_state_names or {}).get(r)
                self.init[r, own] = pop.initial_array(var, initial(c)) if var else initial(c)
        self.stateful = np.flatnonzero(self.kind[self.pop_of] > 0).astype(np.int64)
        self._routes(graph)
        # the neurons whose first update (no input can arrive in step 0) changes their state: the others
        # start parked, which is exact (skipping a fixed point's update) and makes a reset cheap
        self.awake = self.stateful
        probe = Stream(self)
        probe.advance(0, 1, np.zeros(0, np.int64), np.zeros(0, np.int64))
        self.awake = np.sort(np.concatenate([probe.slot_neuron[self.pop_off[p]:self.pop_off[p] + probe.n_act[p]]
                                             for p in range(P)] + [np.zeros(0, np.int64)]))

    def _routes(self, graph: Graph):
        index = {n: k for k, n in enumerate(self.names)}
        pre_pop, post_pop, post_off, rec, delay, indptr_off, syn_off, block = [], [], [], [], [], [], [], []
        indptrs, posts, weights = [], [], []
        n_ind = n_syn = 0
        feeds: dict = {}
        keys = []
        for proj in graph.projections:
            syn = graph.expand(proj)
            n_pre = graph.populations[proj.pre].size
            r = graph.populations[proj.post].model.receptors.index(proj.receptor)
            for d, pre, post, w in syn.by_delay():
                ip = csr_indptr(pre, n_pre)
                pre_pop.append(index[proj.pre])
                post_pop.append(index[proj.post])
                post_off.append(self.pop_off[index[proj.post]])
                rec.append(r)
                delay.append(int(d))
                indptr_off.append(n_ind)
                syn_off.append(n_syn)
                indptrs.append(ip)
                block.append(_block(ip, np.asarray(post, np.int64)))
                posts.append(np.asarray(post, np.int64))
                weights.append(np.asarray(w, np.float64))
                n_ind += len(ip)
                n_syn += len(post)
                feeds[(proj.post, r)] = feeds.get((proj.post, r), 0) + 1
                keys.append((proj.post, r))
        shared = [feeds[key] > 1 for key in keys]  # a receptor fed by several routes sums each apart
        i64 = lambda a: np.asarray(a, np.int64)  # noqa: E731
        self.r_pre_pop, self.r_post_off, self.r_rec, self.r_delay = i64(pre_pop), i64(post_off), i64(rec), i64(delay)
        self.r_post_pop = i64(post_pop)
        self.r_indptr_off, self.r_syn_off = i64(indptr_off), i64(syn_off)
        self.r_shared = np.asarray(shared, np.bool_)
        self.r_block = np.array(block, np.int64).reshape(-1, 2)  # (first post, count), or (-1, 0)
        self.indptr = np.concatenate(indptrs) if indptrs else np.zeros(1, np.int64)
        self.syn_post = np.concatenate(posts) if posts else np.zeros(0, np.int64)
        self.syn_w = (np.concatenate(weights) if weights else np.zeros(0)).astype(self.dtype)
        self.max_delay = max(delay, default=1)
        tables = [_sums_table(ip, w.astype(self.dtype), nb) for ip, w, (_, nb) in zip(indptrs, weights, block)]
        self.r_table_off = np.full(len(tables), -1, np.int64)
        n_tab = 0
        for q, tab in enumerate(tables):
            if tab is not None:
                self.r_table_off[q] = n_tab
                n_tab += tab.size
        self.sums = np.concatenate([t.ravel() for t in tables if t is not None] + [np.zeros(0, self.dtype)])
        self._pad_rows()

    def _pad_rows(self):
        """Rows of 2 to 4 synapses (a convolution over the input, stride 2: each pixel reaches 1, 2 or 4 cells)
        padded to 4, and rows of at most 1 (a pooling, the segment map into the DS populations) padded to 1,
        with weight 0 onto a spare slot (index n), for routes that feed their receptor alone. Their delivery
        is 4 (or 1) additions per spike, unrolled, with no row bounds read: a loop over a row's length costs
        a mispredicted branch per spike, more than the additions (100 Hz/px, the engine alone: 45.5 -> 41.0
        ms a run with rows of 4, 43.9 -> 38.9 ms with rows of 1 too). The real synapses keep their order, so
        each neuron's input is summed as the reference sums it."""
        R = len(self.r_delay)
        self.r_pad_off = np.full(R, -1, np.int64)  # where a padded route's rows start, else -1
        self.r_pad_w = np.zeros(R, np.int64)  # its rows' width: 1 or PAD_WIDTH
        posts, weights = [], []
        n_pad = 0
        for q in range(R):
            if self.r_shared[q] or self.r_block[q, 1] > 0 or self.r_table_off[q] >= 0:
                continue
            n_pre = int(self.pop_off[self.r_pre_pop[q] + 1] - self.pop_off[self.r_pre_pop[q]])
            ip = self.indptr[self.r_indptr_off[q]:self.r_indptr_off[q] + n_pre + 1]
            lens = np.diff(ip)
            widest = int(lens.max(initial=0))
            width = 1 if widest == 1 else PAD_WIDTH
            if not 1 <= widest <= PAD_WIDTH or width * n_pre > 2 * int(ip[-1] - ip[0]) + 64:  # too few to pad
                continue
            self.r_pad_w[q] = width
            rows = np.repeat(np.arange(n_pre), lens)
            place = rows * width + np.arange(len(rows)) - np.repeat(ip[:-1] - ip[0], lens)
            syn = slice(self.r_syn_off[q] + ip[0], self.r_syn_off[q] + ip[-1])
            post = np.full(n_pre * width, self.n, np.int64)
            w = np.zeros(n_pre * width, self.dtype)
            post[place] = self.r_post_off[q] + self.syn_post[syn]
            w[place] = self.syn_w[syn]
            self.r_pad_off[q] = n_pad
            posts.append(post)
            weights.append(w)
            n_pad += len(post)
        self.pad_post = np.concatenate(posts + [np.zeros(0, np.int64)])
        self.pad_w = np.concatenate(weights + [np.zeros(0, self.dtype)])

    #: the per-route arrays, which a part (``part``) keeps for its own routes only
    ROUTE_ARRAYS = ("r_pre_pop", "r_post_pop", "r_post_off", "r_rec", "r_delay", "r_indptr_off", "r_syn_off",
                    "r_shared", "r_block", "r_table_off", "r_pad_off", "r_pad_w")

    def part(self, owned: np.ndarray) -> Network:
        """This network as one of two threads steps it (``Stream.parts``): the populations ``owned`` (a mask
        over the populations) are updated and fed by their routes as here, in the same order; every other
        population is a source, whose spikes the caller hands over; routes into those are left out. The
        synapses and constants are this network's own arrays, not copies."""
        part = copy.copy(self)
        keep = owned[self.r_post_pop]
        for name in self.ROUTE_ARRAYS:
            setattr(part, name, getattr(self, name)[keep])
        part.kind = np.where(owned, self.kind, 0)
        part.awake = self.awake[owned[self.pop_of[self.awake]]]
        return part


def pipeline_cut(net: Network) -> np.ndarray | None:
    """Which populations the first of two threads steps when they share one stream (``Stream.parts``): the
    sources and a set that holds every population with a route into one of its own, so no spike flows back
    from the second part and the second, a piece behind, is handed every spike it reads. Of the prefixes of
    a topological order, the one that splits the neurons most evenly; None when no cut leaves neurons on
    both sides (a single layer, or every population in one loop)."""
    P = len(net.names)
    reach = np.eye(P, dtype=bool)  # reach[a, b]: a spike of a can reach b
    reach[net.r_pre_pop, net.r_post_pop] = True
    for k in range(P):
        reach |= reach[:, k:k + 1] & reach[k:k + 1, :]
    neurons = np.diff(net.pop_off) * (net.kind > 0)
    total = int(neurons.sum())
    owned = net.kind == 0  # the sources first
    best, cut = total, None
    for p in sorted(range(P), key=lambda p: (int(reach[:, p].sum()), p)):  # ancestors first
        owned[p] = True
        n1 = int(neurons[owned].sum())
        if 0 < n1 < total and not reach[np.ix_(~owned, owned)].any() and max(n1, total - n1) < best:
            best, cut = max(n1, total - n1), owned.copy()
    return cut


#: the synapses per padded row (Network._pad_rows)
PAD_WIDTH = 4

#: entries one route's table of running sums may hold (a DS population into the angle readout: 463 x 36)
SUMS_TABLE_MAX = 1 << 20


def _sums_table(indptr: np.ndarray, weights: np.ndarray, nb: int):
    """For an all-to-all block whose rows are all the same, bit for bit (a DS population's row into the
    angle readout depends on its direction only): row k of the table is what k spikes add to each post,
    summed one spike after another in the state's dtype, as the delivery would (k * w rounds otherwise).
    The delivery then reads one row per step instead of adding every spike's row. None for other routes."""
    n_rows = int(np.count_nonzero(np.diff(indptr)))
    if nb == 0 or n_rows < 2 or (n_rows + 1) * nb > SUMS_TABLE_MAX:
        return None
    rows = weights.reshape(n_rows, nb)
    bits = rows.view(np.int64 if rows.dtype.itemsize == 8 else np.int32)
    if not (bits == bits[0]).all():
        return None
    table = np.zeros((n_rows + 1, nb), weights.dtype)
    for k in range(n_rows):
        table[k + 1] = table[k] + rows[0]  # one IEEE addition per element, in the dtype: the delivery's own
    return table


def _block(indptr: np.ndarray, post: np.ndarray) -> tuple[int, int]:
    """(first, count) when every pre neuron with synapses reaches the same posts first .. first + count - 1,
    in that order (an all-to-all block: the DS populations into the angle readout); (-1, 0) otherwise."""
    lengths = np.diff(indptr)
    n = int(lengths.max(initial=0))
    if n == 0 or np.any(lengths[lengths > 0] != n):
        return -1, 0
    rows = post.reshape(-1, n)
    return (int(rows[0, 0]), n) if np.all(rows == rows[0, 0] + np.arange(n)) else (-1, 0)


#: int64 entries in 4 MB: numpy asks the kernel for huge pages from that size on
HUGE_PAGES = 1 << 19


def buffer(n: int) -> np.ndarray:
    """n int64 entries, numpy's memory. From half of 4 MB on they are the start of a 4 MB array at least, which
    numpy asks to come in huge pages: first touching fresh 4 KB pages (and numba's memory, which never has huge
    pages) costs more than the stepping on an input of millions of events. Below that a huge page, zeroed
    whole on its first touch, would cost more than the 4 KB pages that are used."""
    if n < HUGE_PAGES // 2:
        return np.empty(n, np.int64)
    return np.empty(max(n, HUGE_PAGES), np.int64)[:n]


class Stream:
    """The state of one stream. Each population's active neurons live in *slots* of its own index
    range, contiguous, so its update is one branch-free pass over a few arrays with the
    population's constants as scalars, which the compiler vectorises. A neuron at a fixed point
    is parked in the per-neuron store until input reaches it again."""

    def __init__(self, net: Network):
        self.net = net
        f, N, L = net.dtype, net.n, net.max_delay + 1
        # parked v, I0, I1, I2, m, trig_old, refractory timer: one neuron's in one cache line, valid where
        # its stamp is the stream's epoch (the last entry; a reset starts a new one, so every neuron's
        # parked state is then its initial one, with nothing rewritten)
        self.store = np.empty((N, 8), f)
        self.stamp = np.full(N + 1, -1, np.int64)
        self.stamp[N] = 0
        # per slot: v, I0, I1, I2, m, trig_old, input 0, 1, 2 (a free slot's are 0); slot n: the padding's
        self.slot = np.zeros((9, N + 1), f)
        self.slot_refract = np.empty(N, np.int64)
        # per slot, 1: fired this step, 2: at a fixed point; bytes, read 8 at a time (padded to whole words)
        self.slot_flags = np.zeros(-(-N // 8) * 8, np.uint8)
        self.flagged = np.empty(N, np.int64)
        self.slot_neuron = np.empty(N, np.int64)
        self.slot_of = np.full(N + 1, -1, np.int64)
        self.slot_of[N] = N  # the padded rows' spare slot (Network._pad_rows), never a neuron's
        self.n_act = np.zeros(len(net.names), np.int64)
        self.tmp = np.zeros(N, f)  # zero between routes
        self.touched = np.zeros(N, np.bool_)
        self.touch = np.empty(N, np.int64)
        self.ring = np.empty((L, N), np.int64)  # read only within bounds
        self.bounds = np.empty((L, len(net.names) + 1), np.int64)
        self.spk = np.empty(N, np.int64)
        self.spk_cut = np.empty(len(net.names) + 1, np.int64)  # each population's first spike in spk, this step
        self.marks = np.zeros(-(-N // 8) * 8, np.uint8)  # zero between steps (_ascending)
        self.work = np.empty(2, np.int64)  # neuron updates, synaptic events (for profiles)
        self.per_step = 0.0  # the most spikes returned per step of a call so far, the sources' not counted
        self.returning(np.ones(len(net.names), np.bool_))
        self.part_per_step = [0.0, 0.0]  # the same for the two parts (``parts``), kept from run to run
        self.reset()

    STATE = ("store", "stamp", "slot", "slot_refract", "slot_neuron", "slot_of", "n_act")
    SCRATCH = ("tmp", "touched", "touch", "spk", "spk_cut", "marks", "work", "slot_flags", "flagged")

    def parts(self, owned: np.ndarray) -> tuple[Stream, Stream]:
        """Two streams that step this one together, each on its own thread: the first the populations
        ``owned`` (``pipeline_cut``), the second the others, a piece of steps behind, handed the first's
        spikes as its sources. They share this stream's state (each writes its own populations' slots and
        store only) and have their own scratch and ring; ``join`` makes this stream whole again."""
        out = []
        for k, mask in enumerate((owned, ~owned)):
            part = object.__new__(Stream)
            part.net = self.net.part(mask)
            for name in self.STATE:
                setattr(part, name, getattr(self, name))
            part.per_step = self.part_per_step[k]
            for name in self.SCRATCH:
                setattr(part, name, np.zeros_like(getattr(self, name)))
            part.ring, part.bounds = self.ring.copy(), self.bounds.copy()
            part.returning(mask & (self.net.kind > 0))  # its own populations' spikes only
            out.append(part)
        return out[0], out[1]

    def join(self, parts: tuple[Stream, Stream], owned: np.ndarray):
        """After ``parts`` stepped to the same step: the ring holds each population's spikes from the part
        that made them, in index order, as if this stream had stepped alone."""
        P = len(self.net.names)
        for r in range(self.ring.shape[0]):
            c = 0
            for p in range(P):
                part = parts[0] if owned[p] else parts[1]
                a, b = part.bounds[r, p], part.bounds[r, p + 1]
                self.bounds[r, p] = c
                self.ring[r, c:c + b - a] = part.ring[r, a:b]
                c += b - a
            self.bounds[r, P] = c
        self.work[:] = parts[0].work + parts[1].work
        self.part_per_step = [parts[0].per_step, parts[1].per_step]

    def reset(self):
        net = self.net
        _reset(net.awake, self.bounds, self.work, net.pop_of, net.pop_off, *self._state())

    def _state(self):
        return (self.store, self.stamp, self.net.init, self.slot, self.slot_refract, self.slot_neuron,
                self.slot_of, self.n_act)

    def advance(self, t0: int, n_steps: int, src_steps: np.ndarray, src_idx: np.ndarray):
        """Steps t0 .. t0 + n_steps - 1; source spikes as (step, global index) sorted by step then index.
        Returns the spikes of every population as (step, global index), sorted the same way."""
        out_t, out_i = self._outputs(len(src_idx), n_steps)
        n_out, done, q, row = _advance(t0, n_steps, src_steps, src_idx, out_t, out_i, 0, self.out_pop, *self._args())
        return self._finish(t0, n_steps, src_steps, src_idx, out_t, out_i, n_out, done, q, row)

    def advance_split(self, t0: int, n_steps: int, src_steps: np.ndarray, src_idx: np.ndarray):
        """``advance`` and then ``split_by_population``, in one compiled call when the buffers hold the
        spikes (a closed loop's package)."""
        out_t, out_i = self._outputs(len(src_idx), n_steps)
        t_out, i_out = buffer(out_t.shape[0]), buffer(out_t.shape[0])
        times, gidx, cuts, n_out, done, q, row = _advance_split(t0, n_steps, src_steps, src_idx, out_t, out_i, 0,
                                                                self.out_pop, t_out, i_out, *self._args())
        if row < 0:
            self._seen(n_out - q * self.src_out, n_steps)
            return times, gidx, cuts
        times, gidx = self._finish(t0, n_steps, src_steps, src_idx, out_t, out_i, n_out, done, q, row)
        t_out, i_out = buffer(len(gidx)), buffer(len(gidx))
        return split_by_population(times, gidx, self.net.pop_of, self.net.pop_off, t_out, i_out)

    def _outputs(self, n_src: int, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Buffers for a call's spikes (steps, global indices): its source spikes, and the spikes per step
        that this stream's calls have returned at most so far (an estimate; a call that fills them stops and is
        continued in larger ones, ``_finish``), plus 1,024 (``buffer``)."""
        cap = 1024 + n_src * self.src_out + int(self.per_step * n_steps * 1.25)
        return buffer(cap), buffer(cap)

    def returning(self, populations: np.ndarray):
        """Which populations' spikes a call returns (a mask; all, unless a part's: ``parts``)."""
        self.out_pop = np.asarray(populations, np.bool_)
        self.src_out = int(self.out_pop[self.net.kind == 0].all())  # 1 if the source spikes given come back

    def _seen(self, n_spikes: int, n_steps: int):
        self.per_step = max(self.per_step, n_spikes / max(n_steps, 1))

    def _finish(self, t0, n_steps, src_steps, src_idx, out_t, out_i, n_out, done, q, row):
        """Go on with a call that stopped with full buffers after ``done`` steps: steps t0 .. t0 + done - 1
        are in out[:n_out] but for the last one's ``row`` spikes, still in the ring row it wrote, and the
        first ``q`` source spikes are read. Each time, larger buffers (numpy's) take over."""
        end = t0 + n_steps
        read = 0  # the source spikes read in all
        while row >= 0:
            t = t0 + done - 1
            read += q
            n_out += row
            self._seen(n_out - read * self.src_out, t + 1 - (end - n_steps))
            grow = n_out + (len(src_idx) - q) * self.src_out + int(self.per_step * (end - t - 1) * 1.25) + 1024
            nt, ni = buffer(grow), buffer(grow)
            nt[:n_out - row], ni[:n_out - row] = out_t[:n_out - row], out_i[:n_out - row]
            nt[n_out - row:n_out] = t
            ni[n_out - row:n_out] = self._row(t)
            out_t, out_i = nt, ni
            if t + 1 == end:
                break
            t0, src_steps, src_idx = t + 1, src_steps[q:], src_idx[q:]
            n_out, done, q, row = _advance(t0, end - t0, src_steps, src_idx, out_t, out_i, n_out, self.out_pop,
                                           *self._args())
        else:
            read += q
        self._seen(n_out - read * self.src_out, n_steps)
        return out_t[:n_out], out_i[:n_out]

    def _row(self, t: int) -> np.ndarray:
        """Step t's spikes in the ring (one of its last max_delay + 1 steps), of the populations the output holds."""
        r = t % self.ring.shape[0]
        b = self.bounds[r]
        return np.concatenate([self.ring[r, b[p]:b[p + 1]] for p in np.flatnonzero(self.out_pop)]
                              + [np.zeros(0, np.int64)])

    def _args(self):
        n = self.net
        return (n.pop_off, n.pop_of, n.kind, n.const, n.T_refract, n.r_pad_off, n.r_pad_w, n.pad_post, n.pad_w,
                n.r_pre_pop, n.r_post_off, n.r_rec, n.r_delay,
                n.r_indptr_off, n.r_syn_off, n.r_shared, n.r_block, n.r_table_off, n.sums, n.indptr, n.syn_post,
                n.syn_w, self.tmp, self.touched, self.touch, self.ring, self.bounds, self.spk, self.spk_cut,
                self.marks, self.work, self.slot_flags, self.flagged, *self._state())

    @property
    def active(self) -> int:
        return int(self.n_act.sum())


def _activate(j, pop_of, pop_off, store, stamp, init, slot, slot_refract, slot_neuron, slot_of, n_act):
    """Give neuron j the next slot of its population, with its parked state (a free slot's inputs are 0)."""
    p = pop_of[j]
    s = pop_off[p] + n_act[p]
    n_act[p] += 1
    slot_of[j] = s
    if stamp[j] == stamp[stamp.shape[0] - 1]:
        for r in range(6):
            slot[r, s] = store[j, r]
        slot_refract[s] = np.int64(store[j, 6])
    else:  # not parked since the last reset
        for r in range(6):
            slot[r, s] = init[r, j]
        slot_refract[s] = 0
    slot_neuron[s] = j
    return s


def _reset(awake, bounds, work, pop_of, pop_off, store, stamp, init, slot, slot_refract, slot_neuron,
           slot_of, n_act):
    """Every neuron at its initial state (v_init, zero currents), the ``awake`` ones active; the work is the
    active slots', not the network's (a new epoch makes every parked state stale at once)."""
    for p in range(n_act.shape[0]):
        for s in range(pop_off[p], pop_off[p] + n_act[p]):  # their inputs are 0: the last update cleared them
            slot_of[slot_neuron[s]] = -1
        n_act[p] = 0
    stamp[stamp.shape[0] - 1] += 1
    bounds[:, :] = 0
    work[:] = 0
    for u in range(awake.shape[0]):
        _activate(awake[u], pop_of, pop_off, store, stamp, init, slot, slot_refract, slot_neuron, slot_of, n_act)


def _membrane(current, v, refract, R, v_rest, exp_tc, v_thresh, v_reset, T_refract):
    """(v, refractory timer, fired) after one step: the closed-form update outside the refractory
    period, threshold, reset (the reference's operations, as selects)."""
    alpha = current * R + v_rest
    vn = alpha - exp_tc * (alpha - v)
    free = refract <= 0
    v1 = vn if free else v
    rf1 = refract if free else refract - 1
    fired = v1 >= v_thresh
    return (v_reset if fired else v1), (T_refract if fired else rf1), fired


def _decayed(i, decay):
    """A current after its decay, flushed to exactly 0 below one S16.15 unit."""
    d = i * decay
    return d - d if abs(d) < FLUSH_THRESHOLD else d  # a zero of the state's dtype


def _update_tde(n, v, I0, I1, I2, m, to, w0a, w1a, w2a, rf, flags, c, T_refract):
    """One step of n TDE slots (sEMD latch, membrane, threshold, decay and flush). The arrays are the
    population's slots, sliced, and the loop runs from 0: an index that cannot be negative lets the
    compiler drop numba's wraparound test and vectorise."""
    init0, init1, init2, dec0, dec1, dec2 = c[0], c[1], c[2], c[3], c[4], c[5]
    R, v_rest, exp_tc, v_thresh, v_reset, i_offset, scaling = c[6], c[7], c[8], c[9], c[10], c[11], c[12]
    for s in range(n):
        w0 = w0a[s]
        w1 = w1a[s]
        w2 = w2a[s]
        o0 = I0[s]
        o1 = I1[s]
        o2 = I2[s]
        om = m[s]
        ot = to[s]
        ov = v[s]
        orf = rf[s]
        i0 = o0 + w0 * init0
        i1 = o1 + w1 * init1
        i2 = o2 + w2 * init2
        arm = (i1 >= LATCH_THRESHOLD) & (om == 0.0) & (ot == 0.0)
        ml = i0 if arm else om
        mn = ml - ml if i1 < LATCH_THRESHOLD else ml  # a zero of the state's dtype (0.0 would make float32 float64)
        drive = i1 * mn * scaling
        v2, rf2, fired = _membrane(drive - i2 + i_offset, ov, orf, R, v_rest, exp_tc, v_thresh, v_reset, T_refract)
        d0 = _decayed(i0, dec0)
        d1 = _decayed(i1, dec1)
        d2 = _decayed(i2, dec2)
        quiet = (w0 == 0.0) & (w1 == 0.0) & (w2 == 0.0)
        same = (v2 == ov) & (rf2 == orf) & (d0 == o0) & (d1 == o1) & (d2 == o2) & (mn == om) & (i1 == ot)
        v[s] = v2
        rf[s] = rf2
        I0[s] = d0
        I1[s] = d1
        I2[s] = d2
        m[s] = mn
        to[s] = i1
        w0a[s] = 0.0
        w1a[s] = 0.0
        w2a[s] = 0.0
        flags[s] = (1 if fired else 0) + (2 if quiet & same & (not fired) else 0)


def _update_lif(n, v, I0, I1, w0a, w1a, rf, flags, c, T_refract, conductance):
    """One step of n LIF slots (receptors: excitatory I0, inhibitory I1); sliced as in _update_tde. With
    ``conductance`` (CondLIF) the receptors' values are conductances, times the driving force at the slot's v
    (the reference's cond_step)."""
    init0, init1, dec0, dec1 = c[0], c[1], c[3], c[4]
    R, v_rest, exp_tc, v_thresh, v_reset, i_offset = c[6], c[7], c[8], c[9], c[10], c[11]
    e_rev_E, e_rev_I = c[17], c[18]
    for s in range(n):
        w0 = w0a[s]
        w1 = w1a[s]
        o0 = I0[s]
        o1 = I1[s]
        ov = v[s]
        orf = rf[s]
        i0 = o0 + w0 * init0
        i1 = o1 + w1 * init1
        if conductance:
            drive = i0 * (e_rev_E - ov) - (-i1 * (e_rev_I - ov))
        else:
            drive = i0 - i1
        v2, rf2, fired = _membrane(drive + i_offset, ov, orf, R, v_rest, exp_tc, v_thresh, v_reset, T_refract)
        d0 = _decayed(i0, dec0)
        d1 = _decayed(i1, dec1)
        quiet = (w0 == 0.0) & (w1 == 0.0)
        same = (v2 == ov) & (rf2 == orf) & (d0 == o0) & (d1 == o1)
        v[s] = v2
        rf[s] = rf2
        I0[s] = d0
        I1[s] = d1
        w0a[s] = 0.0
        w1a[s] = 0.0
        flags[s] = (1 if fired else 0) + (2 if quiet & same & (not fired) else 0)


def _update_izh(n, v, I0, I1, u, h, w0a, w1a, flags, c):
    """One step of n Izhikevich slots (receptors: excitatory I0, inhibitory I1; u and h in the slots of the
    TDE's m and trig_old): the midpoint step, threshold, reset, decay and flush; sliced as in _update_tde."""
    init0, init1, dec0, dec1 = c[0], c[1], c[3], c[4]
    v_thresh, v_reset, i_offset, a, b, d, dt = c[9], c[10], c[11], c[13], c[14], c[15], c[16]
    for s in range(n):
        w0 = w0a[s]
        w1 = w1a[s]
        o0 = I0[s]
        o1 = I1[s]
        ov = v[s]
        ou = u[s]
        oh = h[s]
        i0 = o0 + w0 * init0
        i1 = o1 + w1 * init1
        current = i0 - i1 + i_offset
        pre = 140.0 + current - ou
        alpha = pre + (5.0 + 0.04 * ov) * ov
        eta = ov + oh * alpha * 0.5
        beta = oh * (b * ov - ou) * a * 0.5
        vn = ov + oh * (pre - beta + (5.0 + 0.04 * eta) * eta)
        un = ou + a * oh * (-ou - beta + b * eta)
        fired = vn >= v_thresh
        v2 = v_reset if fired else vn
        u2 = un + d if fired else un
        h2 = dt * IZH_TQ_OFFSET if fired else dt
        d0 = _decayed(i0, dec0)
        d1 = _decayed(i1, dec1)
        quiet = (w0 == 0.0) & (w1 == 0.0)
        same = (v2 == ov) & (u2 == ou) & (h2 == oh) & (d0 == o0) & (d1 == o1)
        v[s] = v2
        u[s] = u2
        h[s] = h2
        I0[s] = d0
        I1[s] = d1
        w0a[s] = 0.0
        w1a[s] = 0.0
        flags[s] = (1 if fired else 0) + (2 if quiet & same & (not fired) else 0)


def _ascending(spk, a, b, lo, hi, marks):
    """Put spk[a:b], distinct neurons of lo .. hi - 1, in ascending order: few by insertion; many against the
    range's size by marking them and reading the marks back in index order, 8 at a time (``marks`` is all
    zero before and after); else by sorting."""
    m = b - a
    if m < 32:
        _insertion_sort(spk[a:b], m)
    elif m * 32 >= hi - lo:
        for u in range(a, b):
            marks[spk[u]] = 1
        words = marks.view(np.uint64)
        c = a
        for wd in range(lo >> 3, (hi + 7) >> 3):
            if words[wd] == 0:
                continue
            for j in range(wd << 3, (wd << 3) + 8):  # only this range's marks are set
                if marks[j] != 0:
                    spk[c] = j
                    c += 1
                    marks[j] = 0
    else:
        spk[a:b].sort()


def _insertion_sort(a, n):
    for i in range(1, n):
        x = a[i]
        j = i - 1
        while j >= 0 and a[j] > x:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = x


def _advance(t0, n_steps, src_steps, src_idx, out_t, out_i, n_out, out_pop, pop_off, pop_of, kind, const, T_refract,
             r_pad_off, r_pad_w, pad_post, pad_w, r_pre_pop, r_post_off, r_rec, r_delay, r_indptr_off, r_syn_off,
             r_shared, r_block, r_table_off, sums, indptr, syn_post, syn_w,
             tmp, touched, touch, ring, bounds, spk, spk_cut, marks, work, flags, flagged,
             store, stamp, init, slot, slot_refract, slot_neuron, slot_of, n_act):
    L = ring.shape[0]
    P = pop_off.shape[0] - 1
    n_routes = r_pre_pop.shape[0]
    words = flags.view(np.uint64)
    q_src = 0
    for k in range(n_steps):
        t = t0 + k
        # 1. deliver the spikes of step t - d of every route, in the reference's order
        for q in range(n_routes):
            d = r_delay[q]
            if t - d < 0:
                continue
            rs = (t - d) % L
            p = r_pre_pop[q]
            a = bounds[rs, p]
            b = bounds[rs, p + 1]
            if a == b:
                continue
            inp = slot[6 + r_rec[q]]
            post0 = r_post_off[q]
            io = r_indptr_off[q]
            so = r_syn_off[q]
            pre0 = pop_off[p]
            shared = r_shared[q]
            if r_table_off[q] >= 0:
                # identical rows: the table's row for this step's number of spiking rows, at once
                j0 = post0 + r_block[q, 0]
                nb = r_block[q, 1]
                hits = 0
                for u in range(a, b):
                    i = ring[rs, u] - pre0
                    hits += indptr[io + i + 1] > indptr[io + i]
                if hits == 0:
                    continue
                work[1] += hits * nb
                row = r_table_off[q] + hits * nb
                for e in range(nb):
                    x = slot_of[j0 + e]
                    if x < 0:
                        x = _activate(j0 + e, pop_of, pop_off, store, stamp, init, slot, slot_refract,
                                      slot_neuron, slot_of, n_act)
                    inp[np.uint64(x)] += sums[row + e]
                continue
            if r_block[q, 1] > 0:
                # an all-to-all block: each spike's row added over the posts' range at once (vectorised),
                # summed apart from the other routes and then added, as a shared receptor's routes are
                j0 = post0 + r_block[q, 0]
                nb = r_block[q, 1]
                hit = False
                for u in range(a, b):
                    i = ring[rs, u] - pre0
                    s0 = so + indptr[io + i]
                    if indptr[io + i + 1] == indptr[io + i]:
                        continue
                    hit = True
                    work[1] += nb
                    for e in range(nb):
                        tmp[j0 + e] += syn_w[s0 + e]
                if hit:
                    for j in range(j0, j0 + nb):
                        x = slot_of[j]
                        if x < 0:
                            x = _activate(j, pop_of, pop_off, store, stamp, init, slot, slot_refract,
                                          slot_neuron, slot_of, n_act)
                        inp[np.uint64(x)] += tmp[j]
                        tmp[j] = 0.0
                continue
            if r_pad_off[q] >= 0 and r_pad_w[q] == 1:  # rows padded to 1 (Network._pad_rows)
                for u in range(a, b):
                    i = ring[rs, u] - pre0
                    o = r_pad_off[q] + i
                    work[1] += indptr[io + i + 1] - indptr[io + i]
                    j0 = pad_post[o]
                    x0 = slot_of[j0]
                    if x0 < 0:
                        x0 = _activate(j0, pop_of, pop_off, store, stamp, init, slot, slot_refract, slot_neuron,
                                       slot_of, n_act)
                    inp[np.uint64(x0)] += pad_w[o]
                continue
            if r_pad_off[q] >= 0:  # rows padded to 4 (PAD_WIDTH): unrolled, without a branch on their length
                # (written out four times: the same lookup as an inlined helper made the whole call 4x slower)
                for u in range(a, b):
                    i = ring[rs, u] - pre0
                    o = r_pad_off[q] + 4 * i
                    work[1] += indptr[io + i + 1] - indptr[io + i]
                    j0 = pad_post[o]
                    j1 = pad_post[o + 1]
                    j2 = pad_post[o + 2]
                    j3 = pad_post[o + 3]
                    x0 = slot_of[j0]
                    if x0 < 0:
                        x0 = _activate(j0, pop_of, pop_off, store, stamp, init, slot, slot_refract, slot_neuron,
                                       slot_of, n_act)
                    x1 = slot_of[j1]
                    if x1 < 0:
                        x1 = _activate(j1, pop_of, pop_off, store, stamp, init, slot, slot_refract, slot_neuron,
                                       slot_of, n_act)
                    x2 = slot_of[j2]
                    if x2 < 0:
                        x2 = _activate(j2, pop_of, pop_off, store, stamp, init, slot, slot_refract, slot_neuron,
                                       slot_of, n_act)
                    x3 = slot_of[j3]
                    if x3 < 0:
                        x3 = _activate(j3, pop_of, pop_off, store, stamp, init, slot, slot_refract, slot_neuron,
                                       slot_of, n_act)
                    inp[np.uint64(x0)] += pad_w[o]  # in the row's order: a repeated post adds up as in CSR
                    inp[np.uint64(x1)] += pad_w[o + 1]
                    inp[np.uint64(x2)] += pad_w[o + 2]
                    inp[np.uint64(x3)] += pad_w[o + 3]
                continue
            n_touch = 0
            for u in range(a, b):
                i = ring[rs, u] - pre0
                s0 = so + indptr[io + i]
                s1 = so + indptr[io + i + 1]
                work[1] += s1 - s0
                if shared:
                    for s in range(s0, s1):
                        j = post0 + syn_post[s]
                        if not touched[j]:
                            touched[j] = True
                            touch[n_touch] = j
                            n_touch += 1
                        tmp[j] += syn_w[s]
                else:
                    for s in range(s0, s1):
                        j = post0 + syn_post[s]
                        x = slot_of[j]
                        if x < 0:
                            x = _activate(j, pop_of, pop_off, store, stamp, init, slot, slot_refract,
                                          slot_neuron, slot_of, n_act)
                        inp[np.uint64(x)] += syn_w[s]
            if shared:  # this route summed apart, then added, as the reference adds route by route
                for u in range(n_touch):
                    j = touch[u]
                    x = slot_of[j]
                    if x < 0:
                        x = _activate(j, pop_of, pop_off, store, stamp, init, slot, slot_refract, slot_neuron,
                                      slot_of, n_act)
                    inp[np.uint64(x)] += tmp[j]
                    tmp[j] = 0.0
                    touched[j] = False
        # 2. update each population's active slots; collect spikes; park neurons at a fixed point
        n_spk = 0
        for p in range(P):
            spk_cut[p] = n_spk
            if kind[p] == 0 or n_act[p] == 0:
                continue
            lo = pop_off[p]
            hi = lo + n_act[p]
            work[0] += hi - lo
            if kind[p] == IZH:
                _update_izh(hi - lo, slot[0, lo:hi], slot[1, lo:hi], slot[2, lo:hi], slot[4, lo:hi],
                            slot[5, lo:hi], slot[6, lo:hi], slot[7, lo:hi], flags[lo:hi], const[:, p])
            elif kind[p] == TDE:
                _update_tde(hi - lo, slot[0, lo:hi], slot[1, lo:hi], slot[2, lo:hi], slot[3, lo:hi],
                            slot[4, lo:hi], slot[5, lo:hi], slot[6, lo:hi], slot[7, lo:hi], slot[8, lo:hi],
                            slot_refract[lo:hi], flags[lo:hi], const[:, p], T_refract[p])
            elif kind[p] == LIF or kind[p] == COND:
                _update_lif(hi - lo, slot[0, lo:hi], slot[1, lo:hi], slot[2, lo:hi], slot[6, lo:hi],
                            slot[7, lo:hi], slot_refract[lo:hi], flags[lo:hi], const[:, p], T_refract[p],
                            kind[p] == COND)
            # the flagged slots, found 8 flags at a time (few are flagged: the spikes and the parked)
            n_fl = 0
            for wd in range(lo >> 3, (hi + 7) >> 3):
                if words[wd] == 0:
                    continue
                for s in range(max(wd << 3, lo), min((wd << 3) + 8, hi)):  # bytes outside lo..hi are stale
                    if flags[s] != 0:
                        flagged[n_fl] = s
                        n_fl += 1
            # descending, so the last slot, moved into a parked one's place, is never still to be seen
            sp0 = n_spk
            for u in range(n_fl - 1, -1, -1):
                s = flagged[u]
                if flags[s] & 1:
                    spk[n_spk] = slot_neuron[s]
                    n_spk += 1
                    continue
                j = slot_neuron[s]  # at a fixed point: park it, move the last slot here
                for r in range(6):
                    store[j, r] = slot[r, s]
                store[j, 6] = slot_refract[s]
                stamp[j] = stamp[stamp.shape[0] - 1]
                slot_of[j] = -1
                hi -= 1
                if s < hi:
                    for r in range(6):
                        slot[r, s] = slot[r, hi]
                    slot_refract[s] = slot_refract[hi]
                    flags[s] = flags[hi]
                    slot_neuron[s] = slot_neuron[hi]
                    slot_of[slot_neuron[s]] = s
            # this population's spikes ascending (populations come in index order, so the step's are too)
            _ascending(spk, sp0, n_spk, lo, pop_off[p + 1], marks)
            n_act[p] = hi - lo
        # 3. this step's spikes (ascending) merged with the sources', into the ring: population by population
        # (a source's are its events; a neuron population's its spikes, merged with any the caller gave it)
        spk_cut[P] = n_spk
        q_end = q_src
        while q_end < src_steps.shape[0] and src_steps[q_end] == t:
            q_end += 1
        rs = t % L
        a = q_src
        c = 0
        c_out = 0
        for p in range(P):
            bounds[rs, p] = c
            e = pop_off[p + 1]
            b = spk_cut[p]
            b1 = spk_cut[p + 1]
            while a < q_end and src_idx[a] < e:
                while b < b1 and spk[b] < src_idx[a]:
                    ring[rs, c] = spk[b]
                    b += 1
                    c += 1
                ring[rs, c] = src_idx[a]
                a += 1
                c += 1
            for u in range(b, b1):
                ring[rs, c] = spk[u]
                c += 1
            if out_pop[p]:
                c_out += c - bounds[rs, p]
        bounds[rs, P] = c
        q_src = q_end
        if n_out + c_out > out_t.shape[0]:  # full: the caller grows the buffers and copies this step's row
            return n_out, k + 1, q_src, c_out
        if c_out == c:
            out_t[n_out:n_out + c] = t
            out_i[n_out:n_out + c] = ring[rs, :c]
            n_out += c
            continue
        for p in range(P):  # only the populations the output holds
            if out_pop[p]:
                a = bounds[rs, p]
                b = bounds[rs, p + 1]
                out_t[n_out:n_out + b - a] = t
                out_i[n_out:n_out + b - a] = ring[rs, a:b]
                n_out += b - a
    return n_out, n_steps, q_src, -1


def _advance_split(t0, n_steps, src_steps, src_idx, out_t, out_i, n_out, out_pop, t_out, i_out, pop_off, pop_of,
                   *rest):
    n_out, done, q, row = _advance(t0, n_steps, src_steps, src_idx, out_t, out_i, n_out, out_pop, pop_off, pop_of,
                                   *rest)
    if row >= 0:  # the buffers were full: the caller goes on (Stream.advance_split)
        return t_out[:0], i_out[:0], np.zeros(0, np.int64), n_out, done, q, row
    t, i, cuts = split_by_population(out_t[:n_out], out_i[:n_out], pop_of, pop_off, t_out, i_out)
    return t, i, cuts, n_out, done, q, row


def select_populations(times, gidx, pop_of, wanted, t_out, i_out):
    """The spikes (step, global index) of the populations ``wanted`` (a mask), in their order, written into
    ``t_out`` and ``i_out`` (at least as long as ``gidx``)."""
    n = 0
    for k in range(gidx.shape[0]):
        if wanted[pop_of[gidx[k]]]:
            t_out[n] = times[k]
            i_out[n] = gidx[k]
            n += 1
    return t_out[:n], i_out[:n]


def split_by_population(times, gidx, pop_of, pop_off, t_out, i_out):
    """Spikes (step, global index), sorted by step then index, split by population: the steps
    and local indices grouped by population (each group still sorted), and the cuts between
    the groups (a counting sort; ``pop_of``: each global index's population, ``pop_off``: the
    populations' first global indices). Written into ``t_out`` and ``i_out`` (at least as long as
    ``gidx``), whose first len(gidx) entries are returned."""
    n_pop = pop_off.shape[0] - 1
    cuts = np.zeros(n_pop + 1, np.int64)
    for k in range(gidx.shape[0]):
        cuts[pop_of[gidx[k]] + 1] += 1
    for p in range(n_pop):
        cuts[p + 1] += cuts[p]
    pos = cuts[:-1].copy()
    for k in range(gidx.shape[0]):
        p = pop_of[gidx[k]]
        t_out[pos[p]] = times[k]
        i_out[pos[p]] = gidx[k] - pop_off[p]
        pos[p] += 1
    return t_out[:gidx.shape[0]], i_out[:gidx.shape[0]], cuts


if njit is not None:
    split_by_population = njit(cache=True, nogil=True)(split_by_population)
    select_populations = njit(cache=True, nogil=True)(select_populations)
    _insertion_sort = njit(cache=True, nogil=True)(_insertion_sort)
    _ascending = njit(cache=True, nogil=True, inline="always")(_ascending)
    # inlined: a call would pass (and reference-count) every array on each activation and update
    _activate = njit(cache=True, nogil=True, inline="always")(_activate)
    _reset = njit(cache=True, nogil=True)(_reset)
    _membrane = njit(cache=True, nogil=True, inline="always")(_membrane)
    _decayed = njit(cache=True, nogil=True, inline="always")(_decayed)
    _update_tde = njit(cache=True, nogil=True, inline="always")(_update_tde)
    _update_lif = njit(cache=True, nogil=True, inline="always")(_update_lif)
    _update_izh = njit(cache=True, nogil=True, inline="always")(_update_izh)
    _advance = njit(cache=True, nogil=True)(_advance)
    _advance_split = njit(cache=True, nogil=True)(_advance_split)
