"""Flipper actuators: where the live loop's commands go.

``make_actuator(spec)``: ``sim`` (PinballSim's flippers, for ``--events sim``),
``udp://HOST:PORT`` or ``tcp://HOST:PORT`` (Wi-Fi to the ESP8266 of
``firmware/``), ``serial:///dev/ttyUSB0[?baud=115200]`` (a wired board,
pyserial; any pyserial URL after ``serial://``, e.g. ``serial://loop://``),
``none`` (commands counted, sent nowhere).

Wire protocol (ASCII, one UDP datagram or one line over TCP/serial per
message, each ending in ``\\n``; ``firmware/README.md`` is the board's side)::

    SNN1 <seq> <L|R> UP <hold_ms>     raise a flipper; the board lowers it hold_ms later
    SNN1 <seq> <L|R> DOWN             lower it now
    SNN1 <seq> PING                   keep-alive, sent after 200 ms without a message

``seq`` counts messages from 0 (mod 2^32); the board ignores one not newer
than the last it accepted. The board may answer ``ACK <seq>``; nothing waits
for it, acks are only counted (and give the round trip).

Faults never stop the loop: a send that fails (no route, refused, a closed
TCP peer, a serial port that vanished) warns once, counts the command as
dropped, and the actuator tries to reconnect at most every ``retry_s``.
"""

from __future__ import annotations

import socket
import sys
import time
from urllib.parse import parse_qs, urlparse


MAGIC = "SNN1"
FLIPPERS = ("L", "R")
KEEPALIVE_S = 0.2


def encode(seq: int, flipper: str | None, action: str, hold_ms: float | None = None) -> bytes:
    """One protocol message (see the module docstring)."""
    seq %= 2 ** 32
    if action == "PING":
        return f"{MAGIC} {seq} PING\n".encode()
    if flipper not in FLIPPERS or action not in ("UP", "DOWN"):
        raise ValueError(f"a command names a flipper L/R and UP/DOWN, got {flipper!r} {action!r}")
    tail = f" {int(round(hold_ms))}" if action == "UP" and hold_ms is not None else ""
    return f"{MAGIC} {seq} {flipper} {action}{tail}\n".encode()


def decode(data: bytes) -> dict | None:
    """Parse one message (the board's view, used by tests and stand-ins); None if malformed."""
    try:
        parts = data.decode("ascii").split()
    except UnicodeDecodeError:
        return None
    if len(parts) < 3 or parts[0] != MAGIC or not parts[1].isdigit() or len(parts[1]) > 10:
        return None
    seq = int(parts[1])
    if seq >= 2 ** 32:
        return None
    if parts[2] == "PING" and len(parts) == 3:
        return {"seq": seq, "flipper": None, "action": "PING", "hold_ms": None}
    if len(parts) not in (4, 5) or parts[2] not in FLIPPERS or parts[3] not in ("UP", "DOWN"):
        return None
    hold = int(parts[4]) if len(parts) == 5 and parts[4].isdigit() and len(parts[4]) <= 4 else None
    if len(parts) == 5 and hold is None:
        return None
    return {"seq": seq, "flipper": parts[2], "action": parts[3], "hold_ms": hold}




def _serial():
    """pyserial (the live extra), imported when a serial:// actuator is used: nothing else needs it."""
    import serial

    return serial

