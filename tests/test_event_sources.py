"""The live event sources, part by part (events/live.py): the checks every chunk passes, a file replay's
sensor and stretched clock, and the DV network source's connection, guard and end of stream against a
stand-in for dv-processing's ``NetworkReader`` that behaves as the real one does where it matters here:
it answers ``None`` when it holds nothing, and drops what it holds once the connection closes. The real
reader over a real socket is in tests/test_live.py."""

from __future__ import annotations

import threading
import time

import dv_processing as dv
import numpy as np
import pytest

import events.live as live
from events.live import FileSource, NetworkSource
from snn_graph.errors import InputError
from snn_graph.program import make_events
from test_live import ScriptedSource, free_port  # the live tests' scripted source and free port


def store_of(ts, x0=0):
    """A real dv-processing EventStore, events at times ``ts`` (µs), x = x0, x0 + 1, ..., y = 2 x, ON/OFF
    alternating."""
    s = dv.EventStore()
    for i, t in enumerate(ts):
        s.push_back(int(t), x0 + i, 2 * (x0 + i), bool(i % 2))
    return s


class Reader:
    """A stand-in for ``dv.io.NetworkReader`` (the methods NetworkSource calls). ``batches`` are handed
    out oldest first while the connection runs; ``hang_up()`` ends it and drops what was not taken, as
    the real reader does; a batch that is an exception is raised (a packet the reader could not decode)."""

    refusals = 0      # connection attempts refused before one succeeds
    resolution = (640, 480)
    events = True
    made: list = []

    def __init__(self, host, port):
        if Reader.refusals > 0:
            Reader.refusals -= 1
            raise RuntimeError("connection refused")
        self.batches, self.running, self.lock = [], True, threading.Lock()
        Reader.made.append(self)

    def isEventStreamAvailable(self):
        return Reader.events

    def getEventResolution(self):
        return Reader.resolution

    def getCameraName(self):
        return "stand-in"

    def getNextEventBatch(self):
        with self.lock:
            if not self.running or not self.batches:
                return None
            b = self.batches.pop(0)
        if isinstance(b, Exception):
            raise b
        return b

    def isRunning(self):
        return self.running

    def hang_up(self):
        with self.lock:
            self.running, self.batches = False, []


@pytest.fixture
def reader(monkeypatch):
    monkeypatch.setattr(dv.io, "NetworkReader", Reader)
    Reader.refusals, Reader.resolution, Reader.events, Reader.made = 0, (640, 480), True, []
    return Reader


def drain(src, limit_s=2.0):
    """Every chunk of events until the stream ends (empty chunks skipped)."""
    out, t_end = [], time.monotonic() + limit_s
    for chunk in src:
        if len(chunk.events):
            out.append(chunk)
        assert time.monotonic() < t_end, "the stream did not end"
    return out


def take(src, n, limit_s=10.0) -> np.ndarray:
    """The first ``n`` events of a stream that stays open (all that came within ``limit_s``), in one array."""
    got, t_end = [], time.monotonic() + limit_s
    while sum(map(len, got)) < n and time.monotonic() < t_end:
        got.append(next(src).events)
    return np.concatenate(got)


# ------------------------------------------------------------------------------------------ every chunk

def test_each_chunk_read_is_counted_and_the_counts_are_reported_by_name():
    src = ScriptedSource([make_events([1, 2], [1, 1], [10, 20], [1, 0]), make_events([], [], [], []),
                  make_events([3, 500], [1, 1], [30, 40], [1, 1])])
    got = [c.events for c in src]
    assert [len(g) for g in got] == [2, 0, 1]
    assert src.stats.to_dict() == {"chunks": 3, "events": 3, "dropped_events": 1, "corrupt_chunks": 0, "notes": []}


def test_a_chunk_of_two_whose_second_event_runs_backwards_keeps_the_first():
    src = ScriptedSource([make_events([1, 2], [1, 1], [50, 60], [1, 1])])
    src.items[0]["t"] = [50, 40]  # make_events sorts: undo it
    (chunk,) = list(src)
    assert chunk.events["t"].tolist() == [50] and src.stats.dropped_events == 1


# ------------------------------------------------------------------------------------------ file replay

def test_a_recording_without_a_header_is_as_large_as_its_largest_coordinate_plus_one():
    ev = make_events([0, 300, 7], [5, 2, 199], [0, 10, 20], [1, 0, 1])
    assert FileSource("mem", realtime=False, events=ev).sensor == (301, 200)
    assert FileSource("mem", realtime=False, events=ev[:0]).sensor == (128, 128)
    assert FileSource("mem", realtime=False, events=ev, sensor_size=(640, 480)).sensor == (640, 480)


