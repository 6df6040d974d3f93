"""The live loop (closed_loop/live.py) on a clock the test moves: every wall time of a run worked by hand.

The loop stamps everything with ``time.monotonic()``. Here that clock is the test's own: it stands still
while the loop's code runs, a stand-in network's step moves it by a cost chosen by hand (a + b x events),
the actuator's send by 0.5 ms, and a chunk that arrives later than the loop asks moves it to the arrival.
So each package's close, arrival, decision and command time, each deadline, merge and drop, the horizon
the policy is given and the counts packages grow to are exact numbers worked out below from the loop's
documented rules (docs/live.md, the module's docstring), and the run takes milliseconds in plain Python
(the mutation runs, whose network is too slow for the real-time tests of tests/test_live.py).
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from closed_loop import live
from closed_loop.actuators import NullActuator
from closed_loop.live import LiveLoop
from closed_loop.table_file import from_sim
from events.live import Chunk, Source
from events.packaging import AECP
from pinball_model.state import BallState
from snn_graph.program import Recording, make_events

LATENCY_MS = 5.0  # the network latency the policy's horizon adds (given, not derived from a graph)


class Clock:
    def __init__(self):
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(live, "time", types.SimpleNamespace(monotonic=c.monotonic))
    return c


class StandInNetwork:
    """A network whose step costs ``a + b`` x events seconds of the test's clock and keeps what it was
    given (events, the step it started at, the duration); it spikes nothing."""

    target = "stand-in"
    dt = 1.0

    def __init__(self, clock, a: float, b: float):
        self.clock, self.a, self.b = clock, a, b
        self.t, self.calls = 0, []

    def reset(self):
        self.t = 0

    def step(self, events, duration_ms):
        n = int(round(duration_ms / self.dt))
        self.calls.append((len(events), self.t, duration_ms))
        self.clock.now += self.a + self.b * len(events)
        start, self.t = self.t, self.t + n
        empty = np.zeros(0, np.int64)
        return Recording(self.dt, start, n, {"filter_map": (empty, empty)})


class SpyDecoder:
    """Keeps the window of every decision and reports a ball each time."""

    def __init__(self):
        self.reset()

    def reset(self):
        self.windows = []

    def decode(self, rec, t_start_s, t_end_s):
        self.windows.append((t_start_s, t_end_s))
        return BallState(100.0, 200.0, 0.0, 90.0, t_end_s)


class SpyPolicy:
    """Keeps the package duration and the horizon of every decision; raises the left flipper on the first."""

    def __init__(self):
        self.reset()

    def reset(self):
        self.calls = []

    def act(self, state, package_duration_s, horizon_s=None):
        self.calls.append((package_duration_s, horizon_s))
        return len(self.calls) == 1, False


class SlowActuator(NullActuator):
    """A send that takes 0.5 ms of the test's clock (as a serial write does)."""

    def __init__(self, clock):
        super().__init__()
        self.clock = clock

    def send(self, left, right):
        n = super().send(left, right)
        self.clock.now += 0.0005
        return n


class ClockedSource(Source):
    """Chunks (arrival s, events) of the test's clock; asked before a chunk's arrival, the loop waits for it."""

    name = "clocked"

    def __init__(self, clock, items):
        super().__init__()
        self.clock, self.items = clock, list(items)

    def __next__(self):
        if not self.items:
            raise StopIteration
        arrival, ev = self.items.pop(0)
        self.clock.now = max(self.clock.now, arrival)
        return Chunk(self._check(ev), arrival)


def on_events(t, p=None):
    t = np.asarray(t)
    return make_events(40 + np.arange(len(t)) % 50, 60 + np.arange(len(t)) % 40, t,
                       np.ones(len(t), int) if p is None else p)


def flat(pairs) -> list[float]:
    return [x for pair in pairs for x in pair]


