"""The live loop: live event streams in, flipper commands out (issue: the physical demonstrator).

The acceptance test streams a recorded interactive game through dv-processing's NetworkWriter (a real
protocol peer, in its own process) into the live loop, with a UDP listener standing in for the ESP8266,
and checks every command that arrived against an offline replay of the very packages the loop stepped.
"""

from __future__ import annotations

import csv
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from closed_loop.actuators import (NullActuator, SerialActuator, TcpActuator, UdpActuator, decode, encode,
                                   make_actuator)
from closed_loop.decoder import LoopDecoder
import closed_loop.live as live
from closed_loop.live import LiveLoop
from closed_loop.loop import retime
from closed_loop.policy import StrikePolicy
from closed_loop.table_file import from_sim, load_table
from closed_loop.live_sources import open_source
from events.live import Chunk, FileSource, NetworkSource, Source
from events.packaging import AECP
from snn_graph.errors import InputError
from snn_graph.program import EVENT_DTYPE, make_events

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
SPINNING_DOT = DATA / "prophesee_gen3_spinning_dot_evt2.raw"
PEER = Path(__file__).with_name("dv_peer.py")
GAME_S = 6.0


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def game(tmp_path_factory):
    """A recorded interactive game: PinballSim through its display and camera, 6 s, the ball dropping
    onto the flippers (ground truth kept)."""
    from sim.pinball import PinballSim
    from sim.pipeline import record

    ev, gt = record(PinballSim("binary", seed=3), GAME_S)
    path = tmp_path_factory.mktemp("game") / "game.npy"
    np.save(path, ev)
    return path, ev, gt


@pytest.fixture(scope="module")
def program():
    from backends import compile
    from pinball_model import load_pinball

    return compile(load_pinball(), "torch")


