"""The flipper actuators, part by part: the wire protocol's exact bytes, the retry rule, each transport's
faults and the words a user reads about them (closed_loop/actuators.py; firmware/README.md is the board's
side of the protocol). The live loop's tests drive the actuators end to end; these pin what a board, a
cable or a user would see go wrong."""

from __future__ import annotations

import socket
import threading
import time
from importlib.metadata import version

import pytest

import closed_loop.actuators as actuators
from closed_loop.actuators import (Actuator, NullActuator, SerialActuator, SimActuator, TcpActuator, UdpActuator,
                                   decode, encode, make_actuator)
from snn_graph.errors import InputError

FIX = "use sim, none, udp://HOST:PORT, tcp://HOST:PORT or serial:///dev/ttyUSB0?baud=115200"


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Clock:
    """A monotonic clock the test moves by hand (the actuators read ``time.monotonic``)."""

    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


class Flaky(Actuator):
    """A transport whose connection attempts fail while ``up`` is False; counts attempts and writes."""

    kind = "flaky"

    def __init__(self, **kw):
        super().__init__(**kw)
        self.up, self.attempts, self.written = False, 0, []
        self.write_error = None

    def _connect(self):
        self.attempts += 1
        if not self.up:
            raise ConnectionRefusedError("board off")

    def _write(self, data):
        if self.write_error is not None:
            raise self.write_error
        self.written.append(data)


# ------------------------------------------------------------------------------------------ the wire

def test_the_protocol_bytes_of_each_message_by_the_firmware_readme():
    """firmware/README.md: ``SNN1 <seq> <L|R> UP <hold_ms>``, ``SNN1 <seq> <L|R> DOWN``, ``SNN1 <seq> PING``,
    one line each; an UP without a hold is the bare command (the board's default hold)."""
    assert encode(3, "L", "DOWN") == b"SNN1 3 L DOWN\n"
    assert encode(3, "R", "UP", None) == b"SNN1 3 R UP\n"
    assert encode(4, "R", "UP", 99.6) == b"SNN1 4 R UP 100\n"
    assert decode(b"SNN1 5 PING\n") == {"seq": 5, "flipper": None, "action": "PING", "hold_ms": None}
    assert decode(b"SNN1 6 L UP\n") == {"seq": 6, "flipper": "L", "action": "UP", "hold_ms": None}


def test_a_hold_of_four_digits_is_the_longest_the_board_takes():
    assert decode(b"SNN1 1 L UP 9999")["hold_ms"] == 9999
    assert decode(b"SNN1 1 L UP 1000")["hold_ms"] == 1000
    assert decode(b"SNN1 1 L UP 10000") is None


def test_the_simulated_tables_flippers_take_each_raised_flipper_once():
    sim = SimActuator(hold_ms=50.0)
    assert sim.connected and sim.take() == (False, False)
    assert sim.send(True, False) == 1 and sim.sent == 1
    assert sim.take() == (True, False)
    assert sim.take() == (False, False), "a command is taken once"
    sim.send(False, True)
    sim.send(True, False)
    assert sim.take() == (True, True)
    sim.tick()  # keep-alives and DOWNs raise nothing
    sim._message("L", "DOWN", None)
    assert sim.take() == (False, False)


# ------------------------------------------------------------------------------------------ faults