#: packages of 500 events, whatever time they span
BY_COUNT = AECP(n_evt=500, dt_max_ms=10_000.0)
#: 500 ON events in 1 ms (t = 0, 2 .. 998 us), then 1,000 in the next 2 ms (1,000 .. 2,998), then 300 (3,000 .. 3,598)
CHUNKS = [(1.000, on_events(2 * np.arange(500))), (1.002, on_events(1000 + 2 * np.arange(1000))),
          (1.020, on_events(3000 + 2 * np.arange(300)))]


def loop_on(clock, chunks, a=0.004, b=2e-6, **kw):
    kw.setdefault("packer", BY_COUNT)
    loop = LiveLoop(StandInNetwork(clock, a, b), ClockedSource(clock, chunks), SlowActuator(clock), from_sim(),
                    latency_ms=LATENCY_MS, **kw)
    loop.decoder, loop.policy = SpyDecoder(), SpyPolicy()
    return loop


def test_merged_packages_by_hand(clock, tmp_path):
    """Steps cost 4 ms + 2 us per event. The warm-up (500, 500 and 8,000 events) ends at 30 ms.
    - Chunk 0 in hand at 1.000 s closes A (0 .. 999 us): stepped 1.000 -> 1.005 (late 5 ms), the left flipper
      sent by 1.0055.
    - Chunk 1, due at 1.002, is read at 1.0055. It closes B (998 .. 1,999) and C (1,998 .. 2,999). The stream
      reached B's end at 1.000 + 1,000 us = 1.001 (between the chunks, by camera time) and C's with chunk 1,
      at 1.002. Both wait, so they are merged: one step of 1,000 events over 2 steps, 1.0055 -> 1.0115, late
      9.5 ms from C's last event (1.002).
    - Chunk 2 (300 events) closes nothing. At the end of the stream they are flushed as D (2,998 .. 3,599):
      camera time 3,598 came 600 us after chunk 1, at 1.0026; stepped 1.020 -> 1.0246.
    Deadlines (the next close): A's is 1.001 and BC's is 1.0026, so both are missed; D has none."""
    out = tmp_path / "runs" / "first"  # made with its parents
    loop = loop_on(clock, CHUNKS, out=out)
    r = loop.run()
    warm, steps = loop.program.calls[:3], loop.program.calls[3:]
    assert warm == [(500, 0, 17.0), (500, 0, 1.0), (8000, 0, 1.0)]  # each from a reset network; a ball over 17
    assert steps == [(500, 0, 1.0), (1000, 1, 2.0), (300, 3, 1.0)]
    assert loop.cost_a == pytest.approx(0.004) and loop.cost_b == pytest.approx(2e-6)
    assert loop.closes == pytest.approx([1.0, 1.001, 1.002, 1.0026])
    recs = loop.records
    assert [(x.t_start_us, x.t_end_us, x.events, x.packages, x.close_index) for x in recs] == [
        (0, 999, 500, 1, 0), (998, 2999, 1000, 2, 2), (2998, 3599, 300, 1, 3)]
    assert [x.arrival_s for x in recs] == pytest.approx([1.0, 1.002, 1.0026])
    assert [x.close_s for x in recs] == pytest.approx([1.0, 1.002, 1.0026])
    assert [x.done_s for x in recs] == pytest.approx([1.005, 1.0115, 1.0246])
    assert recs[0].sent_s == pytest.approx(1.0055) and recs[1].sent_s is None and recs[2].sent_s is None
    assert [(x.left, x.right, x.seen, x.n_evt) for x in recs] == [(True, False, True, 500)] + [
        (False, False, True, 500)] * 2
    # the decoder's windows are the packages' own, in s; the horizon is the package, the latency and how late
    assert flat(loop.decoder.windows) == pytest.approx(flat([(0.0, 999e-6), (998e-6, 2999e-6), (2998e-6, 3599e-6)]))
    assert flat(loop.policy.calls) == pytest.approx(flat([(999e-6, 999e-6 + 0.005 + 0.005),
                                                          (2001e-6, 2001e-6 + 0.005 + 0.0095),
                                                          (601e-6, 601e-6 + 0.005 + 0.022)]))
    assert (r["packages_closed"], r["steps"], r["packages_merged"], r["packages_dropped"]) == (4, 3, 1, 0)
    assert (r["deadline_misses"], r["deadline_miss_fraction"]) == (2, 1.0)
    assert (r["events_in"], r["events_stepped"]) == (1800, 1800)
    assert r["latency_event_to_decision_ms"]["max"] == pytest.approx(22.0)
    assert r["latency_event_to_decision_ms"]["p50"] == pytest.approx(9.5)
    assert r["latency_event_to_command_ms"] == pytest.approx({"n": 1, "p50": 5.5, "p95": 5.5, "p99": 5.5, "max": 5.5})
    assert r["latency_close_to_decision_ms"]["p50"] == pytest.approx(9.5)
    assert r["commands"] == {"left": 1, "right": 0} and r["commands_sent"] == 1
    assert r["wall_s"] == pytest.approx(1.0246 - 0.030) and r["ended"] == "stream closed"
    assert r["package_growth"]["enabled"] is False and r["package_growth"]["steps_by_n_evt"] == {"500": 3}
    assert (r["source"], r["packaging"], r["behind_policy"], r["backend"]) == ("clocked", "AECP", "merge", "stand-in")
    rows = (out / "live_packages.csv").read_text().splitlines()
    assert rows[0].split(",")[5:10] == ["arrival_ms", "close_ms", "done_ms", "sent_ms", "left"]
    assert [row.split(",")[5:9] for row in rows[1:]] == [["0.0", "0.0", "5.0", "5.5"], ["2.0", "2.0", "11.5", ""],
                                                        ["2.6", "2.6", "24.6", ""]]


