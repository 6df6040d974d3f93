"""Live event sources: event chunks as they arrive, with the wall time they arrived.

Every source is an iterator of ``Chunk(events, arrival_s)``: ``events`` an
``EVENT_DTYPE`` array in the sensor's pixels and the camera's clock (µs),
``arrival_s`` the ``time.monotonic()`` at which the chunk was in hand (for a
paced replay, the time it was due, however late the loop reads it). A
source yields an *empty* chunk when ``poll_s`` passes without data, so the
loop can keep time, and stops (``StopIteration``) when the stream closes.
``stats`` counts what was skipped.

- ``NetworkSource(host, port)``: a DV network stream, the iniVation
  software's live output (``dv.io.NetworkReader``; ``serve_file`` is the
  other end, ``dv.io.NetworkWriter``).
- ``FileSource(path, realtime=True, speed=1.0)``: any file ``read_events``
  takes, replayed at wall-clock pace (``speed`` k: k times faster, its
  timestamps stretched by 1/k so the stream's clock stays the wall clock),
  or as fast as read when ``realtime`` is False.
- ``CameraSource()``: a camera opened through dv-processing (DAVIS,
  DVXplorer). Untested here: no camera is attached to these machines.
(``closed_loop.live_sources`` adds the simulated table as a live source and
reads a source's command-line spelling.)

Chunks are checked as they arrive: events off the sensor, or older than the
newest event already delivered (a chunk out of order), are dropped and
counted (``dropped_events``); a chunk that cannot be decoded at all is
counted (``corrupt_chunks``) and skipped.
"""

from __future__ import annotations

import collections
import os
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from snn_graph.errors import InputError
from snn_graph.program import EVENT_DTYPE


@dataclass
class Chunk:
    events: np.ndarray
    arrival_s: float


@dataclass
class SourceStats:
    chunks: int = 0
    events: int = 0
    dropped_events: int = 0
    corrupt_chunks: int = 0
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"chunks": self.chunks, "events": self.events, "dropped_events": self.dropped_events,
                "corrupt_chunks": self.corrupt_chunks, "notes": list(self.notes)}


class Source:
    """Base: subclasses set ``sensor`` (width, height) and implement ``_next() -> ndarray | None``
    (None: nothing yet) and raise ``StopIteration`` when the stream ends."""

    name = "source"
    sensor: tuple[int, int] = (128, 128)
    poll_s = 0.002

    def __init__(self):
        self.stats = SourceStats()
        self._t_last = -1
        self._due = None  # the wall time the chunk being read was due, on a paced replay

    def __iter__(self):
        return self

    def ready(self) -> bool:
        """True when the next chunk is in hand already, so ``next`` returns it without waiting: a paced
        source's next chunk is due (``_next_due``). A loop that fell behind takes every such chunk before
        it steps. False where a source cannot tell (a file read as fast as it goes has no "behind")."""
        due = self._next_due()
        return due is not None and due <= time.monotonic()

    def _next_due(self) -> float | None:
        """The wall (monotonic) time the next chunk is due on a paced source; None: unpaced, or not known."""
        return None

    def __next__(self) -> Chunk:
        ev = self._next()
        now = time.monotonic()
        if ev is None:
            return Chunk(np.zeros(0, EVENT_DTYPE), now)
        due, self._due = self._due, None
        # a paced replay's chunk was there from its due time on, however late the loop asks for it (as a
        # sensor's events wait in its driver's buffer): its latency and deadline count from then
        return Chunk(self._check(ev), now if due is None else min(now, due))

    def _check(self, ev: np.ndarray) -> np.ndarray:
        self.stats.chunks += 1
        if not len(ev):
            return ev
        w, h = self.sensor
        t = ev["t"].astype(np.int64)
        ok = (ev["x"] >= 0) & (ev["x"] < w) & (ev["y"] >= 0) & (ev["y"] < h) & (t >= self._t_last)
        if len(t) > 1:  # within the chunk, time must not run backwards either
            ok &= np.concatenate([[True], np.diff(t) >= 0])
        if not ok.all():
            self.stats.dropped_events += int((~ok).sum())
            ev = ev[ok]
        if len(ev):
            self._t_last = int(ev["t"][-1])
        self.stats.events += len(ev)
        return ev

    def close(self) -> None:
        pass

    def _paced(self, due: float) -> bool:
        """Wall-clock pacing: True once ``due`` (monotonic s) is reached; False after one ``poll_s``
        nap while it is further off (the caller yields an empty chunk so the loop keeps time)."""
        wait = due - time.monotonic()
        if wait > self.poll_s:
            time.sleep(self.poll_s)
            return False
        if wait > 0:
            time.sleep(wait)
        self._due = due
        return True