class Listener:
    """A UDP (or TCP) server collecting what the actuator sends, optionally answering."""

    def __init__(self, kind="udp", port=0, reply=None):
        self.kind, self.reply, self.got, self.stop = kind, reply, [], threading.Event()
        if kind == "udp":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1", port))
        else:
            self.sock = socket.create_server(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        conn, buf = None, b""
        while not self.stop.is_set():
            try:
                if self.kind == "udp":
                    data, addr = self.sock.recvfrom(4096)
                    self.got.append((time.monotonic(), data))
                    if self.reply:
                        self.sock.sendto(self.reply(data), addr)
                    continue
                if conn is None:
                    conn, _ = self.sock.accept()
                    conn.settimeout(0.05)
                data = conn.recv(4096)
                if not data:
                    conn = None
                    continue
                buf += data
                *lines, buf = buf.split(b"\n")
                for line in lines:
                    self.got.append((time.monotonic(), line + b"\n"))
                    if self.reply:
                        conn.sendall(self.reply(line))
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:
                conn = None
        if conn is not None:
            conn.close()

    def commands(self):
        msgs = [decode(d) for _, d in self.got]
        return [m for m in msgs if m is not None and m["action"] != "PING"]

    def close(self):
        self.stop.set()
        self.thread.join(2)
        self.sock.close()


def ack(data: bytes) -> bytes:
    return b"ACK %d\n" % decode(data)["seq"]


def start_peer(path, port, *extra):
    proc = subprocess.Popen([sys.executable, str(PEER), str(path), str(port), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return proc


def warmed(program, actuator, table=None, **kw) -> LiveLoop:
    """A LiveLoop warmed up before its stream is opened, as ``snn-pinball live`` does: a DV stream flows from
    the moment the client connects, and the first warm-up of a fresh checkout compiles the engine (the clean
    clone's suite: the game's first 4.4 s were in hand before the loop's first step, stepped as one merged
    package, and no command was decided)."""
    loop = LiveLoop(program, None, actuator, table if table is not None else from_sim(), **kw)
    loop.warm_up()
    return loop


def offline_steps(on_events, rows, program, table):
    """Replay the packages the live loop stepped (from its live_packages.csv) through a fresh program,
    decoder and policy with the paper's horizon: the (left, right) the loop must have decided."""
    program.reset()
    decoder, policy = LoopDecoder(table.view), StrikePolicy(table.regime, table.size, table.policy_table(),
                                                            latency_s=0.005)
    out, pos = [], 0
    for r in rows:
        n = int(r["events"])
        pk = on_events[pos:pos + n]
        pos += n
        t0, t1 = int(r["t_start_us"]), int(r["t_end_us"])
        dur_s = (t1 - t0) / 1e6
        d = max(1, int(round(dur_s * 1000.0 / program.dt)))
        rec = program.step(retime(pk, t0, t1, program.t, d, program.dt), d * program.dt)
        state = decoder.decode(rec, t0 / 1e6, t1 / 1e6)
        out.append(policy.act(state, dur_s, horizon_s=dur_s + 0.005))
    return out, pos


# ------------------------------------------------------------------------------------------ acceptance

def test_game_streamed_over_the_dv_network_protocol_drives_a_udp_actuator(game, program, tmp_path):
    path, ev, gt = game
    port = free_port()
    board = Listener("udp", reply=ack)
    table = from_sim()
    # warmed before the peer starts: on a fresh checkout under load the compiling may outlast the peer's wait
    # for its client; the peer then has up to 30 s to listen
    loop = warmed(program, UdpActuator("127.0.0.1", board.port), table, horizon="paper", stall_s=5.0, max_s=60.0,
                  out=tmp_path)
    peer = start_peer(path, port)
    try:
        loop.source = NetworkSource("127.0.0.1", port, connect_timeout_s=30.0)
        report = loop.run()
        time.sleep(0.2)
    finally:
        board.close()
        peer.wait(10)
    assert report["ended"] == "stream closed"
    assert report["source_stats"]["events"] == len(ev), "every event of the game crossed the network"
    assert report["source_stats"]["dropped_events"] == 0 and report["source_stats"]["corrupt_chunks"] == 0
    cmds = board.commands()
    assert len(cmds) == report["commands_sent"] >= 2
    assert report["commands_dropped"] == 0 and report["acks"] == len(board.got)
    seqs = [m["seq"] for m in cmds]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert all(m["action"] == "UP" and m["hold_ms"] == 100 for m in cmds)

    # every command is the one an offline replay of the same packages decides
    with open(tmp_path / "live_packages.csv") as f:
        rows = list(csv.DictReader(f))
    on = ev[ev["p"] == 1]
    expected, used = offline_steps(on, rows, program, table)
    assert used == len(on), "the loop stepped every ON event exactly once"
    assert [(r["left"] == "True", r["right"] == "True") for r in rows] == expected
    want = [s for lr in expected for s, on_ in zip("LR", lr) if on_]
    assert [m["flipper"] for m in cmds] == want
    assert set(want) == {"L", "R"}, "this game brings the ball to both flippers"

    # and each names the flipper on the ball's side at a moment its decision can refer to: the policy predicts
    # the decoded ball (the package's spikes, from its start on, the network's state carried from the packages
    # before) over the package's span plus the paper's 5 ms, so the true ball must have been on that side
    # somewhere from 20 ms before the package's start to that horizon past its end. A package stepped alone
    # spans one window and the check is tight; a loaded machine merges packages the loop fell behind on, and
    # a merged package's longer horizon (the clean clone's suite: a right command on a merged package whose
    # last event saw the ball at x 90) widens its moments. Times are camera times: the packager's clock
    # follows the events' (in a quiet spell it runs on by the wall clock). A package without events (after
    # the game: the stream stays open until the client has every byte, and 1 s more) decides on the last
    # state decoded, and is judged only by the replay above
    judged = alone = 0
    for r in rows:
        if int(r["events"]) == 0:
            continue
        t0, t1 = int(r["t_start_us"]) / 1000.0, int(r["t_end_us"]) / 1000.0
        lo = int(np.searchsorted(gt["t_ms"], t0 - 20.0))
        hi = max(int(np.searchsorted(gt["t_ms"], t1 + (t1 - t0) + 5.0, side="right")), lo + 1)
        sides = set(np.where(gt["x"][lo:hi] < 128, "L", "R")) if lo < len(gt) else {"L" if gt["x"][-1] < 128 else "R"}
        for s, k in (("L", "left"), ("R", "right")):
            if r[k] == "True":
                judged += 1
                alone += r["packages"] == "1"
                assert s in sides, (s, t0, t1, r["packages"], gt["x"][lo:hi].min(), gt["x"][lo:hi].max())
    assert judged >= 2
    lat = report["latency_event_to_command_ms"]
    print(f"\nlive over DV network, {report['steps']} steps: event->command p50 {lat['p50']:.2f} ms, "
          f"p95 {lat['p95']:.2f}, p99 {lat['p99']:.2f}; deadline misses {report['deadline_misses']} of "
          f"{report['packages_closed']}; merged {report['packages_merged']}; ack rtt median "
          f"{report['ack_rtt_ms_median']:.2f} ms; {report['events_late']} late events; {judged} commands judged by "
          f"the ball, {alone} on packages stepped alone")
    saved = json.loads((tmp_path / "live_report.json").read_text())
    assert saved["commands_sent"] == report["commands_sent"] and (tmp_path / "live_report.md").is_file()


@pytest.mark.skipif(not SPINNING_DOT.is_file(), reason=f"{SPINNING_DOT} not found (../shared/data)")
def test_cli_runs_on_a_real_recording_in_real_time(tmp_path, capsys, monkeypatch):
    import closed_loop.live_sources as live_sources
    from snn_compile.pinball_cli import main

    order, warm, opener = [], LiveLoop.warm_up, live_sources.open_source
    monkeypatch.setattr(LiveLoop, "warm_up", lambda self: (order.append("warm up"), warm(self))[1])
    monkeypatch.setattr(live_sources, "open_source", lambda *a, **k: (order.append("open"), opener(*a, **k))[1])
    t0 = time.monotonic()
    rc = main(["live", "--events", str(SPINNING_DOT), "--realtime", "--speed", "0.077",
               "--table", str(ROOT / "tables" / "prophesee_spinning_dot.yaml"), "--out", str(tmp_path), "--quiet"])
    wall = time.monotonic() - t0
    assert rc == 0
    assert order == ["warm up", "open"], "warm before the stream is opened, and only then"
    r = json.loads((tmp_path / "live_report.json").read_text())
    out = capsys.readouterr().out
    assert "event -> decision: p50" in out and "deadline misses" in out
    assert r["ended"] == "stream closed" and r["source_stats"]["events"] == 539_481
    # paced: 50 ms of recording at x0.077 take 0.65 s of wall time
    assert r["wall_s"] >= 0.6 and wall >= 0.6
    # every package was decided; none holds more than the count packages grew to (4,000 on this machine: 90
    # packages of the 361,950 ON events)
    assert r["latency_event_to_decision_ms"]["n"] == r["steps"] > 0
    assert r["packages_closed"] >= r["events_stepped"] / r["package_growth"]["n_evt_max"]
    assert r["ball_seen_fraction"] > 0.9
    # packages that queued were merged, and the report says so: every ON event in the ROI was stepped
    assert r["packages_closed"] == r["steps"] + r["packages_merged"]
    print(f"\nspinning dot x0.077: {r['steps']} steps, event->decision p50 "
          f"{r['latency_event_to_decision_ms']['p50']:.2f} ms p99 {r['latency_event_to_decision_ms']['p99']:.2f}; "
          f"misses {r['deadline_misses']}/{r['packages_closed']}, merged {r['packages_merged']}")


# ------------------------------------------------------------------------------------------ faults

def test_actuator_down_counts_drops_and_the_loop_goes_on(game, program, tmp_path):
    path, ev, _ = game
    act = TcpActuator("127.0.0.1", free_port(), retry_s=0.2)  # nobody listens there: every connect is refused
    source = FileSource(path, realtime=False, sensor_size=(128, 128))
    report = LiveLoop(program, source, act, from_sim(), horizon="paper", out=tmp_path).run()
    decided = report["commands"]["left"] + report["commands"]["right"]
    assert decided >= 2 and report["steps"] > 100 and report["ended"] == "stream closed"
    assert report["commands_dropped"] == decided and report["commands_sent"] == 0
    assert len([w for w in report["warnings"] if "unreachable" in w]) == 1, "one warning, not one per command"
    assert json.loads((tmp_path / "live_report.json").read_text())["commands_dropped"] == report["commands_dropped"]


def test_udp_actuator_reconnects_when_the_board_comes_back():
    port = free_port(socket.SOCK_DGRAM)
    act = UdpActuator("127.0.0.1", port, retry_s=0.1)
    for _ in range(3):
        act.send(True, False)
        time.sleep(0.02)
        act.tick()
    assert act.dropped >= 1
    board = Listener("udp", port=port, reply=ack)
    try:
        time.sleep(0.15)
        deadline = time.monotonic() + 3
        while not board.commands() and time.monotonic() < deadline:
            act.send(False, True)
            time.sleep(0.05)
            act.tick()
        assert any(m["flipper"] == "R" for m in board.commands())
        assert any("reconnected" in w for w in act.warnings) and act.acks >= 1
    finally:
        board.close()
        act.close()


def test_tcp_actuator_survives_refusal_and_a_board_that_hangs_up():
    port = free_port()
    act = TcpActuator("127.0.0.1", port, retry_s=0.1)
    assert act.send(True, False) == 0 and act.dropped == 1  # refused: counted, no exception
    board = Listener("tcp", port=port, reply=ack)
    try:
        time.sleep(0.15)
        assert act.send(True, True) == 2
        deadline = time.monotonic() + 3
        while act.acks < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
            act.tick()
        assert [m["flipper"] for m in board.commands()] == ["L", "R"] and act.acks == 2
        assert len(act.ack_rtt_ms) == 2
    finally:
        board.close()
    time.sleep(0.1)
    for _ in range(5):  # the board is gone: the next sends fail, are counted, never raise
        act.tick()
        act.send(True, False)
        time.sleep(0.03)
    assert act.dropped >= 2
    act.close()


def test_an_ack_round_trip_is_measured_in_ms_from_its_own_command():
    """A board that answers each command 80 ms late: every round trip is at least 80 ms (and far below a
    second: not µs, not s), and the median the report gives is the middle one."""
    def late(data):
        time.sleep(0.08)
        return ack(data)

    board = Listener("udp", reply=late)
    act = UdpActuator("127.0.0.1", board.port)
    try:
        for _ in range(3):
            act.send(True, False)
            for _ in range(30):
                time.sleep(0.01)
                act.tick()
        rtt = sorted(act.ack_rtt_ms)  # the commands' and the keep-alive pings'
        assert act.acks == len(rtt) >= 3 and act.sent == 3, act.stats()
        assert all(80.0 <= r < 1000.0 for r in rtt), rtt
        assert act.stats()["ack_rtt_ms_median"] == rtt[len(rtt) // 2]
    finally:
        board.close()
        act.close()


def test_garbage_replies_are_counted_and_acks_still_count():
    replies = iter([b"\xff\xfe\x00", b"ACK x", b"", b"ACK 1\n"])
    board = Listener("udp", reply=lambda d: next(replies, b"ACK 9\n"))
    act = UdpActuator("127.0.0.1", board.port)
    try:
        for _ in range(4):
            act.send(True, False)
            time.sleep(0.05)
            act.tick()
        assert act.bad_replies == 3 and act.acks == 1 and act.sent == 4
    finally:
        board.close()
        act.close()


def test_stream_stalls_then_the_loop_ends_with_its_report(game, program, tmp_path):
    path, _ev, _ = game
    port = free_port()
    loop = warmed(program, NullActuator(), stall_s=1.0, out=tmp_path)
    peer = start_peer(path, port, "--stall-after-s", "1.0", "--stall-s", "6")
    try:
        loop.source = NetworkSource("127.0.0.1", port, connect_timeout_s=30.0)
        report = loop.run()
    finally:
        peer.kill()
        peer.wait(5)
    assert report["ended"] == "stream stalled for 1 s"
    assert report["steps"] > 10
    written = json.loads((tmp_path / "live_report.json").read_text())
    assert written["steps"] == report["steps"] and written["ended"] == report["ended"]
    with open(tmp_path / "live_packages.csv") as f:
        assert len(list(csv.DictReader(f))) == report["steps"]


@pytest.mark.parametrize("guard_s", [NetworkSource.guard_s, 0.6], ids=["guard-10ms", "guard-600ms"])
def test_a_slow_receiver_loses_nothing_of_a_dv_stream(tmp_path, monkeypatch, guard_s):
    """A receiver five times slower than the stream it reads (5 ms per 1 ms chunk): every event of the file
    arrives, in order and unchanged, although the stream has closed long before the receiver is through.
    (dv-processing's NetworkReader drops what it has buffered when the connection closes: read at the loop's
    pace, 4,425 of 3 s of this stream's 40,336 events came through.) With the guard thread that saves what the
    reader holds waking only every 0.6 s (a process starved of its cores, as under a busy test suite), too:
    the server keeps the connection open 1 s after the client's system has every byte (it waited 0.2 s after
    its last write, and a busy client lost 1,206 of a game's 126,696 events)."""
    from events.synthetic import crossings

    monkeypatch.setattr(NetworkSource, "guard_s", guard_s)

    ev, _ = crossings(45)
    ev = ev[ev["t"] < 1_500_000]
    path = tmp_path / "stream.npy"
    np.save(path, ev)
    port = free_port()
    peer = start_peer(path, port)
    try:
        source = NetworkSource("127.0.0.1", port)
        got, arrivals = [], []
        for chunk in source:
            if len(chunk.events):
                got.append(chunk.events)
                arrivals.append(chunk.arrival_s)
                time.sleep(0.005)
        finished = time.monotonic()
    finally:
        peer.wait(10)
    got = np.concatenate(got)
    assert len(got) == len(ev) == 19907 and source.stats.dropped_events == 0
    for k in ("x", "y", "t", "p"):
        np.testing.assert_array_equal(got[k], ev[k])
    # each chunk is stamped when it arrived, not when the slow receiver took it: the last arrived with the
    # stream (1.5 s of it), seconds before the receiver was through (about 5 s of 5 ms naps)
    assert finished - arrivals[-1] > 1.5


def test_a_stream_that_is_not_a_dv_stream_is_a_clear_error():
    port = free_port()
    peer = start_peer("-", port, "--garbage")
    try:
        time.sleep(0.3)
        with pytest.raises(InputError) as e:
            NetworkSource("127.0.0.1", port, connect_timeout_s=1.0)
        assert f"127.0.0.1:{port}" in str(e.value) and "Fix:" in str(e.value)
    finally:
        peer.kill()
        peer.wait(5)


def test_nothing_listening_is_a_clear_error():
    with pytest.raises(InputError, match="cannot connect to a DV event stream"):
        NetworkSource("127.0.0.1", free_port(), connect_timeout_s=0.3)


class ScriptedSource(Source):
    """Chunks from a list, for fault cases: arrays, or an exception to raise."""

    name = "scripted"

    def __init__(self, items):
        super().__init__()
        self.items = list(items)

    def _next(self):
        if not self.items:
            raise StopIteration
        item = self.items.pop(0)
        if isinstance(item, BaseException):
            raise item
        return item


class PacedSource(Source):
    """``n`` chunks of ``size`` (500) ON events each, chunk k due ``period_s`` x k after the first call and
    stamped with that time (as a reader thread stamps what it took); 500 close one AECP package of 500."""

    name = "paced"

    def __init__(self, n: int, period_s: float, size: int = 500):
        super().__init__()
        self.n, self.period_s, self.k, self.t0, self.size = n, period_s, 0, None, size

    def __next__(self):
        if self.t0 is None:
            self.t0 = time.monotonic()
        if self.k == self.n:
            raise StopIteration
        due = self.t0 + self.k * self.period_s
        if time.monotonic() < due:
            time.sleep(due - time.monotonic())
        rng = np.random.default_rng(self.k)
        n = self.size
        t = np.sort(rng.integers(0, int(self.period_s * 1e6), n)) + int(self.k * self.period_s * 1e6)
        ev = make_events(rng.integers(40, 90, n), rng.integers(40, 90, n), t, np.ones(n, int))
        self.k += 1
        return Chunk(self._check(ev), due)


class SlowProgram:
    """A program whose every step takes ``delay_s`` longer: a network too slow for its stream."""

    def __init__(self, program, delay_s: float):
        self._program, self.delay_s = program, delay_s

    def __getattr__(self, name):
        return getattr(self._program, name)

    def step(self, *args, **kwargs):
        time.sleep(self.delay_s)
        return self._program.step(*args, **kwargs)


#: packages of 500 events, whatever time they span: one per PacedSource chunk
BY_COUNT = AECP(n_evt=500, dt_max_ms=10_000.0)


def test_a_loop_that_keeps_up_misses_no_deadline(program):
    """Twelve packages closing 50 ms apart, each stepped in a few ms by the warm network: none is decided
    after the next one closed."""
    program.run(PacedSource(1, 0.05).__next__().events, 60.0)  # compiled and warm before the clock runs
    report = LiveLoop(program, PacedSource(12, 0.05), NullActuator(), from_sim(), packer=BY_COUNT).run()
    assert report["steps"] == report["packages_closed"] == 12 and report["events_stepped"] == 12 * 500
    assert report["deadline_misses"] == 0 and report["deadline_miss_fraction"] == 0.0


def test_every_package_decided_after_the_next_one_closed_is_a_miss(program, tmp_path):
    """Packages closing 10 ms apart and a network that takes 100 ms a step: while it steps one package the
    next closes, so every decided package that has a next one misses its deadline (the next package's
    close), and only the last has none to miss. The figures are in ms: each step's close -> decision is at
    least its 100 ms of sleep, and event -> decision (from the last event in hand) at least that; the package
    file writes the same wall times as ms from the first arrival."""
    report = LiveLoop(SlowProgram(program, 0.1), PacedSource(12, 0.01), NullActuator(), from_sim(),
                      packer=BY_COUNT, out=tmp_path).run()
    assert report["steps"] >= 2 and report["events_stepped"] == 12 * 500
    assert report["deadline_misses"] == report["steps"] - 1
    assert report["deadline_miss_fraction"] == 1.0
    close, event = report["latency_close_to_decision_ms"], report["latency_event_to_decision_ms"]
    assert close["n"] == event["n"] == report["steps"]
    assert 100.0 <= close["p50"] <= close["p99"] <= close["max"] < 10_000.0, close
    assert event["p50"] >= close["p50"] and event["max"] >= close["max"], (event, close)
    with open(tmp_path / "live_packages.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == report["steps"] and float(rows[0]["arrival_ms"]) == 0.0
    loop = sorted(float(r["done_ms"]) - float(r["close_ms"]) for r in rows)
    assert loop[0] >= 100.0 - 0.01 and abs(np.percentile(loop, 50) - close["p50"]) < 0.01
    missed = [r["missed"] == "True" for r in rows]
    assert sum(missed) == report["deadline_misses"] and all(
        float(r["done_ms"]) > float(r["deadline_ms"]) for r, m in zip(rows, missed) if m)


def test_the_package_count_rules_by_hand(program):
    """The growth rule's three parts with a cost model set by hand (headroom 2, n0 500, at most 64 x):
    the first count must last twice max(a + b n, the chunk's span) at the chunk's rate; a step that cost
    more than its window / 2 sets the count to the power of two at or above its events times the excess;
    one that cost under a quarter of that halves it, never below n0; the count never passes 64 x n0."""
    loop = LiveLoop(program, PacedSource(1, 0.01), NullActuator(), from_sim(), packer=BY_COUNT, grow=True)
    loop.cost_a, loop.cost_b = 0.0005, 1e-7  # 0.5 ms + 0.1 ms per 1,000 events
    cost = loop._growth()["step_cost_ms"]  # the report's figures, in ms
    assert cost["fixed"] == pytest.approx(0.5) and cost["per_1000_events"] == pytest.approx(0.1)
    # 1e6 events/s, a 1 ms chunk: 500 needs 2 * max(0.55, 1) ms * 1e6/s = 2,000 events, 1,000 needs 2,000
    assert loop._first_count(1e6, 0.001) == 2000
    assert loop._first_count(1e6, 0.0001) == 2000  # 2 * (0.5 + 0.2) ms * 1e6/s = 1,400 <= 2,000
    assert loop._first_count(1e4, 0.0001) == 500  # 2 * 0.55 ms * 1e4/s = 11 events
    assert loop._first_count(1e9, 0.001) == 32000  # nothing keeps up: the largest
    assert loop._next_count(2000, 2000, 0.003, 0.002) == 8000  # excess 3: 6,000 -> 8,000
    assert loop._next_count(8000, 8000, 0.001, 0.02) == 4000  # excess 0.1: halved
    assert loop._next_count(4000, 4000, 0.002, 0.01) == 4000  # excess 0.4: kept
    assert loop._next_count(500, 500, 0.0, 1.0) == 500  # never below n0
    assert loop._next_count(32000, 32000, 1.0, 0.001) == 32000  # never above 64 x n0
    assert loop._next_count(8000, 500, 0.003, 0.002) == 8000  # a short step after growth keeps the count
    assert loop._next_count(500, 1, 1.0, 0.001) == 2000  # one event that cost 2,000 x its window: far behind
    assert loop._next_count(2000, 0, 1.0, 0.001) == 2000  # an empty package says nothing
    assert loop._next_count(2000, 1000, 0.001, 0.0) == 2000  # nor does a package without a window
    assert loop._next_count(500, 500, 10.0, 0.001) == 32000  # far behind: the largest count at once
    loop.cost_b = 1e-6  # 0.5 ms + 1 ms per 1,000 events: the per-event part now decides
    # 3e5 events/s: 500 would need 2 * 1.0 ms * 3e5/s = 600 events; 1,000 needs 2 * 1.5 ms * 3e5/s = 900
    assert loop._first_count(3e5, 0.0001) == 1000


def test_the_growth_report_counts_the_steps_at_each_count(program):
    """``package_growth``: whether growth was on, the packer's own count, the largest count a step closed
    at and how many steps closed at each (records made here by hand; a record without a count, as CTI's,
    is left out)."""
    loop = LiveLoop(program, PacedSource(1, 0.01), NullActuator(), from_sim(), packer=BY_COUNT, grow=True)
    for k, n in enumerate([500, 2000, 2000, 8000, None, 2000]):
        loop.records.append(live.PackageRecord(k, 0, 1, 10, 1, 0.0, 0.0, 0.001, None, False, False, True, k, n_evt=n))
    g = loop._growth()
    assert (g["enabled"], g["n_evt"], g["n_evt_max"]) == (True, 500, 8000)
    assert g["steps_by_n_evt"] == {"500": 1, "2000": 3, "8000": 1}


def test_the_load_line_without_a_count_and_with_merges(program):
    """Packaging without a count (CTI) leaves the count out of the load line; a source whose every chunk
    closes two packages has every step merged, and the line counts them as the report does."""
    from events.packaging import CTI

    assert LiveLoop(program, PacedSource(1, 0.01), NullActuator(), from_sim(),
                    packer=CTI(10.0))._load_line(1.0) == "0.00 M ev/s, 0 merged, 0 missed"
    loop = LiveLoop(program, PacedSource(6, 0.01, size=1000), NullActuator(), from_sim(), packer=BY_COUNT)
    report = loop.run()
    last = loop.records[-1]
    assert report["packages_merged"] >= 5
    assert f", {report['packages_merged'] - (last.packages - 1)} merged, " in loop._load_line(1.0)


class CostlyProgram(SlowProgram):
    """A stand-in whose step takes 1 ms plus 0.5 µs per event, and that keeps what each step got (the
    network itself steps no events, so its own cost is the same for every package)."""

    def __init__(self, program):
        super().__init__(program, 0.0)
        self.calls = []

    def step(self, events, duration_ms=None):
        self.calls.append((events.copy(), self._program.t, duration_ms))
        time.sleep(0.001 + 0.5e-6 * len(events))
        return self._program.step(events[:0], duration_ms)


def test_the_warm_up_steps_made_up_packages_and_measures_their_cost(program):
    """Before the stream the loop steps a ball (n0 ON events within 4 px of the 128 px input's centre over 17
    steps, 16.7 ms), then n0 and 16 n0 random ON events each over one step of the network, and fits a + b n
    to the last two: a stand-in that costs 1 ms + 0.5 µs per event (plus the network's own, the same for
    each) reads as that."""
    stand_in = CostlyProgram(program)
    loop = LiveLoop(stand_in, PacedSource(1, 0.01), NullActuator(), from_sim(), packer=BY_COUNT, grow=True)
    loop.warm_up()
    assert [len(ev) for ev, _, _ in stand_in.calls] == [500, 500, 8000]
    ball, *timed = stand_in.calls
    assert ball[1] == 0 and ball[2] == 17 * program.dt and (ball[0]["p"] == 1).all()
    assert (abs(ball[0]["x"].astype(int) - 64) <= 4).all() and (abs(ball[0]["y"].astype(int) - 64) <= 4).all()
    assert (ball[0]["t"] // 1000 <= 16).all() and len(np.unique(ball[0]["t"] // 1000)) == 17
    for ev, t, duration in timed:
        assert duration == program.dt and (ev["p"] == 1).all() and t == 0  # one step, from a reset program
        assert (ev["t"] // 1000 == 0).all() and len(np.unique(ev["y"])) > 50 and len(np.unique(ev["x"])) > 50
    import numba

    # the network's own per-event cost is in b too: tens of ns compiled, microseconds in plain Python (the
    # mutation runs turn numba's JIT off)
    assert 0.3e-6 < loop.cost_b < (30e-6 if numba.config.DISABLE_JIT else 3e-6), loop.cost_b
    assert 0.5e-3 < loop.cost_a < 1.0, loop.cost_a


def test_the_warm_up_ball_is_one_the_decoder_sees(program):
    """The warm-up's first package, on the sP network itself, is decoded as a ball at the input's centre, so
    the decoder's cluster code (compiled on first use) has run before the stream starts."""
    loop = LiveLoop(program, None, NullActuator(), from_sim())
    seen, decode = [], loop.decoder.decode
    loop.decoder.decode = lambda rec, t0, t1: seen.append(decode(rec, t0, t1)) or seen[-1]
    loop.warm_up()
    assert seen[0] is not None and abs(seen[0].x - 64) < 2 and abs(seen[0].y - 64) < 2, seen[0]


def test_packages_grow_until_a_slow_network_keeps_up(program, tmp_path):
    """400,000 ON events/s in 20 ms chunks and a network that takes 10 ms more a step: packages of 500
    (1.25 ms) all miss; grown, a package lasts at least twice the chunk gap (16,000 events, 40 ms), every
    event is still stepped, at most the first steps miss, and the report and the package file say which
    count each step closed at."""
    def run(grow, out=None):
        return LiveLoop(SlowProgram(program, 0.01), PacedSource(30, 0.02, size=8000), NullActuator(), from_sim(),
                        packer=BY_COUNT, grow=grow, out=out).run()

    fixed = run(False)
    assert fixed["events_stepped"] == 30 * 8000 and fixed["package_growth"]["enabled"] is False
    assert fixed["deadline_miss_fraction"] > 0.9, fixed["deadline_misses"]
    grown = run(True, tmp_path)
    g = grown["package_growth"]
    assert grown["events_stepped"] == 30 * 8000 and g["enabled"] and g["n_evt"] == 500
    assert g["n_evt_max"] >= 16000 and sum(g["steps_by_n_evt"].values()) == grown["steps"]
    assert grown["deadline_misses"] <= 2 < grown["steps"] - 2, (grown["deadline_misses"], grown["steps"])
    with open(tmp_path / "live_packages.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert max(int(r["n_evt"]) for r in rows) == g["n_evt_max"]
    assert all(int(r["events"]) == int(r["n_evt"]) * int(r["packages"]) for r in rows[:-1])
    assert "packages grew under load: 500 -> up to" in (tmp_path / "live_report.md").read_text()


def test_corrupt_chunks_are_counted_and_skipped(game, program):
    _path, ev, _ = game
    good = ev[:4000]
    bad_xy = good[:50].copy()
    bad_xy["x"] = 500  # off the 128 x 128 sensor
    back = good[:30].copy()  # older than what was delivered: out of order
    items = [good[:2000], bad_xy, back, good[2000:4000]]
    src = ScriptedSource(items)
    report = LiveLoop(program, src, NullActuator(), from_sim()).run()
    assert report["source_stats"]["dropped_events"] == 80
    assert report["source_stats"]["events"] == 4000 and report["events_stepped"] == int((good["p"] == 1).sum())


def test_a_network_slower_than_the_stall_limit_is_not_a_stalled_stream(program):
    """The stall rule counts the time the loop waits on a silent source, not the time it spends stepping:
    a network that takes 0.3 s a step behind a stall limit of 0.1 s, and a source that delivers at once
    (then an empty read, then the rest), steps every event and ends when the stream closes."""
    rng = np.random.default_rng(5)
    t = np.sort(rng.integers(0, 40_000, 2000))
    ev = make_events(rng.integers(40, 90, 2000), rng.integers(40, 90, 2000), t, np.ones(2000, int))
    src = ScriptedSource([ev[:1000], ev[:0], ev[1000:]])
    report = LiveLoop(SlowProgram(program, 0.3), src, NullActuator(), from_sim(), packer=BY_COUNT,
                      stall_s=0.1).run()
    assert report["ended"] == "stream closed", report["ended"]
    assert report["events_in"] == report["events_stepped"] == 2000
    assert report["packages_closed"] == 4 == report["steps"] + report["packages_merged"]  # busy: merged


def test_ctrl_c_writes_the_report_of_what_ran(game, program, tmp_path):
    _path, ev, _ = game
    chunks = [ev[i:i + 500] for i in range(0, 20000, 500)]
    src = ScriptedSource([*chunks, KeyboardInterrupt(), ev[20000:21000]])
    report = LiveLoop(program, src, NullActuator(), from_sim(), out=tmp_path).run()
    assert report["ended"] == "interrupted (Ctrl-C)" and report["steps"] > 5
    assert report["source_stats"]["events"] == 20000
    assert json.loads((tmp_path / "live_report.json").read_text())["ended"] == "interrupted (Ctrl-C)"


def test_merging_keeps_every_event_and_drop_counts_what_it_skips(game, program):
    """Fed as fast as read, the loop is behind all the time: merge steps every event, drop says how many
    packages it skipped; neither falls behind silently."""
    path, ev, _ = game
    n_on = int((ev["p"] == 1).sum())
    merged = LiveLoop(program, FileSource(path, realtime=False, chunk_us=50_000, sensor_size=(128, 128)),
                      NullActuator(), from_sim(), behind="merge").run()
    assert merged["events_stepped"] == n_on and merged["packages_merged"] > 0
    assert merged["packages_closed"] == merged["steps"] + merged["packages_merged"]
    dropped = LiveLoop(program, FileSource(path, realtime=False, chunk_us=50_000, sensor_size=(128, 128)),
                       NullActuator(), from_sim(), behind="drop").run()
    assert dropped["packages_dropped"] > 0 and dropped["events_stepped"] < n_on
    assert dropped["packages_closed"] == dropped["steps"] + dropped["packages_dropped"]


def test_sim_source_plays_the_simulated_table_through_the_live_loop(program):
    act = make_actuator("sim")
    src = open_source("sim", actuator=act, speed=4.0, n_episodes=1, max_s=8.0)
    report = LiveLoop(program, src, act, from_sim(), max_s=30.0).run()
    # every command reaches the table at its next frame, except those of the packages stepped after the
    # game's last frame (the final flush: at most one package, two flippers)
    sent, acted = report["commands_sent"], report["game"]["actions"]
    assert report["steps"] > 50 and 0 < acted <= sent <= acted + 2


def test_the_sim_source_is_ready_once_its_next_frame_is_due():
    """The simulated table's frames are due every 1 / (60 x speed) s from its start: after the first frame,
    the second is due 2 / 60 s after the start, and ready then; played as fast as it goes, never behind."""
    act = make_actuator("sim")
    src = open_source("sim", actuator=act, n_episodes=1, max_s=1.0)
    assert not src.ready()
    while src.game.frame < 1:
        next(src)
    due = src._start + 2 / 60
    assert src.ready() == (time.monotonic() >= due)
    time.sleep(max(due - time.monotonic(), 0) + 0.001)
    assert src.ready()
    fast = open_source("sim", actuator=make_actuator("sim"), realtime=False, n_episodes=1, max_s=1.0)
    next(fast)
    assert not fast.ready()


# ------------------------------------------------------------------------------------------ parts

def test_wire_protocol_round_trips_and_refuses_garbage():
    assert encode(7, "L", "UP", 100) == b"SNN1 7 L UP 100\n"
    assert encode(2 ** 32 + 3, None, "PING") == b"SNN1 3 PING\n"
    assert decode(b"SNN1 8 R DOWN\n") == {"seq": 8, "flipper": "R", "action": "DOWN", "hold_ms": None}
    for bad in (b"", b"SNN2 1 L UP", b"SNN1 x L UP", b"SNN1 1 X UP", b"SNN1 1 L SIDEWAYS", b"SNN1 1 L UP ten",
                b"\xff\xfe", b"SNN1 1 PING extra", b"SNN1 4294967296 L UP", b"SNN1 1 L UP 99999"):
        assert decode(bad) is None, bad
    with pytest.raises(ValueError):
        encode(1, "M", "UP")


def test_serial_actuator_writes_protocol_lines():
    act = SerialActuator("loop://", 115200)
    act.send(False, True)
    port = act.port
    assert isinstance(port, serial.SerialBase)  # pyserial's own loopback port
    data = port.read(100)
    assert data == b"SNN1 0 R UP 100\n"
    port.write(b"ACK 0\n")
    act.tick()
    assert act.acks == 1 and act.stats()["actuator"] == "serial://loop://"
    act.close()


def test_a_read_with_nothing_yet_is_an_empty_chunk_of_events():
    """A source with nothing to give yet yields a chunk of no events that is still an event array
    (x, y, t, p), stamped with the time it was read."""
    class Quiet(Source):
        def _next(self):
            return None

    before = time.monotonic()
    chunk = next(Quiet())
    assert len(chunk.events) == 0 and chunk.events.dtype == EVENT_DTYPE
    assert before <= chunk.arrival_s <= time.monotonic()


def test_sequence_numbers_wrap_at_32_bits_and_the_pending_acks_stay_bounded():
    """The wire protocol's seq is a 32-bit counter (2**32 - 1 is followed by 0), and the send times kept
    for round trips are bounded: a board that never answers does not grow them past 4,096 (the oldest go)."""
    act = NullActuator()
    act.seq = 2**32 - 1
    act.send(True, False)
    assert act.seq == 0
    board = Listener("udp")  # takes every command, answers none
    udp = UdpActuator("127.0.0.1", board.port)
    try:
        for _ in range(2100):
            udp.send(True, True)
        assert len(udp._sent_at) == 4096 and min(udp._sent_at) == 4200 - 4096
    finally:
        board.close()
        udp.close()


def test_each_actuator_spec_becomes_the_actuator_it_names():
    """serial://PORT?baud=N opens PORT at N baud (115200 when not said), udp:// and tcp:// their own
    socket kinds at that host and port, each holding the flipper for the hold_ms it was given."""
    s = make_actuator("serial:///dev/ttyFAKE0?baud=9600", hold_ms=40.0)
    assert type(s) is SerialActuator and (s.url, s.baud, s.hold_ms) == ("/dev/ttyFAKE0", 9600, 40.0)
    assert make_actuator("serial:///dev/ttyFAKE0").baud == 115200
    u, t = make_actuator("udp://127.0.0.1:9", hold_ms=30.0), make_actuator("tcp://127.0.0.1:9", hold_ms=20.0)
    try:
        assert type(u) is UdpActuator and (u.host, u.port, u.hold_ms) == ("127.0.0.1", 9, 30.0)
        assert type(t) is TcpActuator and (t.host, t.port, t.hold_ms) == ("127.0.0.1", 9, 20.0)
    finally:
        u.close()
        t.close()


@pytest.mark.parametrize("spec, fix", [("udp://host", "needs a host and a port"), ("ftp://x:1", "unknown actuator"),
                                       ("serial://", "names no serial port"), ("tcp://:80", "host and a port")])
def test_bad_actuator_spec_is_a_clear_error(spec, fix):
    with pytest.raises(InputError, match=fix):
        make_actuator(spec)


def test_sim_table_file_is_the_simulated_tables_own(tmp_path):
    committed = load_table(ROOT / "tables" / "pinballsim.yaml")
    assert committed == from_sim()
    back = load_table(from_sim(size=7).save(tmp_path / "t.yaml"))
    assert back == from_sim(size=7)
    pt = committed.policy_table()
    # the simulated flippers, scaled to input px: left pivot at (64, 420) game px -> (32, 82)
    assert pt.left.pivot == (32.0, 82.0) and pt.ball_radius == 7.5


@pytest.mark.parametrize("text, what", [
    ("sensor: [128, 128]\nroi: [0, 0, 128, 128]\nball_radius: 5\nflippers: {}\nspeed: 3\n", "unknown key"),
    ("sensor: [640, 480]\nroi: [500, 0, 256, 256]\nball_radius: 5\nflippers: {}\n", "does not lie on"),
    ("sensor: [128, 128]\nroi: [0, 0, 128, 128]\nball_radius: 5\nflippers: {left: {}}\n", "exactly 'left'"),
    ("sensor: [128, 128]\nroi: [0, 0, 128, 128]\nball_radius: 5\nflippers:\n  left: {pivot: [300, 1], length: 2,"
     " lowered_deg: 1, raised_deg: 2}\n  right: {pivot: [3, 1], length: 2, lowered_deg: 1, raised_deg: 2}\n",
     "lies outside"),
    ("sensor: [128, 128]\nroi: [0, 0, 128, 128]\nball_radius: -1\nflippers: {}\n", "ball_radius must be"),
    ("sensor: [128, 128\nroi: [0, 0]\n", "not valid YAML"),
    ("sensor: [128, 128]\n", "missing key 'roi'"),
])
def test_bad_table_files_say_what_and_how(tmp_path, text, what):
    p = tmp_path / "TABLE.yaml"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        load_table(p)
    assert what in str(e.value) and str(p) in str(e.value) and "Fix:" in str(e.value)


def test_table_of_another_sensor_is_refused_before_running(tmp_path, capsys):
    from snn_compile.pinball_cli import main

    if not SPINNING_DOT.is_file():
        pytest.skip("spinning-dot recording not found")
    assert main(["live", "--events", str(SPINNING_DOT), "--quiet"]) == 2  # default table: 128 x 128
    assert "640x480" in capsys.readouterr().err


def test_calibrate_draws_the_table_over_a_recording(tmp_path, game):
    from snn_compile.pinball_cli import main

    path, _ev, _ = game
    table = from_sim().save(tmp_path / "t.yaml")
    assert main(["calibrate", "--events", str(path), "--table", str(table), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 10_000


def test_file_source_paces_by_the_wall_clock_and_stretches_time(game):
    _path, ev, _ = game
    part = ev[ev["t"] < 300_000]
    src = FileSource(None, realtime=True, speed=2.0, events=part, sensor_size=(128, 128))
    t0 = time.monotonic()
    chunks = [c for c in src if len(c.events)]
    wall = time.monotonic() - t0
    got = np.concatenate([c.events for c in chunks])
    assert len(got) == len(part) and wall >= 0.13  # paced: 0.3 s of recording at x2 take 0.15 s
    # times stretched by 1/2: the stream's clock is the wall clock
    assert np.array_equal(got["t"] - part["t"][0], np.rint((part["t"] - part["t"][0]) / 2.0).astype(np.int64))
    arr = np.array([c.arrival_s for c in chunks])
    assert np.all(np.diff(arr) >= 0)


# ------------------------------------------------------------------------------------------ properties

def test_any_bytes_decode_to_a_valid_message_or_none():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    messages = st.builds(lambda seq, f, a, h: encode(seq, f, a, h), st.integers(0, 2 ** 32 - 1),
                         st.sampled_from(["L", "R"]), st.sampled_from(["UP", "DOWN"]), st.integers(0, 9999))

    @settings(max_examples=400, deadline=None, derandomize=True, database=None)
    @given(st.one_of(st.binary(max_size=70), messages, st.text(max_size=30).map(str.encode)))
    def check(data):
        m = decode(data)
        if m is None:
            return
        assert 0 <= m["seq"] < 2 ** 32 and (m["hold_ms"] is None or 0 <= m["hold_ms"] <= 9999)
        assert m["action"] in ("UP", "DOWN", "PING") and m["flipper"] in ("L", "R", None)
        # what decodes, encodes back to the same message (up to spacing and the hold of a DOWN)
        again = decode(encode(m["seq"], m["flipper"], m["action"], m["hold_ms"]))
        assert again is not None and again["flipper"] == m["flipper"] and again["action"] == m["action"]

    check()


def test_any_chunk_is_cut_to_what_lies_on_the_sensor_in_time_order():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    col = st.lists(st.tuples(st.integers(-5, 140), st.integers(-5, 140), st.integers(0, 2000), st.integers(0, 1)),
                   max_size=60)

    @settings(max_examples=200, deadline=None, derandomize=True, database=None)
    @given(st.lists(col, min_size=1, max_size=5))
    def check(chunks):
        src = ScriptedSource([make_events(*map(np.array, zip(*c))) if c else make_events([], [], [], [])
                              for c in chunks])
        got = [ch.events for ch in src if len(ch.events)]
        allev = np.concatenate(got) if got else make_events([], [], [], [])
        n_in = sum(len(c) for c in chunks)
        assert src.stats.events + src.stats.dropped_events == n_in and src.stats.events == len(allev)
        if len(allev):
            assert allev["x"].min() >= 0 and allev["x"].max() < 128 and allev["y"].max() < 128
            assert np.all(np.diff(allev["t"]) >= 0)

    check()


def test_the_load_line_counts_what_the_report_counts(program):
    """The progress bar's line while the loop runs: events stepped per second, packages merged and
    deadlines missed so far, over the steps whose next close is known (all but the last, at the end),
    and the package count; a network too slow for its stream misses, and the line says how often."""
    loop = LiveLoop(SlowProgram(program, 0.05), PacedSource(8, 0.01), NullActuator(), from_sim(), packer=BY_COUNT)
    report = loop.run()
    last = loop.records[-1]
    assert report["deadline_misses"] >= 2
    assert loop._load_line(0.001) == (f"{(report['events_stepped'] - last.events) / 0.001 / 1e6:.2f} M ev/s, "
                                    f"{report['packages_merged'] - (last.packages - 1)} merged, "
                                    f"{report['deadline_misses']} missed, n_evt 500")


def test_a_paced_replay_read_late_stamps_each_chunk_with_its_due_time():
    """A replay's chunk k is due one chunk after chunk k - 1; a loop that asks late (busy stepping) gets the
    chunks it missed at once, each stamped with the time it was due, as a sensor's events wait in its
    driver's buffer, so that their latency and deadline count the wait."""
    from events.live import FileSource

    n = 100
    ev = make_events(np.arange(n) % 64, np.zeros(n, int), np.arange(n) * 100, np.ones(n, int))  # 10 ms
    src = FileSource("replay", realtime=True, speed=1.0, chunk_us=1000, events=ev, sensor_size=(64, 1))
    first = next(src)
    assert len(first.events) == 10
    time.sleep(0.02)
    asked = time.monotonic()
    late = [next(src) for _ in range(5)]
    assert time.monotonic() - asked < 0.005  # overdue: handed over at once
    for k, c in enumerate(late, start=1):
        assert len(c.events) == 10
        assert c.arrival_s == pytest.approx(first.arrival_s + k * 1e-3, abs=2e-4)