def test_dropped_packages_by_hand(clock):
    """The same stream, ``behind="drop"``: B and C wait together, so B is dropped (counted, its 500 events not
    stepped) and C alone is stepped, 1 step of 500 events, 1.0055 -> 1.0105; D follows as before."""
    loop = loop_on(clock, CHUNKS, behind="drop")
    r = loop.run()
    assert loop.program.calls[3:] == [(500, 0, 1.0), (500, 1, 1.0), (300, 2, 1.0)]
    assert [(x.t_start_us, x.t_end_us, x.events, x.packages) for x in loop.records] == [
        (0, 999, 500, 1), (1998, 2999, 500, 1), (2998, 3599, 300, 1)]
    assert [x.arrival_s for x in loop.records] == pytest.approx([1.0, 1.002, 1.0026])
    assert [x.done_s for x in loop.records] == pytest.approx([1.005, 1.0105, 1.0246])
    assert loop.policy.calls[1] == pytest.approx((1001e-6, 1001e-6 + 0.005 + 0.0085))
    assert (r["packages_closed"], r["steps"], r["packages_merged"], r["packages_dropped"]) == (4, 3, 0, 1)
    assert (r["events_in"], r["events_stepped"]) == (1800, 1300)


def test_the_papers_horizon_leaves_out_how_late_the_loop_is(clock):
    loop = loop_on(clock, CHUNKS, horizon="paper")
    loop.run()
    assert flat(loop.policy.calls) == pytest.approx(flat([(999e-6, 999e-6 + 0.005), (2001e-6, 2001e-6 + 0.005),
                                                          (601e-6, 601e-6 + 0.005)]))


def test_empty_packages_closed_by_time_arrive_when_the_last_of_them_closed(clock):
    """Packages of 500 events or 1 ms. A (0 .. 999 us) is stepped 1.000 -> 1.0052 (4.2 ms + 2 us per event), its
    command sent by 1.0057. An empty chunk then finds the camera at 998 + 5,700 us: five empty windows have
    ended (998 .. 5,998), the
    stream reached each end 1 ms after the last; they are merged into one step of 5 ms with no events, and
    arrive when the last of them closed (1.004999 s), not at an earlier close."""
    loop = loop_on(clock, [(1.000, on_events(2 * np.arange(500))), (1.004, on_events([]))], a=0.0042,
                   packer=AECP(n_evt=500, dt_max_ms=1.0))
    r = loop.run()
    assert loop.program.calls[3:] == [(500, 0, 1.0), (0, 1, 5.0)]
    assert loop.closes == pytest.approx([1.0, 1.000999, 1.001999, 1.002999, 1.003999, 1.004999])
    empty = loop.records[1]
    assert (empty.t_start_us, empty.t_end_us, empty.events, empty.packages) == (998, 5998, 0, 5)
    assert (empty.arrival_s, empty.close_s, empty.done_s) == pytest.approx((1.004999, 1.004999, 1.0099))
    assert loop.policy.calls[1] == pytest.approx((0.005, 0.005 + 0.005 + (1.0099 - 1.004999)))
    assert r["packages_merged"] == 4 and r["steps"] == 2