@pytest.mark.parametrize("speed", [0.5, 2.0, 0.3])
def test_a_replay_at_speed_k_is_a_stream_whose_clock_runs_1_over_k(speed):
    """At x0.5 the recording lasts twice as long to the loop; at x2 half as long: each time is
    t0 + round((t - t0) / k), the first event's time kept."""
    t = np.array([1000, 1001, 1500, 2999, 7000])
    ev = make_events(np.arange(5), np.zeros(5), t, np.ones(5))
    src = FileSource("mem", realtime=True, speed=speed, events=ev)
    want = [1000 + round((x - 1000) / speed) for x in t.tolist()]
    assert src.ev["t"].tolist() == want
    assert ev["t"].tolist() == t.tolist(), "the caller's array is left as it was"
    assert FileSource("mem", realtime=False, speed=speed, events=ev).ev["t"].tolist() == t.tolist()
    assert src.duration_s == pytest.approx(((want[-1] - 1000) // 1000 + 1) * 1e-3)


def test_a_replay_speed_of_zero_says_what_to_give():
    ev = make_events([0], [0], [0], [1])
    for bad in (0.0, -1.0):
        with pytest.raises(InputError, match="replay speed must be > 0") as e:
            FileSource("mem", speed=bad, events=ev)
        assert e.value.fix == "use e.g. --speed 1 (wall-clock pace)"


# ------------------------------------------------------------------------------------------ DV network

def test_the_network_source_retries_a_refused_connection_and_reads_the_streams_sensor(reader):
    reader.refusals = 2
    src = NetworkSource("127.0.0.1", 7777, connect_timeout_s=5.0)
    try:
        assert src.sensor == (640, 480) and src.camera_name == "stand-in" and len(reader.made) == 1
    finally:
        src.close()
    reader.resolution = None  # a stream that does not say: the DVS128's size
    src = NetworkSource("127.0.0.1", 7777)
    src.close()
    assert src.sensor == (128, 128)


def test_the_network_source_gives_up_once_more_than_the_timeout_has_passed(reader, monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(live.time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(live.time, "sleep", lambda s: clock.__setitem__(0, clock[0] + 0.25))
    reader.refusals = 10 ** 6
    with pytest.raises(InputError, match="cannot connect to a DV event stream at 10.0.0.9:7") as e:
        NetworkSource("10.0.0.9", 7, connect_timeout_s=1.0)
    # attempts at 0, 0.25, ..., 1.0 (not yet more than 1 s) and 1.25: six
    assert 10 ** 6 - reader.refusals == 6
    assert e.value.fix == ("start the DV software's network output (or snn-pinball serve-events) and check host "
                           "and port")


def test_a_stream_without_events_is_refused_saying_where_to_point(reader):
    reader.events = False
    with pytest.raises(InputError, match="the DV stream at 127.0.0.1:9 carries no events") as e:
        NetworkSource("127.0.0.1", 9)
    assert e.value.fix == "point it at the camera's events output"


def test_the_guard_keeps_what_a_busy_loop_has_not_read_when_the_stream_closes(reader):
    """The loop is busy (reads nothing) while three batches come and the connection closes: the reader
    drops what it holds at the close, so only the guard's copy is left, and every event of the three
    comes out, in order, each stamped no later than it was taken; then the stream ends."""
    src = NetworkSource("127.0.0.1", 7777)
    rd = reader.made[0]
    rd.batches += [store_of([10, 20]), store_of([30], x0=5), store_of([40, 50, 60], x0=9)]
    t_in = time.monotonic()
    time.sleep(10 * src.guard_s)  # the loop is busy: the guard wakes meanwhile
    rd.hang_up()
    chunks = drain(src)
    got = np.concatenate([c.events for c in chunks])
    assert got["t"].tolist() == [10, 20, 30, 40, 50, 60]
    assert got["x"].tolist() == [0, 1, 5, 9, 10, 11] and got["y"].tolist() == [0, 2, 10, 18, 20, 22]
    assert got["p"].tolist() == [0, 1, 0, 0, 1, 0]
    assert all(t_in <= c.arrival_s <= t_in + 10 * src.guard_s for c in chunks), "stamped when the guard took them"
    assert src.stats.events == 6 and src.stats.dropped_events == 0


def test_a_loop_in_time_reads_the_reader_itself_and_the_stream_ends_when_it_closes(reader):
    # (not named "keeps up": [tool.mutmut] leaves the real-time tests of that name out of its selection)
    src = NetworkSource("127.0.0.1", 7777)
    src.guard_s = 60.0  # no guard: only the loop reads (the guard thread already waits on the old value)
    src._stop.set()
    rd = reader.made[0]
    chunks = []
    for k in range(3):
        rd.batches.append(store_of([100 * k, 100 * k + 1], x0=k))
        before = time.monotonic()
        c = next(src)
        while not len(c.events):
            c = next(src)
        assert before <= c.arrival_s <= time.monotonic()
        chunks.append(c)
    before = time.monotonic()
    quiet = next(src)
    assert quiet.events.size == 0, "nothing yet is an empty chunk, not the end"
    assert before <= quiet.arrival_s <= time.monotonic()
    rd.hang_up()
    with pytest.raises(StopIteration):
        next(src)
    with pytest.raises(StopIteration):
        next(src)
    assert [c.events["t"].tolist() for c in chunks] == [[0, 1], [100, 101], [200, 201]]


def test_the_network_source_is_ready_while_a_batch_is_in_hand_and_gives_it_next_in_order(reader):
    """``ready`` asks the reader when our queue is empty and keeps what it took: the batch it saw comes out
    next, before the one the guard would take after it; with nothing held, it is not ready."""
    src = NetworkSource("127.0.0.1", 7777)
    src._stop.set()  # no guard
    rd = reader.made[0]
    assert not src.ready()
    rd.batches += [store_of([5]), store_of([6], x0=2)]
    assert src.ready() and src.ready() and len(rd.batches) == 1, "one batch taken, and only once"
    assert next(src).events["t"].tolist() == [5]
    assert src.ready() and next(src).events["t"].tolist() == [6]
    assert not src.ready()
    rd.hang_up()
    assert not src.ready()


def test_a_paced_replay_is_ready_once_its_next_chunk_is_due_and_an_unpaced_one_never():
    """Chunks of 1 ms: before the first read nothing is due; after it, the next is due 2 ms after the start
    (its end), not before; a replay read as fast as it goes is never "behind"."""
    ev = make_events(np.arange(5), np.arange(5), 1000 * np.arange(5), np.ones(5, int))
    src = FileSource("mem", realtime=True, events=ev)
    assert not src.ready()
    next(src)
    due = src._start + 0.002
    assert src.ready() == (time.monotonic() >= due)
    time.sleep(max(due - time.monotonic(), 0) + 0.001)
    assert src.ready()
    fast = FileSource("mem", realtime=False, events=ev)
    next(fast)
    assert not fast.ready()


def test_an_undecodable_packet_is_counted_skipped_and_noted(reader):
    src = NetworkSource("127.0.0.1", 7777)
    rd = reader.made[0]
    rd.batches += [store_of([1]), RuntimeError("bad flatbuffer"), store_of([2], x0=3)]
    time.sleep(0.05)
    rd.hang_up()
    chunks = drain(src)
    assert [c.events["t"].tolist() for c in chunks] == [[1], [2]]
    assert src.stats.corrupt_chunks == 1 and src.stats.notes == ["undecodable packet skipped: bad flatbuffer"]


def test_a_read_with_nothing_waits_up_to_poll_s_for_a_batch_before_the_empty_chunk(reader):
    """Asked while the reader holds nothing, the source keeps asking (every ``read_s``) for up to
    ``poll_s``: a batch that comes 50 ms into a 0.5 s wait is the answer to that read, at once."""
    src = NetworkSource("127.0.0.1", 7777)
    src._stop.set()  # no guard
    src.poll_s = 0.5
    rd = reader.made[0]
    threading.Timer(0.05, lambda: rd.batches.append(store_of([7]))).start()
    t0 = time.monotonic()
    chunk = next(src)
    waited = time.monotonic() - t0
    assert chunk.events["t"].tolist() == [7] and 0.04 <= waited < 0.4
    src.poll_s = 0.01
    t0 = time.monotonic()
    assert len(next(src).events) == 0 and time.monotonic() - t0 >= 0.01


def test_the_notes_keep_the_first_five_undecodable_packets_and_the_count_all(reader):
    """Seven undecodable packets in a row, then a good one, and the connection closes 50 ms later: each
    bad packet is skipped for the next (the guard does not give up its turn at one), so the good batch
    is kept; every bad one is counted, the first five noted."""
    src = NetworkSource("127.0.0.1", 7777)
    rd = reader.made[0]
    rd.batches += [RuntimeError(f"bad packet {k}") for k in range(7)] + [store_of([5])]
    time.sleep(0.05)
    rd.hang_up()
    chunks = drain(src)
    assert [c.events["t"].tolist() for c in chunks] == [[5]] and src.stats.corrupt_chunks == 7
    assert src.stats.notes == [f"undecodable packet skipped: bad packet {k}" for k in range(5)]


def test_closing_the_network_source_stops_its_guard(reader):
    src = NetworkSource("127.0.0.1", 7777)
    assert src._guard.is_alive() and src._guard.daemon
    src.close()
    assert not src._guard.is_alive() and src.reader is None


# ------------------------------------------------------------------------------------------ the replay server

def test_serve_file_serves_a_recording_with_quiet_spells_whole_and_returns_while_the_client_stays():
    """A recording on disk with two quiet spells (chunks with no event), at the default pace: every event,
    in order, times unchanged, the stream named as DV names an event stream and sized as it was told; and
    ``serve_file`` returns once everything is sent, though the client is still connected."""
    import tempfile
    from pathlib import Path

    rng = np.random.default_rng(5)
    t = np.sort(np.concatenate([rng.integers(0, 4000, 400), rng.integers(9000, 12000, 300),
                                rng.integers(20000, 21000, 100)]))
    ev = make_events(rng.integers(0, 640, len(t)), rng.integers(0, 480, len(t)), t, rng.integers(0, 2, len(t)))
    path = Path(tempfile.mkdtemp()) / "quiet.npy"
    np.save(path, ev)
    port, served = free_port(), []
    server = threading.Thread(target=lambda: served.append(live.serve_file(
        path, port, sensor_size=(1280, 720), wait_client_s=10.0, log=lambda *a: None)), daemon=True)
    server.start()
    src = NetworkSource("127.0.0.1", port)
    try:
        assert src.sensor == (1280, 720) and src.reader.getStreamDefinition().mName == "events"
        got = take(src, len(ev))
        server.join(5.0)
        assert not server.is_alive(), "serve_file waited for the client to leave"
    finally:
        src.close()
    for k in ("x", "y", "t", "p"):
        assert got[k].tolist() == ev[k].tolist(), k
    assert served == [len(ev)]


def test_serve_file_publishes_every_event_in_order_at_the_replays_clock():
    """``serve_file`` in this process (the live tests run it as a peer process, out of a coverage tool's
    sight), read by dv-processing's own NetworkReader: every event, in order, at the replay's clock (x2:
    each time t0 + round((t - t0) / 2)), the sensor size it was given, and what it said it did."""
    rng = np.random.default_rng(4)
    n = 3000
    ev = make_events(rng.integers(0, 200, n), rng.integers(0, 100, n), np.sort(rng.integers(0, 40_000, n)),
                     rng.integers(0, 2, n))
    port, said, served = free_port(), [], []
    server = threading.Thread(target=lambda: served.append(live.serve_file(
        "mem.npy", port, speed=2.0, events=ev, sensor_size=(200, 100), wait_client_s=10.0, log=said.append)),
        daemon=True)
    server.start()
    src = NetworkSource("127.0.0.1", port)
    try:
        assert src.sensor == (200, 100) and src.camera_name == "snn-pinball-replay"
        got = take(src, n)
    finally:
        src.close()
    server.join(10.0)
    t0 = int(ev["t"][0])
    assert got["t"].tolist() == [t0 + round((t - t0) / 2) for t in ev["t"].tolist()]
    for k in ("x", "y", "p"):
        assert got[k].tolist() == ev[k].tolist(), k
    assert served == [n]
    duration = (int((round((int(ev["t"][-1]) - t0) / 2)) // 1000) + 1) / 1000
    assert said == [f"serving mem.npy ({n:,} events, {duration:.2f} s, sensor 200x100) on dv://127.0.0.1:{port}; "
                    "waiting for a client", f"served {n:,} events"]


def test_serve_file_lets_its_writer_go_once_the_client_has_left():
    """dv-processing's writer spins a core for as long as it exists, and its destructor blocks while a
    client is connected. So ``serve_file`` returns while its client stays, and its writer goes when the
    client leaves: afterwards nothing of it runs (kept for good, each writer served in a test session took
    a core from every later test)."""
    ev = make_events(np.arange(50) % 20, np.arange(50) % 10, np.arange(50) * 100, np.ones(50, int))
    port, before = free_port(), set(threading.enumerate())
    server = threading.Thread(target=live.serve_file, args=("mem.npy", port),
                              kwargs=dict(events=ev, sensor_size=(20, 10), wait_client_s=10.0, log=lambda *a: None),
                              daemon=True)
    server.start()
    src = NetworkSource("127.0.0.1", port)
    try:
        got = take(src, len(ev))
        server.join(5.0)
        assert len(got) == len(ev) and not server.is_alive()
        (writer,) = [t for t in set(threading.enumerate()) - before if t.name == "dv-writer"]
        assert writer.is_alive()  # the client is still connected
    finally:
        src.close()
    writer.join(5.0)
    assert not writer.is_alive()
    c0 = time.process_time()
    time.sleep(0.5)
    assert time.process_time() - c0 < 0.25, "a thread still spins after the client left"


def test_serve_file_puts_its_writers_threads_on_the_cores_nothing_else_wants():
    """dv-processing's writer spins one of its threads for as long as it exists; a stand-in camera on the
    live loop's machine would take a core from the loop. Its own threads (native ones, started by its
    constructor) run under SCHED_IDLE; the thread that paces the replay, and the rest of the process, keep
    their priority. With ``idle_writer=False`` nothing is changed."""
    import os

    ev = make_events(np.arange(50) % 20, np.arange(50) % 10, np.arange(50) * 100, np.ones(50, int))
    for idle in (True, False):
        tasks_before = set(os.listdir("/proc/self/task"))
        port, served, pacing = free_port(), threading.Event(), []

        def serve():
            live.serve_file("mem.npy", port, events=ev, sensor_size=(20, 10), wait_client_s=10.0,
                            log=lambda *a: None, idle_writer=idle)
            pacing.append(os.sched_getscheduler(0))  # this thread's own: the pacing keeps its priority
            served.set()

        server = threading.Thread(target=serve, daemon=True)
        server.start()
        src = NetworkSource("127.0.0.1", port)
        try:
            assert len(take(src, len(ev))) == len(ev) and served.wait(5.0)
            python = {t.native_id for t in threading.enumerate()}
            native = {int(t) for t in set(os.listdir("/proc/self/task")) - tasks_before} - python
            policies = {tid: os.sched_getscheduler(tid) for tid in native}
        finally:
            src.close()
        assert native, "no native threads of the writer found"
        assert (os.SCHED_IDLE in policies.values()) == idle, policies
        assert pacing == [os.SCHED_OTHER] and os.sched_getscheduler(0) == os.SCHED_OTHER


def test_serve_file_without_a_client_stops_after_its_wait():
    said = []
    ev = make_events([1], [1], [0], [1])
    t0 = time.monotonic()
    assert live.serve_file("one.npy", free_port(), events=ev, wait_client_s=0.2, log=said.append) == 0
    assert 0.2 <= time.monotonic() - t0 < 5.0 and said[-1] == "no client connected; stopping"


class Camera:
    """A stand-in for a dv-processing camera (``dv.io.camera.open``'s object): its batches, then it stops."""

    def __init__(self, batches):
        self.batches = list(batches)

    def getEventResolution(self):
        return (346, 260)

    def isRunning(self):
        return bool(self.batches)

    def getNextEventBatch(self):
        b = self.batches.pop(0)
        return None if b is None else b


def test_a_camera_source_reads_its_cameras_size_and_batches_until_it_stops(monkeypatch):
    opened = []
    monkeypatch.setattr(dv.io.camera, "open", lambda *name: opened.append(name) or Camera(
        [store_of([1, 2]), None, store_of([3], x0=4)]))
    src = live.CameraSource("DAVIS346_1")
    assert src.sensor == (346, 260) and opened == [("DAVIS346_1",)]
    chunks = [c.events["t"].tolist() for c in src]
    assert chunks == [[1, 2], [], [3]]


def test_no_camera_is_a_clear_error(monkeypatch):
    def refuse(*a):
        raise RuntimeError("no device found")

    monkeypatch.setattr(dv.io.camera, "open", refuse)
    with pytest.raises(InputError, match=r"no event camera could be opened \(no device found\)") as e:
        live.CameraSource()
    assert "dv://HOST:PORT" in e.value.fix
