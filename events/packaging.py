"""Event packaging: how the event stream is cut into packages for the network.

- ``CTI`` (constant time interval): a package every ``dt_ms``.
- ``ConstantCount``: a package every ``n_evt`` events.
- ``AECP`` (adaptive event-count packaging, the paper's): a package closes
  when it holds ``n_evt`` events or has lasted ``dt_max_ms``, whichever comes
  first; the paper uses N_evt = 500, dT_max = 16.7 ms, positive events only.

``positive_only`` drops OFF events before counting. ``package(events,
packer)`` is the batch form; ``StreamPackager`` the streaming one (feed event
chunks as they arrive, receive closed packages), which gives the same
packages as the batch form for any chunking of the same stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snn_graph.program import EVENT_DTYPE


@dataclass(frozen=True)
class CTI:
    """Constant time interval: packages ``[k dt, (k + 1) dt)`` (ms)."""

    dt_ms: float = 20.0
    positive_only: bool = False

    def __post_init__(self):
        if self.dt_ms <= 0:
            raise ValueError(f"CTI dt_ms must be > 0, got {self.dt_ms}")

    @property
    def n_evt(self):
        return None

    @property
    def dt_max_ms(self):
        return self.dt_ms


@dataclass(frozen=True)
class ConstantCount:
    """Constant number of events per package."""

    n_evt: int = 500
    positive_only: bool = False

    def __post_init__(self):
        if self.n_evt < 1:
            raise ValueError(f"n_evt must be >= 1, got {self.n_evt}")

    @property
    def dt_max_ms(self):
        return None


@dataclass(frozen=True)
class AECP:
    """Adaptive event-count packaging: ``n_evt`` events or ``dt_max_ms``, whichever first."""

    n_evt: int = 500
    dt_max_ms: float = 16.7
    positive_only: bool = True

    def __post_init__(self):
        if self.n_evt < 1 or self.dt_max_ms <= 0:
            raise ValueError(f"AECP needs n_evt >= 1 and dt_max_ms > 0, got {self.n_evt}, {self.dt_max_ms}")


@dataclass
class Package:
    """Events of one package and its window ``[t_start_us, t_end_us)``; the
    package is delivered at ``t_end_us`` (when it closes)."""

    events: np.ndarray
    t_start_us: int
    t_end_us: int

    @property
    def duration_ms(self) -> float:
        return (self.t_end_us - self.t_start_us) / 1000.0

    def __len__(self):
        return len(self.events)


class StreamPackager:
    """Streaming packager: ``feed(events, now_us)`` returns the packages that
    closed by ``now_us`` (the stream is complete up to then).

    Windows: CTI on the fixed grid ``k dt`` from ``t0_us``; the others start at
    the end of the previous package. A count-closed package ends just after
    its last event (``t_last + 1`` us) and the next one starts at ``t_last``
    (events of that microsecond may fall on either side); a time-closed one
    ends at ``start + dt_max``.
    """

    def __init__(self, packer, t0_us: int = 0):
        self.packer = packer
        self.start = int(t0_us)
        # the waiting events are _store[_lo:_hi]: appended in place, amortised; a full store is replaced,
        # never overwritten, so the packages handed out (views into it) keep their events
        self._store = np.zeros(0, EVENT_DTYPE)
        self._lo = self._hi = 0
        self.dt_us = None if packer.dt_max_ms is None else int(round(packer.dt_max_ms * 1000))
        self.late = 0  # events that came after their window had closed, stepped at the open one's start
        self.late_us = 0  # the most any of them came after the start it was stamped with

    @property
    def buf(self) -> np.ndarray:
        """The events waiting for their package (a view)."""
        return self._store[self._lo:self._hi]

    def _append(self, events: np.ndarray) -> None:
        """Append ``events`` (their ON events with ``positive_only``) to the waiting ones."""
        if self._hi + len(events) > len(self._store):
            n = self._hi - self._lo
            store = np.empty(max(2 * (n + len(events)), 4096), EVENT_DTYPE)
            store[:n] = self._store[self._lo:self._hi]
            self._store, self._lo, self._hi = store, 0, n
        dest = self._store[self._hi:]
        if not self.packer.positive_only:
            dest[:len(events)] = events
            self._hi += len(events)
        elif _copy_on is not None and events.dtype == EVENT_DTYPE:
            self._hi += _copy_on(events, dest)
        else:
            keep = events["p"] == 1
            m = int(np.count_nonzero(keep))
            np.compress(keep, events, out=dest[:m])
            self._hi += m

    def feed(self, events: np.ndarray, now_us: int | None = None) -> list[Package]:
        """The packages closed once ``events`` are in and the stream is complete up to ``now_us`` (None:
        its newest event). An event older than the open package's start came after ``now_us`` had closed
        its window (a live stream whose latency outran a quiet spell): it is stamped with the start, so it
        is stepped in the open package and no package's window runs backwards, and counted in ``late``
        (``late_us``: the most an event was late by, so a caller can hold its clock back as far)."""
        if len(events):
            hi = self._hi
            self._append(events)
            new = self._store["t"][hi:self._hi]
            if len(new) and new[0] < self.start:  # a stream is in time order: only its first events can be late
                k = int(np.searchsorted(new, self.start, side="left"))
                self.late_us = max(self.late_us, self.start - int(new[0]))
                new[:k] = self.start
                self.late += k
        store = self._store
        now = int(now_us) if now_us is not None else (int(store["t"][self._hi - 1]) if self._hi > self._lo
                                                       else self.start)
        out = []
        n_evt = self.packer.n_evt
        while True:
            end = self.start + self.dt_us if self.dt_us is not None else None
            lo = self._lo
            if n_evt is not None and self._hi - lo >= n_evt:
                t_n = int(store["t"][lo + n_evt - 1])
                if end is None or t_n < end:  # the count is reached inside the window
                    # exactly n_evt events; others sharing the last one's microsecond
                    # open the next package, which therefore starts at t_n
                    out.append(Package(store[lo:lo + n_evt], self.start, t_n + 1))
                    self._lo, self.start = lo + n_evt, t_n
                    continue
            if end is not None and end <= now:
                cut = lo + int(np.searchsorted(store["t"][lo:self._hi], end, side="left"))
                out.append(Package(store[lo:cut], self.start, end))
                self._lo, self.start = cut, end
                continue
            break
        return out

    def flush(self, end_us: int | None = None) -> list[Package]:
        """Close everything up to ``end_us`` (default: the last event), the last
        package possibly short."""
        out = self.feed(np.zeros(0, EVENT_DTYPE), end_us if end_us is not None else
                        (int(self.buf["t"][-1]) + 1 if len(self.buf) else self.start))
        buf = self.buf
        if len(buf):
            t_end = int(buf["t"][-1]) + 1 if end_us is None else max(int(end_us), int(buf["t"][-1]) + 1)
            out.append(Package(buf, self.start, t_end))
            self._lo, self.start = self._hi, t_end
        return out


def package(events: np.ndarray, packer, t0_us: int = 0, t_end_us: int | None = None) -> list[Package]:
    """Batch form: all packages of a recorded stream (sorted by ``t``)."""
    s = StreamPackager(packer, t0_us)
    end = t_end_us if t_end_us is not None else (int(events["t"][-1]) + 1 if len(events) else t0_us)
    return s.feed(events, end) + s.flush(end)


def delivered(packages: list[Package], timing: str = "release") -> np.ndarray:
    """The events as the network receives them: ``release`` stamps every event
    of a package with the package's closing time (the live loop sends a
    package when it closes); ``original`` keeps the camera's timestamps."""
    if timing not in ("release", "original"):
        raise ValueError(f"timing must be 'release' or 'original', got {timing!r}")
    parts = []
    for pk in packages:
        ev = pk.events.copy()
        if timing == "release":
            ev["t"] = pk.t_end_us
        parts.append(ev)
    parts = [p for p in parts if len(p)]
    return np.concatenate(parts) if parts else np.zeros(0, EVENT_DTYPE)


def packer_from_name(name: str, n_evt: int = 500, dt_ms: float = 16.7, positive_only: bool | None = None):
    """'cti' | 'count' | 'aecp' with the given parameters (AECP: positive-only by default)."""
    name = name.lower()
    if name == "cti":
        return CTI(dt_ms, bool(positive_only))
    if name == "count":
        return ConstantCount(n_evt, bool(positive_only))
    if name == "aecp":
        return AECP(n_evt, dt_ms, True if positive_only is None else positive_only)
    raise ValueError(f"unknown packaging {name!r}; known: cti, count, aecp")


def _copy_on_py(events, dest):
    """Copy the ON events (``p == 1``) of ``events`` to the start of ``dest``, in order; their count."""
    m = 0
    for k in range(events.shape[0]):
        if events[k]["p"] == 1:
            dest[m] = events[k]
            m += 1
    return m


try:
    from numba import njit

    _copy_on = njit(cache=True, nogil=True)(_copy_on_py)
except ImportError:  # np.compress serves
    _copy_on = None