def test_empty_packages_dropped_leave_the_last_to_step(clock):
    """The same stream with ``behind="drop"``: four of the five empty windows are dropped, the last
    (4,998 .. 5,998 us) is stepped alone over 1 ms and arrives when it closed."""
    loop = loop_on(clock, [(1.000, on_events(2 * np.arange(500))), (1.004, on_events([]))], a=0.0042,
                   packer=AECP(n_evt=500, dt_max_ms=1.0), behind="drop")
    r = loop.run()
    assert loop.program.calls[3:] == [(500, 0, 1.0), (0, 1, 1.0)]
    last = loop.records[1]
    assert (last.t_start_us, last.t_end_us, last.events, last.packages) == (4998, 5998, 0, 1)
    assert (last.arrival_s, last.close_s) == pytest.approx((1.004999, 1.004999))
    assert (r["packages_dropped"], r["packages_merged"], r["steps"]) == (4, 0, 2)


class HeldSource(ClockedSource):
    """A ``ClockedSource`` that says when its next chunk has arrived already (``Source.ready``), as a DV
    stream's reader holding batches or a paced replay's due chunks do."""

    def ready(self):
        return bool(self.items) and self.items[0][0] <= self.clock.now


def test_a_loop_behind_takes_every_chunk_in_hand_and_merges_their_packages(clock):
    """Packages of 500 events or 1 ms; steps cost 4 ms + 2 us per event. Chunk 0 (500 events, 0 .. 998 us) at
    1.000 s closes A (0 .. 999) by count; stepped with its command sent by 1.0055. Chunks 1, 2 and 3 (100
    events each, 1,000 .. 1,990, 2,000 .. 2,990 and 3,000 .. 3,990 us) arrived at 1.001, 1.002 and 1.003:
    in hand, so all three are taken before the next step. The stream is complete to 3,990 us: B (998 ..
    1,998) and C (1,998 .. 2,998) closed, merged into one step of 200 events over 2 ms (arrival: the chunk
    with C's last event, 1.002); D (2,998 .. 3,991) is the flush. Each event lies in its package's window.
    Reading chunk 1 alone and running the clock on by the wall time from its arrival (1,990 + 4,500 us)
    had closed every window to 6,498 us, and chunks 2 and 3 came after their windows."""
    chunks = [(1.000, on_events(2 * np.arange(500)))] + [
        (1.000 + 0.001 * k, on_events(1000 * k + 10 * np.arange(100))) for k in (1, 2, 3)]
    loop = loop_on(clock, [], packer=AECP(n_evt=500, dt_max_ms=1.0))
    loop.source = HeldSource(clock, chunks)
    r = loop.run()
    assert loop.program.calls[3:] == [(500, 0, 1.0), (200, 1, 2.0), (100, 3, 1.0)]
    assert [(x.t_start_us, x.t_end_us, x.events, x.packages) for x in loop.records] == [
        (0, 999, 500, 1), (998, 2998, 200, 2), (2998, 3991, 100, 1)]
    assert [x.arrival_s for x in loop.records] == pytest.approx([1.0, 1.002, 1.003])
    assert (r["packages_merged"], r["events_late"], r["events_stepped"]) == (1, 0, 800)


