"""The interface every backend's compiled network offers, and its results.

Events follow tonic's event-camera convention: a structured numpy array with
fields ``x``, ``y``, ``t`` (microseconds) and ``p`` (polarity, 1 = ON).
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .errors import GraphError, InputError, Location
from .graph import Graph, Population

EVENT_DTYPE = np.dtype([("x", "<i2"), ("y", "<i2"), ("t", "<i8"), ("p", "<i1")])


def make_events(x, y, t, p) -> np.ndarray:
    """A tonic-style structured event array, sorted by time."""
    ev = np.zeros(len(t), dtype=EVENT_DTYPE)
    ev["x"], ev["y"], ev["t"], ev["p"] = x, y, t, p
    return ev[np.argsort(ev["t"], kind="stable")]


def check_events(events, where: str = "events") -> np.ndarray:
    """Refuse anything that is not a tonic-style event array, saying why."""
    if not isinstance(events, np.ndarray) or events.dtype.names is None:
        raise InputError(f"{where}: expected a structured numpy array with fields x, y, t, p, got "
                         f"{type(events).__name__}", fix="build one with snn_graph.make_events(x, y, t, p)")
    missing = [f for f in ("x", "y", "t", "p") if f not in events.dtype.names]
    if missing:
        raise InputError(f"{where}: event array lacks field(s) {', '.join(missing)} "
                         f"(has {', '.join(events.dtype.names)})", fix="events need x, y, t (µs) and p")
    if events.ndim != 1:
        raise InputError(f"{where}: event array must be 1-D, got shape {events.shape}", fix="flatten it")
    odd = [f for f in ("x", "y", "t", "p") if events.dtype[f].shape != () or events.dtype[f].kind not in "iubf"
           or events.dtype[f].kind == "f" and len(events) and not np.isfinite(events[f]).all()]
    if odd:
        raise InputError(f"{where}: field(s) {', '.join(odd)} must each hold one finite number per event (got "
                         f"{', '.join(str(events.dtype[f]) for f in odd)})",
                         fix="store x, y, t (µs) and p as integer columns: snn_graph.make_events(x, y, t, p)")
    if len(events) and (events["t"] < 0).any():
        raise InputError(f"{where}: negative timestamps", fix="shift times so the first event is at t >= 0")
    return events


def load_events(path) -> np.ndarray:
    """Read a ``.npy`` event file: a structured array, or an (N, 4) x, y, t, p table."""
    path = Path(path)
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise InputError(f"cannot read event file: {e}", Location(str(path)),
                         "give a .npy file holding a structured array (x, y, t, p) or an (N, 4) table") from None
    if a.dtype.names is None:
        if a.ndim == 2 and a.shape[1] == 4 and np.issubdtype(a.dtype, np.number):
            return make_events(a[:, 0], a[:, 1], a[:, 2], a[:, 3])
        raise InputError(f"event file holds an array of shape {a.shape} and dtype {a.dtype}",
                         Location(str(path)), "store a structured array (x, y, t, p) or an (N, 4) table")
    return check_events(a, str(path))


def source_spikes(events: np.ndarray, pop: Population, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Events -> (step, neuron) spikes of a SpikeSource: step = floor(t / dt),
    neuron = y * width + x (plus height * width for ON events of a ``channels``
    source), at most one spike per neuron per step, sorted by step then neuron."""
    pol = pop.model.polarity
    h, w = (1, pop.shape[0]) if len(pop.shape) == 1 else pop.shape[-2:]
    dt_us = dt * 1000.0
    whole = dt_us == int(dt_us)  # exact integer arithmetic for whole-µs steps
    if _spike_keys is not None and isinstance(events, np.ndarray) and events.ndim == 1 \
            and _integer_fields(events.dtype):
        # one compiled pass; it stops at the first event that is not fine (outside the population, or
        # before t = 0), and the plain path below then says what is wrong with it
        steps, idx, bad = _spike_keys(events["x"], events["y"], events["t"], events["p"], _POLARITY_CODE[pol], w, h,
                                      whole, int(dt_us) if whole else 1, dt_us, pop.size,
                                      np.empty(len(events), np.int64), np.empty(len(events), np.int64))
        if bad < 0:
            return steps, idx
    events = check_events(events, f"input of {pop.name!r}")
    x, y, t, p = (events[f] for f in ("x", "y", "t", "p"))
    # the plain path: any field types, and the error that names the first event outside the population
    if pol in ("positive", "negative"):  # filter the fields, not the records (cheaper per package)
        keep = p > 0 if pol == "positive" else p <= 0
        x, y, t, p = x[keep], y[keep], t[keep], p[keep]
    x = x.astype(np.int64)
    y = y.astype(np.int64)
    bad = (x.view(np.uint64) >= w) | (y.view(np.uint64) >= h)  # a negative coordinate is huge unsigned
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(
            f"event {k} at (x={x[k]}, y={y[k]}) lies outside population {pop.name!r} of {w}x{h} "
            f"({int(bad.sum())} such events)",
            fix=f"crop or rescale the events to x < {w}, y < {h}: a region of interest (snn-compile --roi X0,Y0,W,H; "
                "events.files.fit_to_input; docs/event_files.md)",
        )
    if whole:
        steps = t.astype(np.int64) // int(dt_us)
    else:
        steps = np.floor(t / dt_us).astype(np.int64)
    idx = y * w + x
    if pol == "channels":  # channel 0 OFF, channel 1 ON
        idx = idx + (p > 0).astype(np.int64) * (h * w)
    key = np.sort(steps * pop.size + idx)  # sorted unique (step, neuron): a sort beats np.unique on packages
    if len(key) > 1:
        key = key[np.concatenate(([True], key[1:] != key[:-1]))]
    return key // pop.size, key % pop.size