class Actuator:
    """Base: ``send(left, right)`` raises the named flippers (one UP each, the
    board lowers after ``hold_ms``), ``tick()`` keeps the link alive, counters
    say what happened. Subclasses implement ``_write(bytes)`` and may
    implement ``_connect()`` and ``_read_acks()``."""

    kind = "none"

    def __init__(self, hold_ms: float = 100.0, retry_s: float = 1.0):
        self.hold_ms, self.retry_s = float(hold_ms), float(retry_s)
        self.seq = 0
        self.sent = self.dropped = self.acks = self.bad_replies = 0
        self.commands: list[tuple[float, int, str]] = []  # (wall time, seq, flipper) of every UP sent
        self.warnings: list[str] = []
        self._buf = b""  # a partial reply line (stream transports)
        self._last_write = time.monotonic()
        self._down_since: float | None = None
        self._sent_at: dict[int, float] = {}
        self.ack_rtt_ms: list[float] = []
        self.connected = False

    @property
    def target(self) -> str:
        return self.kind

    # -- what the loop calls ---------------------------------------------
    def send(self, left: bool, right: bool) -> int:
        """Raise the named flippers now; returns how many commands went out."""
        n = 0
        for name, want in (("L", left), ("R", right)):
            if want:
                n += self._message(name, "UP", self.hold_ms)
        return n

    def tick(self) -> None:
        """Keep-alive and acks; call it whenever the loop is idle."""
        self._read_acks()
        if time.monotonic() - self._last_write >= KEEPALIVE_S:
            self._message(None, "PING", None)

    def close(self) -> None:
        self._disconnect()

    def stats(self) -> dict:
        rtt = sorted(self.ack_rtt_ms)
        return {"actuator": self.target, "commands_sent": self.sent, "commands_dropped": self.dropped,
                "acks": self.acks, "bad_replies": self.bad_replies, "ack_rtt_ms_median": rtt[len(rtt) // 2] if rtt else None,
                "warnings": list(self.warnings)}

    # -- internals ---------------------------------------------------------
    def _message(self, flipper, action, hold_ms) -> int:
        data = encode(self.seq, flipper, action, hold_ms)
        seq = self.seq
        self.seq = (self.seq + 1) % 2 ** 32
        now = time.monotonic()
        ok = self._deliver(data)
        self._last_write = now
        if action != "PING":
            if ok:
                self.sent += 1
                self.commands.append((time.time(), seq, flipper))
            else:
                self.dropped += 1
        if ok:
            self._sent_at[seq] = now
            if len(self._sent_at) > 4096:
                self._sent_at.pop(next(iter(self._sent_at)))
        return int(ok)

    def _deliver(self, data: bytes) -> bool:
        if not self.connected:
            now = time.monotonic()
            if self._down_since is not None and now - self._down_since < self.retry_s:
                return False
            try:
                self._connect()
                self.connected = True
                if self._down_since is not None:
                    self._warn(f"actuator {self.target}: reconnected")
                self._down_since = None
            except OSError as e:
                self._down(e)
                return False
        try:
            self._write(data)
            return True
        except OSError as e:
            self._down(e)
            return False

    def _down(self, err) -> None:
        if self._down_since is None:
            self._warn(f"actuator {self.target} unreachable ({err}); commands are counted as dropped "
                       f"and the link is retried every {self.retry_s:g} s")
        self.connected = False
        self._down_since = time.monotonic()
        self._disconnect()

    def _warn(self, text: str) -> None:
        if text not in self.warnings:
            self.warnings.append(text)
            print(f"snn-pinball live: warning: {text}", file=sys.stderr)

    def _ack(self, line: bytes) -> None:
        """A reply from the board: ``ACK <seq>`` is counted (and timed); anything else is a bad reply,
        counted and ignored."""
        parts = line.split()
        if len(parts) == 2 and parts[0] == b"ACK" and parts[1].isdigit():
            self.acks += 1
            t = self._sent_at.pop(int(parts[1]), None)
            if t is not None:
                self.ack_rtt_ms.append((time.monotonic() - t) * 1000.0)
        elif line.strip():
            self.bad_replies += 1

    def _lines(self, data: bytes) -> None:
        """Replies over a byte stream (TCP, serial): whole lines are acks, a partial one waits for its end."""
        *lines, self._buf = (self._buf + data).split(b"\n")
        for line in lines:
            self._ack(line.strip())

    def _connect(self) -> None:
        pass

    def _disconnect(self) -> None:
        pass

    def _write(self, data: bytes) -> None:
        pass

    def _read_acks(self) -> None:
        pass


class NullActuator(Actuator):
    """Commands counted, sent nowhere (a dry run against a recording)."""

    kind = "none"


class SimActuator(Actuator):
    """PinballSim's flippers: ``take()`` hands the commands since the last call
    to the simulated table (``events.live.SimSource`` applies them at its next frame)."""

    kind = "sim"

    def __init__(self, hold_ms: float = 100.0):
        super().__init__(hold_ms)
        self.connected = True
        self._pending = [False, False]

    def _write(self, data: bytes) -> None:
        msg = decode(data)
        if msg and msg["action"] == "UP":
            self._pending[FLIPPERS.index(msg["flipper"])] = True

    def take(self) -> tuple[bool, bool]:
        out, self._pending = tuple(self._pending), [False, False]
        return out


class _SocketActuator(Actuator):
    """A board at ``kind://host:port`` behind one socket."""

    def __init__(self, host: str, port: int, **kw):
        super().__init__(**kw)
        self.host, self.port = host, int(port)
        self.sock = None

    @property
    def target(self) -> str:
        return f"{self.kind}://{self.host}:{self.port}"

    def _disconnect(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class UdpActuator(_SocketActuator):
    """One datagram per message to ``host:port`` (a connected UDP socket, so an
    ICMP 'port unreachable' surfaces as a refused send and counts as a drop)."""

    kind = "udp"

    def _connect(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setblocking(False)
        try:
            s.connect((self.host, self.port))
        except OSError:
            s.close()
            raise
        self.sock = s

    def _write(self, data: bytes) -> None:
        self.sock.send(data)

    def _read_acks(self) -> None:
        while self.sock is not None:
            try:
                data = self.sock.recv(256)
            except BlockingIOError:
                return
            except OSError as e:  # the refusal of an earlier datagram
                self._down(e)
                return
            for line in data.splitlines() or [b"?"]:  # an empty datagram is a bad reply too
                self._ack(line)


class TcpActuator(_SocketActuator):
    """One line per message over a TCP connection (reconnects after a failure)."""

    kind = "tcp"

    def __init__(self, host: str, port: int, timeout_s: float = 0.2, **kw):
        super().__init__(host, port, **kw)
        self.timeout_s = timeout_s

    def _connect(self) -> None:
        s = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setblocking(False)
        self.sock = s

    def _write(self, data: bytes) -> None:
        self.sock.sendall(data)

    def _read_acks(self) -> None:
        while self.sock is not None:
            try:
                data = self.sock.recv(4096)
            except BlockingIOError:
                break
            except OSError as e:
                self._down(e)
                return
            if not data:  # the peer closed
                self._down("connection closed by the board")
                return
            self._lines(data)


class SerialActuator(Actuator):
    """One line per message on a serial port (pyserial ``serial_for_url``)."""

    kind = "serial"

    def __init__(self, url: str, baud: int = 115200, **kw):
        super().__init__(**kw)
        self.url, self.baud = url, int(baud)
        self.port = None

    @property
    def target(self) -> str:
        return f"serial://{self.url}"

    def _connect(self) -> None:
        serial = _serial()
        try:
            self.port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0, write_timeout=0.05)
        except (serial.SerialException, ValueError) as e:
            from importlib.metadata import version

            raise OSError(f"{e} (pyserial {version('pyserial')})") from None

    def _disconnect(self) -> None:
        if self.port is not None:
            try:
                self.port.close()
            except Exception:  # noqa: BLE001 - a vanished port may fail to close; it is gone either way
                pass
            self.port = None

    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except _serial().SerialException as e:
            raise OSError(str(e)) from None

    def _read_acks(self) -> None:
        if self.port is None:
            return
        try:
            data = self.port.read(4096)
        except _serial().SerialException as e:
            self._down(e)
            return
        self._lines(data)


def make_actuator(spec: str, hold_ms: float = 100.0) -> Actuator:
    """An actuator from its command-line spelling (see the module docstring)."""
    from snn_graph.errors import InputError

    spec = str(spec).strip()
    fix = "use sim, none, udp://HOST:PORT, tcp://HOST:PORT or serial:///dev/ttyUSB0?baud=115200"
    if spec == "sim":
        return SimActuator(hold_ms)
    if spec in ("none", "null"):
        return NullActuator(hold_ms)
    if spec.startswith("serial://"):
        rest = spec[len("serial://"):]
        url, _, query = rest.partition("?")
        q = parse_qs(query)
        try:
            baud = int(q.get("baud", ["115200"])[0])
        except ValueError:
            raise InputError(f"actuator {spec!r}: baud must be an integer", fix=fix) from None
        if not url:
            raise InputError(f"actuator {spec!r} names no serial port", fix=fix)
        return SerialActuator(url, baud, hold_ms=hold_ms)
    u = urlparse(spec)
    if u.scheme in ("udp", "tcp"):
        try:
            port = u.port
        except ValueError:
            port = None
        if not u.hostname or port is None:
            raise InputError(f"actuator {spec!r} needs a host and a port", fix=fix)
        cls = UdpActuator if u.scheme == "udp" else TcpActuator
        return cls(u.hostname, port, hold_ms=hold_ms)
    raise InputError(f"unknown actuator {spec!r}", fix=fix)