def test_events_that_come_after_a_quiet_spell_closed_their_window_are_counted_and_hold_the_clock_back(clock):
    """Packages of 500 events or 1 ms; steps cost 4 ms + 2 us per event. A (0 .. 999 us) is stepped by
    1.0055. An empty chunk at 1.010 finds the camera at 998 + 10,000 us: ten empty windows (998 .. 10,998)
    close, merged. Chunk 2 at 1.011 brings 100 events of 5,000 .. 5,990 us, each later than the window it
    belonged to: stamped with the open window's start (10,998), counted, the most late 5,998 us. An empty
    chunk at 1.030 finds the camera at 5,990 + 19,000 - 5,998 = 18,992 us (held back by that 5,998): seven
    windows close (10,998 .. 17,998), the first holding the 100 late events, merged; without holding back
    the clock would have reached 24,990 and closed thirteen."""
    loop = loop_on(clock, [(1.000, on_events(2 * np.arange(500))), (1.010, on_events([])),
                           (1.011, on_events(5000 + 10 * np.arange(100))), (1.030, on_events([]))],
                   packer=AECP(n_evt=500, dt_max_ms=1.0))
    r = loop.run()
    assert [(x.t_start_us, x.t_end_us, x.events, x.packages) for x in loop.records] == [
        (0, 999, 500, 1), (998, 10998, 0, 10), (10998, 17998, 100, 7)]
    assert (r["events_late"], r["events_late_max_ms"], r["events_stepped"]) == (100, 5.998, 600)
    assert "late events: 100 came after their package had closed, up to 5.998 ms" in live.render_markdown(r)


def test_a_loop_warmed_before_its_source_is_given_warms_once_and_refuses_to_run_without_one(clock):
    """``snn-pinball live`` warms the loop up before it opens the stream (a live stream flows from then on):
    the run that follows steps the stream straight away, its warm-up not made again; without a source the
    run is refused, saying what to do."""
    loop = loop_on(clock, [])
    loop.source = None
    with pytest.raises(ValueError, match="needs a source: set loop.source after warm_up"):
        loop.run()
    loop.warm_up()
    assert loop.program.calls == [(500, 0, 17.0), (500, 0, 1.0), (8000, 0, 1.0)]
    loop.source = ClockedSource(clock, CHUNKS)
    loop.run()
    assert loop.program.calls[3:] == [(500, 0, 1.0), (1000, 1, 2.0), (300, 3, 1.0)]


def test_a_stall_counts_the_silence_not_the_loops_own_stepping(clock):
    """A step costs 0.3 s, the stall limit is 0.1 s. After the chunk at 1.0 s the loop steps and sends its
    command until 1.3015 s; an empty read at 1.35 s is 0.35 s after the data but only 0.0485 s of it silence
    the loop waited through; the one at 1.45 s is 0.1485 s of silence, so the run ends there, stalled, with
    its report."""
    loop = loop_on(clock, [(1.000, on_events(2 * np.arange(500))), (1.35, on_events([])), (1.45, on_events([])),
                           (1.5, on_events(1000 + np.arange(500)))], a=0.3, stall_s=0.1)
    r = loop.run()
    assert r["ended"] == "stream stalled for 0.1 s" and r["steps"] == 1 and r["events_in"] == 500


def test_the_time_limit_ends_the_run_with_its_report(clock):
    """``max_s`` 0.5: the chunk at 1.0 s is 0.97 s after the start (the warm-up ended at 30 ms): the run ends
    after stepping it."""
    loop = loop_on(clock, CHUNKS, max_s=0.5)
    r = loop.run()
    assert r["ended"] == "time limit 0.5 s" and r["steps"] == 1 and r["events_in"] == 500


def test_an_interrupt_from_the_keyboard_ends_the_run_with_its_report(clock, tmp_path):
    class Interrupted(ClockedSource):
        def __next__(self):
            if len(self.items) == 2:
                raise KeyboardInterrupt
            return super().__next__()

    loop = loop_on(clock, [], out=tmp_path)
    loop.source = Interrupted(clock, CHUNKS)
    r = loop.run()
    assert r["ended"] == "interrupted (Ctrl-C)" and r["steps"] == 1
    assert '"ended": "interrupted (Ctrl-C)"' in (tmp_path / "live_report.json").read_text()