def _from_dv(store) -> np.ndarray:
    """A dv-processing ``EventStore`` as our event array. A store is in time order (dv refuses an event
    older than the last), so it is copied field by field, not sorted: through ``make_events``, which
    sorts, a 1 ms chunk of the spinning dot took 0.30 ms, copied 0.08 ms. Out of order all the same (a
    packet the reader decoded wrong), ``Source._check`` drops and counts what runs backwards."""
    a = store.numpy()
    ev = np.empty(len(a), EVENT_DTYPE)
    ev["x"], ev["y"], ev["t"], ev["p"] = a["x"], a["y"], a["timestamp"], a["polarity"] > 0
    return ev


class NetworkSource(Source):
    """A DV network stream (TCP), read with dv-processing's ``NetworkReader``.

    dv-processing's ``NetworkReader`` buffers what it has read from the socket in a queue of its own and
    drops that queue when the connection closes, so a loop slower than the stream lost the whole tail of it
    (a receiver taking 10 ms per 1 ms chunk got 1,703 of a 3 s stream's 40,336 events). So a guard thread
    wakes every ``guard_s`` and moves whatever the reader holds into a queue of ours (the raw batches, each
    stamped with the time it was taken); the loop takes from that queue first, and reads the reader itself
    when it is empty, so a loop that keeps up gets each batch as soon as it is there. (A thread polling the
    reader every 0.5 ms and decoding each batch cost the loop its latency, the two threads taking turns at
    the GIL: p50 event -> decision 3.9 ms instead of 2.7, and deadline misses; benchmarks/live_latency.py.)"""

    name = "dv"
    #: s: how often the guard thread moves what the reader holds into our queue
    guard_s = 0.01
    #: s: how often the reader is asked while it holds nothing (an empty chunk goes to the loop after
    #: ``poll_s`` of that). A batch that comes during a nap waits for its end, unseen by the latency (a
    #: batch is stamped when it is read): asked every 2 ms, batches of the spinning dot at x1 waited
    #: 2.0-3.3 ms (p50 per run) from the server's write to the read; every 0.2 ms, 0.6-1.4 ms
    #: (benchmarks/dv_transport.py, docs/live.md)
    read_s = 0.0002

    def __init__(self, host: str, port: int, connect_timeout_s: float = 5.0):
        super().__init__()
        import dv_processing as dv

        self.host, self.port = host, int(port)
        t0 = time.monotonic()
        while True:
            try:
                self.reader = dv.io.NetworkReader(host, int(port))
                break
            except RuntimeError as e:
                if time.monotonic() - t0 > connect_timeout_s:
                    raise InputError(f"cannot connect to a DV event stream at {host}:{port} ({e})",
                                     fix="start the DV software's network output (or snn-pinball serve-events) "
                                         "and check host and port") from None
                time.sleep(0.1)
        if not self.reader.isEventStreamAvailable():
            raise InputError(f"the DV stream at {host}:{port} carries no events",
                             fix="point it at the camera's events output")
        res = self.reader.getEventResolution()
        self.sensor = (int(res[0]), int(res[1])) if res is not None else (128, 128)
        self.camera_name = self.reader.getCameraName()
        self._lock = threading.Lock()  # one reader of the NetworkReader at a time, so the batches keep their order
        self._kept: collections.deque = collections.deque()  # (store, taken at), what the guard took, oldest first
        self._ended = False  # the connection closed and the reader is empty
        self._stop = threading.Event()
        self._guard = threading.Thread(target=self._keep, name=f"dv-guard-{port}", daemon=True)
        self._guard.start()

    def _take(self):
        """One batch from the reader, undecodable packets skipped (None: nothing now; sets ``_ended`` once
        the stream is over). Under the lock."""
        while True:
            try:
                store = self.reader.getNextEventBatch()
                break
            except RuntimeError as e:  # a packet the reader could not decode: counted, and the next one read
                self.stats.corrupt_chunks += 1
                if len(self.stats.notes) < 5:
                    self.stats.notes.append(f"undecodable packet skipped: {e}")
        if store is None and not self.reader.isRunning():
            self._ended = True
        return store

    def _keep(self) -> None:
        """The guard thread: every ``guard_s``, whatever the reader holds into ``_kept``."""
        while not self._stop.wait(self.guard_s):
            with self._lock:
                while not self._ended and (store := self._take()) is not None:
                    self._kept.append((store, time.monotonic()))
                if self._ended:
                    return

    def ready(self) -> bool:
        """True when a batch is in hand: in our queue, or in the reader's (then moved into ours)."""
        with self._lock:
            if not self._kept and not self._ended and (store := self._take()) is not None:
                self._kept.append((store, time.monotonic()))
            return bool(self._kept)

    def __next__(self) -> Chunk:
        give_up = time.monotonic() + self.poll_s
        while True:
            with self._lock:
                if self._kept:
                    store, arrival = self._kept.popleft()
                elif self._ended:
                    raise StopIteration
                else:
                    store, arrival = self._take(), time.monotonic()
            if store is not None:
                return Chunk(self._check(_from_dv(store)), arrival)
            if self._ended:
                raise StopIteration
            if time.monotonic() >= give_up:
                return Chunk(np.zeros(0, EVENT_DTYPE), time.monotonic())
            time.sleep(self.read_s)

    def close(self) -> None:
        self._stop.set()
        if self._guard.is_alive():
            self._guard.join(1.0)
        self.reader = None