def test_a_link_that_is_down_is_retried_once_retry_s_has_passed_and_not_before(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(actuators.time, "monotonic", clock)
    act = Flaky(retry_s=1.0)
    assert act.send(True, False) == 0 and act.attempts == 1 and act.dropped == 1
    clock.now += 0.999
    act.send(True, False)
    assert act.attempts == 1, "retried before retry_s"
    clock.now += 0.001  # exactly retry_s after the failure
    act.up = True
    assert act.send(True, False) == 1 and act.attempts == 2
    assert act.send(False, True) == 1 and act.attempts == 2, "a connected link is not connected again"
    assert (act.sent, act.dropped) == (2, 2)
    assert act.warnings[-1] == "actuator flaky: reconnected"


def test_a_failed_write_is_a_drop_that_names_its_error_on_stderr(capsys):
    act = Flaky()
    act.up = True
    act.write_error = BrokenPipeError("the cable is out")
    assert act.send(True, True) == 0
    assert (act.sent, act.dropped) == (0, 2), "the second command waits for the retry, dropped too"
    err = capsys.readouterr().err
    assert err.startswith("snn-pinball live: warning: actuator flaky unreachable (the cable is out)")
    assert "retried every 1 s" in err and act.warnings == [err.strip().removeprefix("snn-pinball live: warning: ")]


def test_a_refused_datagram_takes_the_udp_link_down_saying_so():
    act = UdpActuator("127.0.0.1", free_port(socket.SOCK_DGRAM))  # nothing listens: the kernel refuses
    try:
        act.send(True, False)
        deadline = time.monotonic() + 2.0
        while act.connected and time.monotonic() < deadline:
            act.tick()
            time.sleep(0.01)
        assert not act.connected and "refused" in act.warnings[0].lower()
    finally:
        act.close()


def test_a_tcp_board_that_resets_or_hangs_up_is_named_in_the_warning():
    srv = socket.create_server(("127.0.0.1", 0))
    act = TcpActuator("127.0.0.1", srv.getsockname()[1])
    try:
        act.send(True, False)
        conn, _ = srv.accept()
        assert conn.recv(100) == b"SNN1 0 L UP 100\n"  # read, so the close is a FIN, not a reset
        conn.close()  # an orderly close: the board hung up
        deadline = time.monotonic() + 2.0
        while act.connected and time.monotonic() < deadline:
            act.tick()
            time.sleep(0.01)
        assert "connection closed by the board" in act.warnings[0]
        act._down_since -= act.retry_s  # retry now
        act.send(True, False)
        conn, _ = srv.accept()
        conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
        conn.close()  # linger 0: a reset
        time.sleep(0.05)
        deadline = time.monotonic() + 2.0
        while act.connected and time.monotonic() < deadline:
            act.tick()
            time.sleep(0.01)
        assert any("reset" in w.lower() for w in act.warnings[1:]), act.warnings
    finally:
        act.close()
        srv.close()


def test_a_tcp_board_that_never_accepts_costs_the_connect_timeout_not_the_loop():
    """A board whose accept queue is full drops the SYN: the connection attempt gives up after
    ``timeout_s`` (0.2 s) and the command is dropped, instead of the loop waiting on the kernel."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(0)
    filler = socket.create_connection(srv.getsockname())  # the one pending connection the queue holds
    act = TcpActuator("127.0.0.1", srv.getsockname()[1])
    result = []
    t = threading.Thread(target=lambda: result.append(act.send(True, False)), daemon=True)
    t0 = time.monotonic()
    t.start()
    t.join(5.0)
    try:
        assert not t.is_alive(), "the connection attempt did not time out"
        assert result == [0] and act.dropped == 1 and time.monotonic() - t0 >= 0.15
    finally:
        act.close()
        filler.close()
        srv.close()


def test_a_serial_line_too_slow_for_a_command_drops_it_within_the_write_timeout():
    """At 300 baud a 16-byte command needs 0.53 s on the wire; the write gives up after 50 ms (pyserial's
    loop:// port keeps that time) and the command counts as dropped instead of holding the loop."""
    act = SerialActuator("loop://", 300)
    t0 = time.monotonic()
    assert act.send(True, False) == 0
    assert act.dropped == 1 and act.sent == 0 and time.monotonic() - t0 < 0.5
    assert "write timeout" in act.warnings[0].lower()
    act.close()


def test_a_serial_port_that_cannot_open_names_the_port_and_pyserial():
    act = SerialActuator("/dev/ttyNO-SUCH-PORT", 115200)
    assert act.send(True, False) == 0 and act.dropped == 1
    assert "/dev/ttyNO-SUCH-PORT" in act.warnings[0] and f"(pyserial {version('pyserial')})" in act.warnings[0]


def test_a_serial_actuator_ticks_before_it_opens_and_after_it_closes():
    act = SerialActuator("loop://", 115200)
    act.tick()  # not open yet: no acks to read, nothing raised
    act.send(True, False)
    act.close()
    act.tick()
    assert act.acks == 0 and act.sent == 1


# ------------------------------------------------------------------------------------------ specs

def test_none_and_null_both_name_the_dry_run():
    assert type(make_actuator("none")) is NullActuator and type(make_actuator("null")) is NullActuator
    assert type(make_actuator(" sim ")) is SimActuator


@pytest.mark.parametrize("spec, what", [("serial:///dev/ttyUSB0?baud=fast", "baud must be an integer"),
                                        ("udp://127.0.0.1:99999", "needs a host and a port"),
                                        ("tcp://127.0.0.1", "needs a host and a port"),
                                        ("serial://", "names no serial port"),
                                        ("ftp://x:1", "unknown actuator")])
def test_each_bad_spec_says_what_and_lists_every_spelling(spec, what):
    with pytest.raises(InputError, match=what) as e:
        make_actuator(spec)
    assert e.value.fix == FIX