def test_the_loop_hands_its_latency_and_re_arm_distance_to_the_policy(clock):
    loop = LiveLoop(StandInNetwork(clock, 0.0, 0.0), ClockedSource(clock, []), NullActuator(), from_sim(),
                    latency_ms=7.0, rearm_px=3.0)
    assert (loop.policy.latency_s, loop.policy.rearm_px) == (0.007, 3.0)


def test_packages_grow_from_the_first_chunks_on_rate_by_hand(clock):
    """Steps cost 1 ms + 1 us per event; the warm-up measures exactly that. Chunk 0: 380 events over 1,000 us
    (the first at 0, the second at 500), half of them ON, so the packaged (ON) rate is 190 / 1 ms = 190,000/s.
    At headroom 2, 500 events would need 2 x max(1.5 ms, 1 ms) x 190,000/s = 570, 1,000 need 760: the first
    count is 1,000. (Counting the OFF events too, or the span from the second event, the rate doubles and
    the count would be 4,000.)
    - Chunk 1 at 1.010 s: 1,810 ON events close two packages of 1,000 at once, merged (2,000 events,
      0 .. 2,811 us), stepped in 3 ms. The step's work is the 10 ms since the chunk before:
      10 ms x 2 / 2.811 ms = 7.1 times its window, so the count becomes the power-of-two multiple of 500 at or
      above 2,000 x 7.1: 16,000.
    - Chunk 2's 300 events close nothing at 16,000 and are flushed, recorded at the count they closed at."""
    t0 = np.concatenate([[0, 500], np.linspace(501, 1000, 378).astype(int)])
    on = (np.arange(380) % 2 == 0).astype(int)
    chunks = [(1.000, on_events(t0, on)), (1.010, on_events(1001 + np.arange(1810))),
              (1.030, on_events(3000 + np.arange(300)))]
    loop = loop_on(clock, chunks, a=0.001, b=1e-6, grow=True)
    r = loop.run()
    assert loop.cost_a == pytest.approx(0.001) and loop.cost_b == pytest.approx(1e-6)
    assert [(x.t_start_us, x.t_end_us, x.events, x.packages, x.n_evt) for x in loop.records] == [
        (0, 2811, 2000, 2, 1000), (2810, 3300, 300, 1, 16000)]
    g = r["package_growth"]
    assert (g["n_evt"], g["n_evt_max"], g["steps_by_n_evt"]) == (500, 16000, {"1000": 1, "16000": 1})
    assert r["events_in"] == 2490 and r["events_stepped"] == 2300  # the 190 OFF events are not packaged


def test_the_progress_bar_counts_packages_and_shows_the_load_at_once(clock, capsys):
    """The bar counts closed packages (A, then B and C: 3; the flushed D is not a close the bar waits on)
    and shows the load line at the first close, then at most four times a second (the run lasts 25 ms)."""
    loop = loop_on(clock, CHUNKS, progress=True)
    loop.run()
    last = capsys.readouterr().err.split("\r")[-1].strip()
    assert "live stand-in: 3pk " in last, last
    assert last.endswith(", 0.00 M ev/s, 0 merged, 0 missed, n_evt 500]"), last


def test_the_load_line_counts_each_decided_package_once(clock):
    """After the run every package but the last has its deadline: A (500 events, missed) and BC (1,000 events,
    two packages, missed); over 1 us of elapsed time that is 1,500 events per us. Asked again, the line counts
    nothing twice."""
    loop = loop_on(clock, CHUNKS)
    assert loop._load_line(1.0) == "0.00 M ev/s, 0 merged, 0 missed, n_evt 500"  # before the first package
    loop.run()
    want = "1500.00 M ev/s, 1 merged, 2 missed, n_evt 500"
    assert loop._load_line(1e-6) == want and loop._load_line(1e-6) == want