class FileSource(Source):
    """A recording replayed in chunks of ``chunk_us`` camera time, at
    ``speed`` times wall-clock pace (``realtime``), or as fast as read."""

    name = "file"

    def __init__(self, path, realtime: bool = True, speed: float = 1.0, chunk_us: int = 1000,
                 sensor_size: tuple[int, int] | None = None, events: np.ndarray | None = None):
        super().__init__()
        from .files import _load

        if speed <= 0:
            raise InputError(f"replay speed must be > 0, got {speed}", fix="use e.g. --speed 1 (wall-clock pace)")
        self.path = str(path)
        if events is None:
            events, info = _load(path)  # the events and the header's sensor size, in one read
            sensor_size = sensor_size or info.sensor_size
        if sensor_size is None:
            sensor_size = (int(events["x"].max()) + 1, int(events["y"].max()) + 1) if len(events) else (128, 128)
        self.sensor = (int(sensor_size[0]), int(sensor_size[1]))
        self.t0 = int(events["t"][0]) if len(events) else 0
        if realtime and speed != 1.0 and len(events):
            # the replay's clock is the wall clock: times are stretched by 1 / speed, so a file replayed
            # at x0.1 is, to the loop and the network, a live stream whose motion is ten times slower
            events = events.copy()
            events["t"] = self.t0 + np.rint((events["t"] - self.t0) / speed).astype(np.int64)
        self.ev, self.realtime, self.speed, self.chunk_us = events, realtime, float(speed), int(chunk_us)
        t = events["t"]
        n = int((int(t[-1]) - self.t0) // self.chunk_us) + 1 if len(t) else 0
        self._cuts = np.searchsorted(t, self.t0 + self.chunk_us * np.arange(n + 1), side="left")
        self._k, self._start = 0, None

    def _next_due(self) -> float | None:
        if not self.realtime or self._start is None or self._k >= len(self._cuts) - 1:
            return None
        return self._start + (self._k + 1) * self.chunk_us / 1e6

    @property
    def duration_s(self) -> float:
        return (len(self._cuts) - 1) * self.chunk_us / 1e6

    def _next(self):
        if self._k >= len(self._cuts) - 1:
            raise StopIteration
        if self._start is None:
            self._start = time.monotonic()
        if self.realtime and not self._paced(self._start + (self._k + 1) * self.chunk_us / 1e6):
            return None
        a, b = self._cuts[self._k], self._cuts[self._k + 1]
        self._k += 1
        return self.ev[a:b]


class CameraSource(Source):
    """A camera attached to this computer, opened through dv-processing
    (``dv.io.camera.open``; DAVIS, DVXplorer). Untested here: no camera."""

    name = "camera"

    def __init__(self, name: str = ""):
        super().__init__()
        import dv_processing as dv

        try:
            self.cam = dv.io.camera.open(name) if name else dv.io.camera.open()
        except RuntimeError as e:
            raise InputError(f"no event camera could be opened ({e})",
                             fix="attach a DAVIS or DVXplorer and check its USB permissions, or use dv://HOST:PORT") from None
        res = self.cam.getEventResolution()
        self.sensor = (int(res[0]), int(res[1]))

    def _next(self):
        if not self.cam.isRunning():
            raise StopIteration
        store = self.cam.getNextEventBatch()
        if store is None:
            time.sleep(self.poll_s)
            return None
        return _from_dv(store)


def _release_when_alone(writer, poll_s: float = 0.05) -> None:
    """Hold a ``dv.io.NetworkWriter`` until its last client has gone, then let it go. Its destructor
    blocks while a client is connected, so ``serve_file`` cannot drop it on return; and while it exists
    one of its threads spins a whole core (measured with dv-processing 2.0.4: 1.0 core with no client, with
    one, idle or writing), so it must not outlive its client either. In a test session that served in
    process, each writer kept for good took a core from every later test."""
    while writer.getClientCount() > 0:
        time.sleep(poll_s)


def _unsent_bytes(port: int) -> int | None:
    """Bytes this process's TCP sockets from ``port`` still hold for their peers, sent or not but not yet
    acknowledged (Linux's SIOCOUTQ, on every connected socket whose local port is ``port``); None where it
    cannot be known (no /proc, another system)."""
    import fcntl
    import socket
    import struct
    import termios

    total, seen = 0, False
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return None
    for name in fds:
        fd = int(name)
        try:
            if not os.readlink(f"/proc/self/fd/{fd}").startswith("socket:"):
                continue
            s = socket.socket(fileno=os.dup(fd))
        except OSError:
            continue
        try:
            if s.type != socket.SOCK_STREAM or s.getsockname()[1] != port:
                continue
            s.getpeername()  # a listening socket has no peer
            total += struct.unpack("i", fcntl.ioctl(s.fileno(), termios.TIOCOUTQ, b"\0" * 4))[0]
            seen = True
        except (OSError, IndexError, TypeError):
            continue
        finally:
            s.close()
    return total if seen else None


def _own_threads() -> set[int]:
    """This process's thread ids (Linux: /proc/self/task; elsewhere none are known)."""
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


def _yield_cores(tids) -> None:
    """Put threads under SCHED_IDLE: they run only on a core that nothing else of the machine wants
    (where the scheduler has no such class, nothing changes)."""
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
        except (AttributeError, OSError):  # not Linux, or the thread has already ended
            pass


def serve_file(path, port: int, host: str = "127.0.0.1", speed: float = 1.0, chunk_us: int = 1000,
               wait_client_s: float = 30.0, camera_name: str = "snn-pinball-replay", events=None,
               sensor_size=None, log=print, idle_writer: bool = True) -> int:
    """Publish a recording as a DV network stream (``dv.io.NetworkWriter``) at
    ``speed`` times wall-clock pace, once a client has connected. Returns the
    number of events written.

    The writer's own threads (one of them spins a core for as long as the writer exists) run under
    SCHED_IDLE unless ``idle_writer`` is False: on a machine that also runs the live loop, as a stand-in
    camera does, they take only what the loop leaves. The thread that paces the replay and hands each
    chunk to the writer keeps its priority."""
    import dv_processing as dv

    src = FileSource(path, realtime=True, speed=speed, chunk_us=chunk_us, events=events, sensor_size=sensor_size)
    # every chunk's store is built before the stream starts: dv-processing fills one an event at a time
    # (about 0.4 µs each), which, done while serving, held the replay near 2.5 M events/s
    stores = collections.deque()
    for a, b in zip(src._cuts[:-1].tolist(), src._cuts[1:].tolist()):
        if b > a:
            ev = src.ev[a:b]
            store = dv.EventStore()
            for x, y, t, p in zip(ev["x"].tolist(), ev["y"].tolist(), ev["t"].tolist(), ev["p"].tolist()):
                store.push_back(t, x, y, bool(p))
            stores.append(store)
    stream = dv.io.Stream.EventStream(0, "events", camera_name, src.sensor)
    before = _own_threads()
    writer = dv.io.NetworkWriter(host, int(port), stream)
    if idle_writer:
        _yield_cores(_own_threads() - before)
    log(f"serving {path} ({len(src.ev):,} events, {src.duration_s:.2f} s, sensor {src.sensor[0]}x{src.sensor[1]}) "
        f"on dv://{host}:{port}; waiting for a client")
    t0 = time.monotonic()
    while writer.getClientCount() < 1:
        if time.monotonic() - t0 > wait_client_s:
            log("no client connected; stopping")
            return 0
        time.sleep(0.01)
    n = 0
    for chunk in src:
        if not len(chunk.events):
            continue
        writer.writeEvents(stores.popleft())  # the store of this chunk: the same cuts, in the same order
        n += len(chunk.events)
    while writer.getQueuedPacketCount() > 0 and writer.getClientCount() > 0:
        time.sleep(0.01)
    # the connection stays open until the client's system has acknowledged every byte, then 1 s more: the
    # client's dv NetworkReader drops what it holds when the connection closes, and a busy client (two cores
    # under a test suite) took 1,206 of 126,696 events only after the 0.2 s this waited before
    give_up = time.monotonic() + 30.0
    while writer.getClientCount() > 0 and (_unsent_bytes(int(port)) or 0) > 0 and time.monotonic() < give_up:
        time.sleep(0.01)
    time.sleep(1.0)
    # returns while the client stays: the writer lives on that thread until the client leaves (the
    # command-line caller leaves with os._exit once this returns)
    threading.Thread(target=_release_when_alone, args=(writer,), name="dv-writer", daemon=True).start()
    log(f"served {n:,} events")
    return n