_POLARITY_CODE = {"both": 0, "positive": 1, "negative": 2, "channels": 3}


@functools.lru_cache(maxsize=64)
def _integer_fields(dtype: np.dtype) -> bool:
    """Whether an event dtype has scalar integer fields x, y, t, p (what the compiled pass reads; the
    answer depends on the dtype only, so a closed loop asks once, not per package)."""
    names = dtype.names or ()
    return all(f in names and dtype[f].shape == () and dtype[f].kind in "iu" for f in ("x", "y", "t", "p"))


def _spike_keys_py(x, y, t, p, pol, w, h, whole, dt_int, dt_us, size, steps, neurons):
    """(steps, neurons) of integer-typed events, sorted by step then neuron, each pair once, in one pass.
    ``bad`` >= 0 when event ``bad`` has a negative time or (kept by the polarity) lies outside the
    population.

    Events in time order (a camera's, a file's, make_events') are deduplicated as they come, each neuron
    stamped with the last step it was seen in, and each step's few distinct neurons put in order on their
    own: no sort of the whole stream. Input out of time order falls back to the sorted unique keys
    ``step * size + neuron`` of every event (a radix sort). ``steps`` and ``neurons`` hold len(t) each:
    numpy's memory, which comes in huge pages (numba's does not, and first touching it costs more than
    the pass itself on a stream of millions of events)."""
    seen = np.full(size, -1, np.int64)  # per neuron, the last step it spiked in (while in time order)
    n = 0
    in_order = True
    last = np.int64(0)
    step = np.int64(0)
    t_lo = np.int64(0)  # the times of the last step computed, t_lo <= t < t_hi (whole-µs steps)
    t_hi = np.int64(-1)
    both = (pol == 0) | (pol == 3)
    on_offset = h * w if pol == 3 else 0
    for k in range(len(t)):  # branch-free where the input decides (polarity, repeats): a sensor's are random
        tk = t[k]
        on = p[k] > 0
        keep = both | ((pol == 1) == on)
        xk, yk = np.int64(x[k]), np.int64(y[k])
        if (tk < 0) | (keep & ((xk < 0) | (xk >= w) | (yk < 0) | (yk >= h))):
            return steps[:0], neurons[:0], k
        if not whole:
            step = np.int64(np.floor(tk / dt_us))
        elif tk < t_lo or tk >= t_hi:  # a new step: one division per step, not per event
            step = np.int64(tk) // dt_int
            t_lo = step * dt_int
            t_hi = t_lo + dt_int
        if step < last:  # out of time order (rare): every event's key, sorted below
            in_order = False
            break
        idx = (yk * w + xk + on_offset * on) * keep  # an event the polarity leaves out may lie off the population
        old = seen[idx]
        fresh = keep & (old != step)
        seen[idx] = max(old, step * keep - (not keep))  # step if kept (a step is never below -1)
        last = max(last, step * keep)
        steps[n] = step
        neurons[n] = idx
        n += fresh
    if not in_order:  # every kept event's key, then the sorted unique keys step * size + neuron
        n = 0
        for k in range(len(t)):
            on = p[k] > 0
            if both | ((pol == 1) == on):
                if t[k] < 0 or x[k] < 0 or x[k] >= w or y[k] < 0 or y[k] >= h:
                    return steps[:0], neurons[:0], k
                steps[n] = np.int64(t[k]) // dt_int if whole else np.int64(np.floor(t[k] / dt_us))
                neurons[n] = np.int64(y[k]) * w + np.int64(x[k]) + on_offset * on
                n += 1
            elif t[k] < 0:
                return steps[:0], neurons[:0], k
        key = sorted_unique(steps[:n] * size + neurons[:n])
        n = key.shape[0]
        for k in range(n):
            steps[k] = key[k] // size
            neurons[k] = key[k] - steps[k] * size
    else:  # each step's neurons are distinct and in arrival order: put them in ascending order
        mark = np.zeros(-(-size // 8) * 8, np.uint8)
        words = mark.view(np.uint64)
        ordered = np.empty(mark.shape[0] + 8, np.int64)
        a = 0
        while a < n:
            b = a + 1
            while b < n and steps[b] == steps[a]:
                b += 1
            if (b - a) * 512 > size:  # many: mark them and read the marks back in order, 8 at a time
                for k in range(a, b):
                    mark[neurons[k]] = 1
                k = 0
                for wd in range(words.shape[0]):
                    if words[wd] != 0:
                        for i in range(wd * 8, wd * 8 + 8):  # branch-free: a dense step's marks are random
                            ordered[k] = i
                            k += np.int64(mark[i])  # (a uint8 sum would wrap in plain Python)
                        words[wd] = 0
                neurons[a:b] = ordered[:b - a]
            elif b - a > 1:
                neurons[a:b].sort()
            a = b
    return steps[:n], neurons[:n], -1


try:
    from numba import njit

    from .radix import sorted_unique

    _spike_keys = njit(cache=True, nogil=True)(_spike_keys_py)
except ImportError:  # the numpy path serves every input
    _spike_keys = None


@dataclass
class Recording:
    """Spikes per population as (integer step, neuron index), sorted by step
    then index; optional membrane traces (steps x neurons) and synaptic traces (steps x 2 x neurons:
    the excitatory and the inhibitory receptor's state, current in nA or conductance in µS), each
    after every step's update."""

    dt: float
    start_step: int
    n_steps: int
    spikes: dict[str, tuple[np.ndarray, np.ndarray]]
    v: dict[str, np.ndarray] = field(default_factory=dict)
    syn: dict[str, np.ndarray] = field(default_factory=dict)

    def times(self, pop: str) -> np.ndarray:
        return self.spikes[pop][0]

    def indices(self, pop: str) -> np.ndarray:
        return self.spikes[pop][1]

    def counts(self) -> dict[str, int]:
        return {k: int(len(t)) for k, (t, _) in self.spikes.items()}

    def per_neuron(self, pop: str, size: int) -> np.ndarray:
        return np.bincount(self.spikes[pop][1], minlength=size)

    def window(self, start_step: int, stop_step: int) -> "Recording":
        out = {}
        for k, (t, i) in self.spikes.items():
            keep = (t >= start_step) & (t < stop_step)
            out[k] = (t[keep], i[keep])
        return Recording(self.dt, start_step, stop_step - start_step, out)

    @staticmethod
    def empty(dt: float, start_step: int, populations) -> "Recording":
        """No steps: every population of ``populations`` without spikes (a package of zero steps)."""
        return Recording(dt, start_step, 0, {n: (np.zeros(0, np.int64), np.zeros(0, np.int64)) for n in populations})

    @staticmethod
    def concatenate(parts: list["Recording"]) -> "Recording":
        first = parts[0]
        spikes = {k: (np.concatenate([p.spikes[k][0] for p in parts]),
                      np.concatenate([p.spikes[k][1] for p in parts])) for k in first.spikes}
        v = {k: np.concatenate([p.v[k] for p in parts]) for k in first.v}
        syn = {k: np.concatenate([p.syn[k] for p in parts]) for k in first.syn}
        return Recording(first.dt, first.start_step, sum(p.n_steps for p in parts), spikes, v, syn)

    def to_npz(self, path) -> None:
        arrays = {"dt": np.float64(self.dt), "start_step": np.int64(self.start_step),
                  "n_steps": np.int64(self.n_steps)}
        for k, (t, i) in self.spikes.items():
            arrays[f"{k}.times"] = t
            arrays[f"{k}.indices"] = i
        for k, v in self.v.items():
            arrays[f"{k}.v"] = v
        for k, g in self.syn.items():
            arrays[f"{k}.syn"] = g
        path = str(path) if str(path).endswith(".npz") else f"{path}.npz"  # numpy's own rule
        with atomic_path(path) as tmp:
            np.savez_compressed(tmp, **arrays)

    @staticmethod
    def from_npz(path) -> "Recording":
        with np.load(path) as z:
            names = sorted({k.rsplit(".", 1)[0] for k in z.files if k.endswith(".times")})
            spikes = {n: (z[f"{n}.times"], z[f"{n}.indices"]) for n in names}
            v = {k[:-2]: z[k] for k in z.files if k.endswith(".v")}
            syn = {k[:-4]: z[k] for k in z.files if k.endswith(".syn")}
            return Recording(float(z["dt"]), int(z["start_step"]), int(z["n_steps"]), spikes, v, syn)

    def same_spikes(self, other: "Recording") -> bool:
        return self.spikes.keys() == other.spikes.keys() and all(
            np.array_equal(self.spikes[k][0], other.spikes[k][0])
            and np.array_equal(self.spikes[k][1], other.spikes[k][1]) for k in self.spikes)


def check_record_v(graph: Graph, names) -> tuple:
    """The populations whose membrane a program records: neuron populations of ``graph``, else a GraphError."""
    names = tuple(names)
    neurons = [n for n, p in graph.populations.items() if not p.is_source]
    for name in names:
        if name not in neurons:
            raise GraphError(f"cannot record v of {name!r}: not a neuron population of {graph.name!r}",
                             fix=f"neuron populations: {', '.join(neurons)}")
    return names


#: the models whose synaptic state a program records: an excitatory and an inhibitory exponential receptor
SYN_RECORDED = ("LIF", "CondLIF")


def check_record_syn(graph: Graph, names) -> tuple:
    """The populations whose synaptic state a program records (``record_syn``): populations of ``graph`` with a
    model of :data:`SYN_RECORDED`, else a GraphError."""
    names = tuple(names)
    offered = [n for n, p in graph.populations.items() if not p.is_source and p.model.kind in SYN_RECORDED]
    for name in names:
        if name not in offered:
            pop = graph.populations.get(name)
            what = "not a population" if pop is None else f"a {pop.model.kind}"
            raise GraphError(f"cannot record the synapses of {name!r}: {what} (recorded: the {' and '.join(SYN_RECORDED)} "
                             "models' excitatory and inhibitory state)",
                             fix=f"populations that can: {', '.join(offered) or 'none in this graph'}")
    return names


def _crop(events, end_us: float):
    """Events before ``end_us``, for one array, a mapping of arrays, or a list of either."""
    if isinstance(events, (list, tuple)):
        return [_crop(e, end_us) for e in events]
    if isinstance(events, dict):
        return {k: _crop(e, end_us) for k, e in events.items()}
    if isinstance(events, np.ndarray) and events.dtype.names and "t" in events.dtype.names and len(events) \
            and events["t"].max() >= end_us:  # (a max allocates nothing: millions of events cost one pass)
        late = events["t"] >= end_us
        if late.any():
            import warnings

            warnings.warn(f"{int(late.sum())} events at or after {end_us / 1000:g} ms are outside the run and "
                          f"were left out", stacklevel=3)
            return events[~late]
    return events


class Program(ABC):
    """A network compiled for one target.

    ``run(events, duration_ms)`` simulates from a fresh state; ``step(events,
    duration_ms)`` advances by one package and keeps the state (the closed
    loop calls it every event package); ``reset()`` returns to t = 0.
    ``events`` is one event array when the graph has a single SpikeSource,
    else a mapping ``{source population: events}``; a list of B of those
    drives B independent streams (``batch = B``) and returns a list of B
    recordings. Event times are absolute (µs since reset).
    """

    target: str = ""
    batch: int = 1

    def __init__(self, graph: Graph):
        self.graph = graph
        self.dt = graph.dt
        self.t = 0  # next step to simulate
        self._sources = graph.sources()  # looked up once: step() is called per package in a closed loop

    @abstractmethod
    def reset(self) -> None: ...

    @abstractmethod
    def _advance(self, spikes: list[dict[str, tuple[np.ndarray, np.ndarray]]], n_steps: int) -> list[Recording]:
        """Simulate steps self.t .. self.t + n_steps - 1 with these source spikes, one dict per stream."""

    def run(self, events, duration_ms: float):
        """Simulate ``duration_ms`` from a fresh state; events at or after the end are left out (with a warning)."""
        self.reset()
        return self._run(_crop(events, duration_ms * 1000.0), duration_ms)

    def _run(self, events, duration_ms: float):
        """``run`` from the fresh state, of events already cropped to it: one step of the whole run (a target
        may run it another way)."""
        return self.step(events, duration_ms)

    def step(self, events, duration_ms: float | None = None):
        batched = isinstance(events, (list, tuple))
        streams = list(events) if batched else [events]
        if len(streams) != self.batch:
            raise InputError(
                f"this program runs {self.batch} stream(s) but got {len(streams)} input(s)",
                fix=f"pass a list of {self.batch} event arrays" if self.batch > 1 else "pass one event array",
            )
        spikes = self._map(self._source_spikes, streams)
        if duration_ms is None:
            last = max((int(s[0].max()) for sp in spikes for s in sp.values() if len(s[0])), default=self.t - 1)
            n_steps = max(last + 1 - self.t, 0)
        else:
            n = duration_ms / self.dt
            n_steps = int(round(n))
            if n_steps < 0 or abs(n - n_steps) > 1e-9:
                raise InputError(f"duration {duration_ms} ms is not a whole number of steps of {self.dt:g} ms",
                                 fix=f"use a multiple of {self.dt:g}")
        end = self.t + n_steps
        for sp in spikes:
            for name, (steps, _) in sp.items():
                if len(steps) and (steps[0] < self.t or steps[-1] >= end):  # sorted by step
                    bad = steps[(steps < self.t) | (steps >= end)][0]
                    raise InputError(
                        f"input of {name!r} has an event in step {bad}, outside the package's steps "
                        f"{self.t}..{end - 1} (t = {self.t * self.dt:g} to {end * self.dt:g} ms)",
                        fix="pass each package's events with a duration that covers them, in time order",
                    )
        recs = self._advance(spikes, n_steps)
        self.t = end
        return recs if batched else recs[0]

    def _map(self, fn, items) -> list:
        """``[fn(x) for x in items]``, one item per stream; a target with threads runs them on those."""
        return [fn(x) for x in items]

    def _source_spikes(self, events) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        sources = self._sources
        if events is None:
            events = {}
        if isinstance(events, np.ndarray):
            if len(sources) != 1:
                raise InputError(f"the network has {len(sources)} SpikeSource populations; pass a mapping "
                                 f"{{name: events}}", fix=f"sources: {', '.join(p.name for p in sources)}")
            return {sources[0].name: source_spikes(events, sources[0], self.dt)}
        if not isinstance(events, dict):
            check_events(events)  # says what an event array must be
        for k in events:
            if not any(k == p.name for p in sources):
                raise InputError(f"events given for {k!r}, which is not a SpikeSource population",
                                 fix=f"sources: {', '.join(sorted(p.name for p in sources))}")
        empty = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        return {p.name: source_spikes(events[p.name], p, self.dt) if p.name in events else empty
                for p in sources}
