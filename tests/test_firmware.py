"""The flipper board's MicroPython program (firmware/main.py), run under CPython with stand-in `machine` and
`network` modules: servo duties, the SNN1 protocol (seq, hold, watchdog, malformed input, ACKs), the serve loop
on a scripted socket and end to end over real loopback UDP and TCP sockets (raw, and the host's own
closed_loop.actuators UdpActuator/TcpActuator), TCP line framing, and main()'s Wi-Fi start-up and sockets."""

import ast
import importlib.util
import socket
import struct
import sys
import threading
import time
import types
from pathlib import Path
from types import SimpleNamespace

import pytest

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware"
MICROPYTHON_MODULES = {"errno", "machine", "network", "select", "socket", "time", "config"}


def _load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _stand_ins(board):
    """Fake `machine` (Pin, PWM recording every duty) and `network` (WLAN) modules that report into board."""
    machine = types.ModuleType("machine")

    class Pin:
        def __init__(self, pin_id, *args, **kwargs):
            self.id = pin_id

    class PWM:
        def __init__(self, pin, freq=None, duty=None):
            assert isinstance(pin, Pin)
            self.pin, self.freq, self.duties = pin.id, freq, []
            board.pwms[pin.id] = self

        def duty(self, value=None):
            if value is None:
                return self.duties[-1] if self.duties else 0
            assert type(value) is int and 0 <= value <= 1023, value  # ESP8266 duty: an int in 0..1023
            self.duties.append(value)

    machine.Pin, machine.PWM = Pin, PWM

    network = types.ModuleType("network")
    network.STA_IF, network.AP_IF = 0, 1

    class WLAN:
        def __init__(self, interface):
            self.interface, self.activity, self.credentials, self.polls = interface, [], None, 0
            board.wlans.append(self)

        def active(self, on=None):
            if on is not None:
                self.activity.append(on)
            return bool(self.activity and self.activity[-1])

        def connect(self, ssid, password):
            self.credentials = (ssid, password)

        def isconnected(self):
            # joins on the third look after connect(), so main() has to wait for it
            if self.credentials is None:
                return False
            self.polls += 1
            return self.polls >= 3

        def ifconfig(self):
            return ("192.168.1.50", "255.255.255.0", "192.168.1.1", "192.168.1.1")

    network.WLAN = WLAN
    return machine, network


def _load_firmware(mp):
    """firmware/config.py and main.py loaded with the stand-ins; every sys.modules change goes through mp."""
    board = SimpleNamespace(pwms={}, wlans=[])
    machine, network = _stand_ins(board)
    mp.setattr(sys, "dont_write_bytecode", True)  # no __pycache__ left in firmware/
    mp.setitem(sys.modules, "machine", machine)
    mp.setitem(sys.modules, "network", network)
    board.config = _load("config", FIRMWARE / "config.py")
    mp.setitem(sys.modules, "config", board.config)  # main.py's `import config` finds this one
    board.fw = _load("flipper_firmware_main", FIRMWARE / "main.py")  # not __main__: main() must not run
    board.machine, board.network = machine, network
    return board


@pytest.fixture
def board(monkeypatch):
    return _load_firmware(monkeypatch)


def duty(cfg, deg):
    """Expected ESP8266 duty for deg, derived here from config's pulse range (not taken from main.py)."""
    pulse_ms = cfg.SERVO_MIN_MS + deg / cfg.SERVO_RANGE_DEG * (cfg.SERVO_MAX_MS - cfg.SERVO_MIN_MS)
    return round(pulse_ms / (1000 / cfg.SERVO_FREQ_HZ) * 1023)


def cfg_copy(cfg, **changes):
    values = {k: getattr(cfg, k) for k in dir(cfg) if k.isupper()}
    values.update(changes)
    return SimpleNamespace(**values)


class Rig:
    """Flippers on stand-in servos, with the expected lowered/raised duties and the duty history of each side."""

    def __init__(self, board, cfg=None):
        self.cfg = cfg or board.config
        self.f = board.fw.make_flippers(self.cfg)
        self.left = board.pwms[self.cfg.LEFT_PIN].duties
        self.right = board.pwms[self.cfg.RIGHT_PIN].duties
        c = self.cfg
        self.L_DOWN, self.L_UP = duty(c, c.LEFT_LOWERED_DEG), duty(c, c.LEFT_RAISED_DEG)
        self.R_DOWN, self.R_UP = duty(c, c.RIGHT_LOWERED_DEG), duty(c, c.RIGHT_RAISED_DEG)

    def send(self, text, now):
        return self.f.handle(text.encode() if isinstance(text, str) else text, now)

    def state(self):
        return (self.left[-1], self.right[-1])

    def counters(self):
        f = self.f
        return (f.accepted, f.malformed, f.stale, f.watchdog_trips)


@pytest.fixture
def rig(board):
    return Rig(board)


# every socket and thread a test opens is closed by it: a socket left to the garbage collector fails the test
pytestmark = pytest.mark.filterwarnings("error::ResourceWarning", "error::pytest.PytestUnraisableExceptionWarning")


# -- loading, settings, servos -------------------------------------------------------------------------------------


def test_config_has_the_documented_defaults(board):
    c = board.config
    assert (c.PORT, c.LEFT_PIN, c.RIGHT_PIN) == (5005, 4, 5)
    assert (c.LEFT_LOWERED_DEG, c.LEFT_RAISED_DEG, c.RIGHT_LOWERED_DEG, c.RIGHT_RAISED_DEG) == (40, 100, 140, 80)
    assert (c.SERVO_MIN_MS, c.SERVO_MAX_MS, c.SERVO_RANGE_DEG, c.SERVO_FREQ_HZ) == (0.5, 2.5, 180, 50)
    assert (c.HOLD_MS, c.WATCHDOG_MS, c.ACK, c.TCP) == (100, 500, True, True)
    assert isinstance(c.WIFI_SSID, str) and isinstance(c.WIFI_PASSWORD, str)


def test_import_starts_nothing_and_the_stand_ins_do_not_leak():
    before = {k: sys.modules.get(k) for k in ("machine", "network", "config")}
    with pytest.MonkeyPatch.context() as mp:
        b = _load_firmware(mp)
        assert b.wlans == [] and b.pwms == {}  # only main() touches Wi-Fi and the pins
        assert sys.modules["machine"] is b.machine
    assert {k: sys.modules.get(k) for k in before} == before
    assert "flipper_firmware_main" not in sys.modules


def test_firmware_imports_only_what_micropython_has():
    tree = ast.parse((FIRMWARE / "main.py").read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add(node.module.split(".")[0])
    assert names == MICROPYTHON_MODULES
    assert not [n for n in ast.walk(tree) if isinstance(n, (ast.AnnAssign, ast.Match))]
    # main() runs only as the board's main: no bare call at module level, one __name__ guard
    assert not [n for n in tree.body if isinstance(n, ast.Expr) and isinstance(n.value, ast.Call)]
    (guard,) = [n for n in tree.body if isinstance(n, ast.If)]
    assert ast.unparse(guard.test) == "__name__ == '__main__'" and ast.unparse(guard.body) == "main()"


def test_servo_duty_follows_the_pulse_range(board):
    s = board.fw.Servo(12, freq_hz=50, min_ms=0.5, max_ms=2.5, range_deg=180)
    pwm = board.pwms[12]
    assert pwm.freq == 50 and pwm.duties == []
    for deg in (0, 90, 180, -20, 250):
        s.angle(deg)
    # 0.5 ms, 1.5 ms and 2.5 ms of a 20 ms period in 1023 steps; out-of-range angles are clamped
    assert pwm.duties == [26, 77, 128, 26, 128]
    full = board.fw.Servo(13, freq_hz=50, min_ms=0.0, max_ms=20.0, range_deg=180)  # 0 .. the whole period
    assert [full.duty_for(d) for d in (0, 18, 180)] == [0, 102, 1023]  # 2 ms -> 102.3; 20 ms -> 1023, not 1024


def test_boot_lowers_both_on_the_configured_pins(rig, board):
    assert sorted(board.pwms) == [4, 5] and all(p.freq == 50 for p in board.pwms.values())
    assert (rig.L_DOWN, rig.L_UP, rig.R_DOWN, rig.R_UP) == (48, 82, 105, 71)  # 40, 100, 140, 80 deg
    assert rig.left == [48] and rig.right == [105]
    rig.f.tick(10_000)  # an idle board at boot: nothing to trip
    assert rig.counters() == (0, 0, 0, 0) and rig.left == [48] and rig.right == [105]


# -- UP / DOWN / hold ------------------------------------------------------------------------------------------


def test_up_raises_only_that_flipper_and_the_hold_lowers_it(rig):
    hold = rig.cfg.HOLD_MS
    assert rig.send("SNN1 1 R UP\n", 1000) == b"ACK 1\n"
    assert rig.right == [rig.R_DOWN, rig.R_UP] and rig.left == [rig.L_DOWN]
    rig.f.tick(1000 + hold - 1)
    assert rig.state() == (rig.L_DOWN, rig.R_UP)
    rig.f.tick(1000 + hold)
    assert rig.right == [rig.R_DOWN, rig.R_UP, rig.R_DOWN] and rig.left == [rig.L_DOWN]
    rig.f.tick(1000 + hold + 50)
    assert len(rig.right) == 3  # lowered once, not rewritten on every tick


def test_hold_ms_in_the_message_is_used_and_clamped(rig):
    assert rig.send("SNN1 1 L UP 250\n", 0) is not None
    rig.f.tick(249)
    assert rig.state()[0] == rig.L_UP
    rig.f.tick(250)
    assert rig.state()[0] == rig.L_DOWN
    rig.send("SNN1 2 L UP 0003\n", 300)  # below 10 ms -> 10 ms
    rig.f.tick(309)
    assert rig.state()[0] == rig.L_UP
    rig.f.tick(310)
    assert rig.state()[0] == rig.L_DOWN
    rig.send("SNN1 3 L UP 9999\n", 400)  # above 2000 ms -> 2000 ms; PINGs keep the watchdog fed
    for i, t in enumerate(range(800, 2400, 400)):
        assert rig.send(f"SNN1 {4 + i} PING\n", t) is not None
    rig.f.tick(2399)
    assert rig.state()[0] == rig.L_UP
    rig.f.tick(2400)
    assert rig.state()[0] == rig.L_DOWN and rig.f.watchdog_trips == 0


def test_down_lowers_at_once(rig):
    rig.send("SNN1 1 L UP 1000\n", 0)
    rig.send("SNN1 2 R UP 1000\n", 0)
    assert rig.state() == (rig.L_UP, rig.R_UP)
    assert rig.send("SNN1 3 L DOWN\n", 50) == b"ACK 3\n"
    assert rig.state() == (rig.L_DOWN, rig.R_UP)
    rig.f.tick(400)
    assert rig.left == [rig.L_DOWN, rig.L_UP, rig.L_DOWN]  # no second lowering from the dead hold


def test_a_second_up_extends_the_hold(rig):
    rig.send("SNN1 1 R UP\n", 1000)
    rig.send("SNN1 2 R UP\n", 1080)
    assert rig.right == [rig.R_DOWN, rig.R_UP]  # already up: no rewrite
    rig.f.tick(1100)  # where the first UP alone would have ended
    assert rig.state()[1] == rig.R_UP
    rig.f.tick(1179)
    assert rig.state()[1] == rig.R_UP
    rig.f.tick(1180)
    assert rig.right == [rig.R_DOWN, rig.R_UP, rig.R_DOWN]


def test_hold_and_watchdog_survive_the_tick_counter_wrapping(board, rig):
    period = 1 << 30  # MicroPython's ticks_ms() period, as the CPython compat reproduces it
    start = period - 50
    assert board.fw.ticks_diff(30, start) == 80
    rig.send("SNN1 1 L UP\n", start)
    rig.f.tick((start + 99) % period)
    assert rig.state()[0] == rig.L_UP and rig.f.watchdog_trips == 0
    rig.f.tick((start + 100) % period)
    assert rig.state()[0] == rig.L_DOWN
    rig.f.tick((start + 499) % period)
    assert rig.f.watchdog_trips == 0
    rig.f.tick((start + 500) % period)
    assert rig.f.watchdog_trips == 1


# -- seq ---------------------------------------------------------------------------------------------------------


def test_stale_and_duplicate_seq_are_ignored_and_counted(rig):
    assert rig.send("SNN1 5 PING\n", 0) == b"ACK 5\n"
    before = (list(rig.left), list(rig.right))
    assert rig.send("SNN1 5 L UP\n", 10) is None  # duplicate
    assert rig.send("SNN1 4 R UP\n", 20) is None  # older
    assert rig.send(f"SNN1 {5 + 2**31} L UP\n", 30) is None  # exactly half the circle ahead counts as older
    assert (list(rig.left), list(rig.right)) == before
    assert rig.counters() == (1, 0, 3, 0) and rig.f.last_seq == 5
    assert rig.send(f"SNN1 {5 + 2**31 - 1} L UP\n", 40) == f"ACK {5 + 2**31 - 1}\n".encode()  # furthest newer
    assert rig.state()[0] == rig.L_UP
    assert rig.send("SNN1 6 L DOWN\n", 50) is None  # now 6 is behind
    assert rig.state()[0] == rig.L_UP and rig.f.stale == 4


def test_seq_wraps_around(rig):
    assert rig.send("SNN1 4294967295 R UP\n", 0) == b"ACK 4294967295\n"
    assert rig.send("SNN1 0 R DOWN\n", 10) == b"ACK 0\n"
    assert rig.state()[1] == rig.R_DOWN
    assert rig.send("SNN1 4294967295 R UP\n", 20) is None
    assert rig.send("SNN1 1 R UP\n", 30) == b"ACK 1\n"
    assert rig.counters() == (3, 0, 1, 0)


def test_seq_tracking_resets_after_the_watchdog(rig):
    rig.send("SNN1 1000 PING\n", 0)
    assert rig.send("SNN1 3 PING\n", 100) is None  # older: stale
    rig.f.tick(500)
    assert rig.f.watchdog_trips == 1 and rig.f.last_seq is None
    assert rig.send("SNN1 3 L UP\n", 600) == b"ACK 3\n"  # any seq after a trip (a restarted host, say)
    assert rig.state()[0] == rig.L_UP and rig.f.last_seq == 3


def test_a_message_after_a_long_silence_meets_a_tripped_watchdog(rig):
    """Without a tick() in between, handle() still trips the watchdog first, then accepts the message."""
    rig.send("SNN1 10 R UP 2000\n", 0)
    assert rig.send("SNN1 2 L UP\n", 900) == b"ACK 2\n"
    assert rig.f.watchdog_trips == 1
    assert rig.state() == (rig.L_UP, rig.R_DOWN)  # the trip lowered R; the new UP raised L


# -- watchdog ----------------------------------------------------------------------------------------------------


def test_watchdog_lowers_both_once_per_silence(rig):
    rig.send("SNN1 1 L UP 2000\n", 0)
    rig.send("SNN1 2 R UP 2000\n", 100)
    rig.f.tick(599)
    assert rig.state() == (rig.L_UP, rig.R_UP) and rig.f.watchdog_trips == 0
    rig.f.tick(600)
    assert rig.state() == (rig.L_DOWN, rig.R_DOWN) and rig.f.watchdog_trips == 1
    n = (len(rig.left), len(rig.right))
    for t in (601, 700, 1500, 5000):
        rig.f.tick(t)
    assert rig.f.watchdog_trips == 1 and (len(rig.left), len(rig.right)) == n
    rig.send("SNN1 3 PING\n", 6000)  # a new message arms it again: the next silence counts once more
    rig.f.tick(6499)
    assert rig.f.watchdog_trips == 1
    rig.f.tick(6500)
    rig.f.tick(9000)
    assert rig.f.watchdog_trips == 2


def test_ping_keeps_the_watchdog_fed(rig):
    rig.send("SNN1 0 L UP 2000\n", 0)
    for i, t in enumerate(range(450, 2000, 450)):
        rig.f.tick(t - 1)
        assert rig.send(f"SNN1 {i + 1} PING\n", t) == f"ACK {i + 1}\n".encode()
    rig.f.tick(1999)
    assert rig.f.watchdog_trips == 0 and rig.state()[0] == rig.L_UP
    rig.f.tick(1800 + 500)
    assert rig.f.watchdog_trips == 1


def test_stale_and_malformed_messages_do_not_feed_the_watchdog(rig):
    rig.send("SNN1 7 PING\n", 0)
    rig.send("SNN1 7 PING\n", 300)  # stale
    rig.send("SNN1 8 PONG\n", 450)  # malformed
    rig.f.tick(500)
    assert rig.f.watchdog_trips == 1


# -- malformed input ---------------------------------------------------------------------------------------------

MALFORMED = [
    b"",
    b"\n",
    b"\xff\xfe",
    b"SNN1 x L UP",
    b"SNN1 1 X UP",
    b"SNN1 1 L UP 99999",  # hold_ms has at most 4 digits
    b"SNN1 2 L UP " + b"1" * 60,  # over 64 bytes
    b"SNN2 2 L UP",
    b"snn1 2 L UP",
    b"SNN1 2 l up",
    b"SNN1 2 L",
    b"SNN1 2 L JUMP",
    b"SNN1 2 L UP 100 7",
    b"SNN1 2 PING now",
    b"SNN1 -2 L UP",
    b"SNN1 +2 L UP",
    b"SNN1 4294967296 L UP",  # seq beyond 32 bits
    b"SNN1 12345678901 PING",
    b"SNN1 2 L UP -5",
    b"SNN1 2 L UP 1.5",
    b"SNN1 2 L UP x",
    b"SNN1  2 L UP",  # two spaces
    b"SNN1\t2\tL\tUP",
    b"SNN1 2 L UP\r\n",
    b"SNN1 2 L UP\n\n",
    b"SNN1 2 PING\nSNN1 3 PING\n",  # two messages in one datagram
    b"SNN1 2 R UP\x00",
    "SNN1 2 L UP \u00e9".encode(),  # non-ASCII UTF-8
    b"SNN1 2 L UP ",
    b" SNN1 2 L UP",
]


def test_malformed_input_is_counted_and_changes_nothing(rig):
    assert len(MALFORMED) >= 12
    rig.send("SNN1 1 R UP 1000\n", 0)
    before = (list(rig.left), list(rig.right), rig.f.last_seq)
    for i, data in enumerate(MALFORMED):
        assert rig.send(data, 10 + i) is None, data
        assert rig.f.malformed == i + 1, data
    assert (list(rig.left), list(rig.right), rig.f.last_seq) == before
    assert rig.counters() == (1, len(MALFORMED), 0, 0)
    # a valid message still works, and its seq 2 was not used up by the malformed ones that carried it
    assert rig.send("SNN1 2 L UP\n", 100) == b"ACK 2\n"
    assert rig.state() == (rig.L_UP, rig.R_UP)


def test_odd_python_input_does_not_crash_handle(rig):
    for data in ("SNN1 1 L UP\n", None, 42, [b"SNN1"], bytearray(b"SNN1 1 L UP\xff")):
        assert rig.f.handle(data, 0) is None
    assert rig.f.malformed == 5
    assert rig.f.handle(bytearray(b"SNN1 1 L UP\n"), 0) == b"ACK 1\n"  # a bytearray is fine


# -- ACK ---------------------------------------------------------------------------------------------------------


def test_ack_lines(board, rig):
    assert rig.send("SNN1 7 L UP\n", 0) == b"ACK 7\n"
    assert rig.send("SNN1 8 L DOWN 50\n", 1) == b"ACK 8\n"  # hold after DOWN: allowed, ignored
    assert rig.send("SNN1 9 PING\n", 2) == b"ACK 9\n"
    assert rig.send("SNN1 0000000010 PING", 3) == b"ACK 10\n"  # the "\n" may be left off; seq in canonical form
    assert rig.send("SNN1 10 PING\n", 4) is None  # stale: no ACK
    assert rig.send("SNN1 11 PING!\n", 5) is None  # malformed: no ACK
    quiet = Rig(board, cfg_copy(board.config, ACK=False, LEFT_PIN=12, RIGHT_PIN=13))
    assert quiet.send("SNN1 1 L UP\n", 0) is None
    assert quiet.state()[0] == quiet.L_UP and quiet.f.accepted == 1  # obeyed, just not answered


# -- the serve loop ----------------------------------------------------------------------------------------------


class ScriptedSocket:
    """A UDP socket stand-in: each recvfrom() takes the next (data, addr), or raises the timeout for None."""

    def __init__(self, script):
        self.script, self.sent, self.sizes, self.timeout = list(script), [], [], None

    def settimeout(self, t):
        self.timeout = t

    def recvfrom(self, n):
        self.sizes.append(n)
        item = self.script.pop(0) if self.script else None
        if item is None:
            raise OSError(110, "ETIMEDOUT")  # what MicroPython raises on a socket timeout
        return item[0][:n], item[1]

    def sendto(self, data, addr):
        self.sent.append((data, addr))


def test_serve_feeds_handle_ticks_on_timeouts_and_acks_the_sender(rig, board):
    a, b = ("10.0.0.2", 40000), ("10.0.0.3", 40001)
    sock = ScriptedSocket([(b"SNN1 1 R UP\n", a), None, (b"SNN1 0 L UP\n", b), None, (b"SNN1 2 PING\n", b), None])
    clock = iter(range(0, 1000, 40))  # 40 ms per loop
    board.fw.serve(sock, rig.f, max_iterations=6, clock=lambda: next(clock))
    assert 0 < sock.timeout <= 0.05
    assert sock.sizes == [65] * 6  # one byte over the limit, so an overlong datagram shows as such
    assert sock.sent == [(b"ACK 1\n", a), (b"ACK 2\n", b)]  # each ACK to its sender; seq 0 was stale
    assert rig.f.stale == 1
    # UP at t=0, hold 100: lowered by the tick after the timeout at t=120, with no datagram in that loop
    assert rig.right == [rig.R_DOWN, rig.R_UP, rig.R_DOWN] and rig.left == [rig.L_DOWN]


def test_serve_stops_when_told(rig, board):
    calls = []
    board.fw.serve(ScriptedSocket([]), rig.f, stop=lambda: calls.append(1) or len(calls) > 3)
    assert len(calls) == 4


def test_loopback_end_to_end(board):
    """serve() in a thread on a real UDP socket; a client sends datagrams and reads the ACKs."""
    t0 = time.monotonic()
    # a long watchdog, so a slow machine cannot trip it mid-test (the watchdog is tested on its own above)
    r = Rig(board, cfg_copy(board.config, WATCHDOG_MS=60_000))
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cli = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    cli.bind(("127.0.0.1", 0))
    cli.settimeout(1.0)
    addr = srv.getsockname()
    done = threading.Event()
    thread = threading.Thread(target=board.fw.serve, args=(srv, r.f), kwargs={"stop": done.is_set}, daemon=True)
    thread.start()
    try:
        sent = time.monotonic()
        cli.sendto(b"SNN1 1 R UP\n", addr)
        assert cli.recvfrom(100) == (b"ACK 1\n", addr)  # from the board's port
        assert r.right[:2] == [r.R_DOWN, r.R_UP] and r.left == [r.L_DOWN]
        while r.f.right.raised and time.monotonic() - t0 < 2.0:  # the serve loop's ticks end the hold
            time.sleep(0.005)
        assert not r.f.right.raised and r.right == [r.R_DOWN, r.R_UP, r.R_DOWN]
        assert time.monotonic() - sent >= r.cfg.HOLD_MS / 1000
        cli.sendto(b"SNN1 1 L UP\n", addr)  # stale
        cli.sendto(b"SNN1 2 L UP " + b"1" * 100, addr)  # overlong: arrives cut to 65 bytes
        cli.sendto(b"SNN1 2 L UP 2000\n", addr)
        assert cli.recvfrom(100)[0] == b"ACK 2\n"  # the first answer after the two refused ones
        assert r.left == [r.L_DOWN, r.L_UP] and (r.f.stale, r.f.malformed, r.f.accepted) == (1, 1, 2)
        cli.sendto(b"SNN1 3 L DOWN\n", addr)
        assert cli.recvfrom(100)[0] == b"ACK 3\n"
        assert r.left == [r.L_DOWN, r.L_UP, r.L_DOWN]
    finally:
        done.set()
        thread.join(2.0)
        srv.close()
        cli.close()
    assert not thread.is_alive()
    assert time.monotonic() - t0 < 3.0


# -- TCP: line framing -------------------------------------------------------------------------------------------


def test_line_reader_cuts_a_stream_into_lines(board):
    r = board.fw.LineReader()
    assert r.feed(b"SNN1 1 PI") == []  # a partial line waits for its end
    assert r.feed(b"NG\nSNN1 2 PING\nSNN1") == [b"SNN1 1 PING\n", b"SNN1 2 PING\n"]  # two in one read
    assert r.buf == b"SNN1"
    assert r.feed(b" 3 L UP\n") == [b"SNN1 3 L UP\n"]
    assert r.feed(b"\n") == [b"\n"]  # an empty line is a line (handle() counts it malformed)
    longest = b"SNN1 4 L UP " + b"0" * 51 + b"\n"  # 64 bytes with its "\n": the longest valid message
    assert len(longest) == 64 and r.feed(longest) == [longest]
    assert r.feed(longest[:-1]) == [] and r.feed(b"\n") == [longest]  # 63 bytes wait, whole they pass


def test_line_reader_skips_an_overlong_line_and_keeps_in_step(board):
    r = board.fw.LineReader()
    one_too_long = b"SNN1 5 L UP " + b"0" * 52 + b"\n"  # 65 bytes: malformed by length
    assert r.feed(one_too_long) == [one_too_long]
    assert r.feed(b"x" * 64) == [] and r.buf == b"x" * 64  # 64 bytes could still end in "\n" (65: too long)
    first = r.feed(b"x" + b"SNN1 6 PING")  # now over 64 without "\n": handed on cut to 65, the rest skipped
    assert first == [b"x" * 65] and r.buf == b"" and r.skipping
    assert r.feed(b"y" * 500) == [] and r.buf == b""  # the buffer stays small however long the line gets
    assert r.feed(b"yyy\nSNN1 7 PING\nSNN1 8") == [b"SNN1 7 PING\n"] and r.buf == b"SNN1 8"
    assert not r.skipping
    big = b"z" * 300 + b"\nSNN1 9 PING\n"  # an overlong line that is complete within one read
    assert r.feed(big) == [b"SNN1 8" + b"z" * 59, b"SNN1 9 PING\n"]  # cut to 65 bytes, nothing left to skip
    assert r.buf == b"" and not r.skipping
    f = Rig(board).f  # each overlong piece counts once as malformed
    assert [f.handle(x, 0) for x in (one_too_long, b"x" * 65, b"SNN1 8" + b"z" * 59)] == [None] * 3
    assert f.malformed == 3


# -- serve() on loopback sockets, driven by the host's own actuators ---------------------------------------------


@pytest.fixture
def host(monkeypatch):
    """closed_loop.actuators, the host side (imported without writing bytecode into the checkout)."""
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    return importlib.import_module("closed_loop.actuators")


def wait_for(cond, timeout=2.0):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.005)
    return True


class Served:
    """serve() in a thread on 127.0.0.1: a UDP socket and a TCP listener on free ports, for the flippers of a Rig.

    clock: None for real time, else a SimpleNamespace whose t (ms) the test sets. On exit the loop is stopped
    and joined, the sockets closed, and an exception raised in the loop is raised again here.
    """

    def __init__(self, board, cfg=None, clock=None):
        self.rig = Rig(board, cfg)
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.udp.bind(("127.0.0.1", 0))
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.udp_port, self.tcp_port = self.udp.getsockname()[1], self.listener.getsockname()[1]
        self.done, self.error, self.ticks = threading.Event(), None, 0
        tick = self.rig.f.tick

        def counted_tick(now):  # serve() calls it once per loop
            self.ticks += 1
            tick(now)

        self.rig.f.tick = counted_tick
        kw = {"stop": self.done.is_set, "listener": self.listener}
        if clock is not None:
            kw["clock"] = lambda: clock.t
        self.thread = threading.Thread(target=self._run, args=(board.fw.serve, kw), daemon=True)

    def _run(self, serve, kw):
        try:
            serve(self.udp, self.rig.f, **kw)
        except BaseException as e:  # noqa: BLE001 - reported by __exit__
            self.error = e

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.done.set()
        self.thread.join(2.0)
        self.udp.close()
        self.listener.close()
        assert not self.thread.is_alive()
        if self.error is not None:
            raise self.error

    def connect(self):
        c = socket.create_connection(("127.0.0.1", self.tcp_port), timeout=1.0)
        c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return c


def acked(act, since=0):
    """Read the actuator's acks (tick() may add keep-alive PINGs) until every message it sent from seq since on
    is acked, and no more."""
    return wait_for(lambda: act.tick() or act.acks >= act.seq - since) and act.acks == act.seq - since


@pytest.mark.parametrize("kind", ["udp", "tcp"])
def test_host_actuator_raises_left_and_the_hold_lowers_it(board, host, kind):
    t0 = time.monotonic()
    with Served(board, cfg_copy(board.config, WATCHDOG_MS=60_000)) as s:  # long: no trip on a slow machine
        r = s.rig
        cls, port = (host.UdpActuator, s.udp_port) if kind == "udp" else (host.TcpActuator, s.tcp_port)
        act = cls("127.0.0.1", port, hold_ms=40)  # the board's own default hold is 100 ms
        try:
            sent = time.monotonic()
            assert act.send(True, False) == 1 and act.warnings == []
            assert acked(act)  # an ACK for every message, the UP (and any keep-alive PING) alike
            assert r.left[:2] == [r.L_DOWN, r.L_UP] and r.right == [r.R_DOWN]  # the left flipper only
            assert r.f.left.hold_ms == 40  # the hold named in the actuator's "UP 40"
            assert wait_for(lambda: not r.f.left.raised)  # the serve loop's ticks end the hold
            assert time.monotonic() - sent >= 0.04
            assert r.left == [r.L_DOWN, r.L_UP, r.L_DOWN] and r.right == [r.R_DOWN]
            assert act.send(False, True) == 1 and acked(act)
            assert r.right[:2] == [r.R_DOWN, r.R_UP] and len(r.left) == 3
            assert act.stats()["ack_rtt_ms_median"] is not None and act.bad_replies == 0
            assert (r.f.accepted, r.f.stale, r.f.malformed) == (act.seq, 0, 0)
        finally:
            act.close()
    assert time.monotonic() - t0 < 2.0


def test_host_keepalive_holds_off_the_watchdog_and_a_stopped_host_trips_it(board, host):
    """With the board's 500 ms watchdog, the host's PINGs (after 200 ms idle) keep a 2 s hold up through ~1 s
    without commands; when the host stops (its connection left open, as with a hung process), the watchdog
    lowers both flippers though no socket event comes."""
    with Served(board) as s:
        r = s.rig
        act = host.TcpActuator("127.0.0.1", s.tcp_port, hold_ms=2000)
        try:
            t0 = time.monotonic()
            assert act.send(True, True) == 2
            while time.monotonic() - t0 < 1.0:
                act.tick()
                time.sleep(0.05)
            assert r.f.watchdog_trips == 0 and r.f.left.raised and r.f.right.raised
            assert act.seq >= 2 + 3  # the UPs and the PINGs of ~1 s
            assert acked(act)
            stopped = time.monotonic()  # the host stops here: no more tick()
            assert wait_for(lambda: r.f.watchdog_trips == 1)
            assert time.monotonic() - stopped < 1.0
            # lowered once each, by the trip (forced) and not by the 2 s hold, which would have added a 4th duty
            assert r.left == [r.L_DOWN, r.L_UP, r.L_DOWN] and r.right == [r.R_DOWN, r.R_UP, r.R_DOWN]
        finally:
            act.close()


# -- TCP specifics -----------------------------------------------------------------------------------------------


def read_lines(conn, n):
    data = b""
    while data.count(b"\n") < n:
        chunk = conn.recv(100)
        assert chunk, data
        data += chunk
    return data


def test_tcp_two_messages_in_one_segment_and_one_split_over_two_sends(board):
    with Served(board, cfg_copy(board.config, WATCHDOG_MS=60_000)) as s, s.connect() as c:
        r = s.rig
        c.sendall(b"SNN1 1 L UP 2000\nSNN1 2 R UP 2000\n")
        assert read_lines(c, 2) == b"ACK 1\nACK 2\n"
        assert r.state() == (r.L_UP, r.R_UP)
        c.sendall(b"SNN1 3 L DO")
        time.sleep(0.06)  # a few serve loops: the partial line waits, nothing is obeyed
        assert (r.f.accepted, r.f.malformed) == (2, 0) and r.state() == (r.L_UP, r.R_UP)
        c.sendall(b"WN\n")
        assert read_lines(c, 1) == b"ACK 3\n"
        assert r.state() == (r.L_DOWN, r.R_UP) and (r.f.accepted, r.f.malformed) == (3, 0)


def test_tcp_overlong_lines_are_skipped_and_the_next_line_is_read(board):
    with Served(board, cfg_copy(board.config, WATCHDOG_MS=60_000)) as s, s.connect() as c:
        r = s.rig
        c.sendall(b"SNN1 1 L UP " + b"1" * 100 + b"\nSNN1 2 R UP 2000\n")
        assert read_lines(c, 1) == b"ACK 2\n"  # no answer to the overlong one
        assert r.state() == (r.L_DOWN, r.R_UP) and (r.f.accepted, r.f.malformed) == (1, 1)
        c.sendall(b"SNN1 3 L UP " + b"9" * 60)  # overlong before its end has come
        time.sleep(0.03)
        c.sendall(b"9" * 2000)
        time.sleep(0.03)
        c.sendall(b"9\nSNN1 4 L UP 2000\n")
        assert read_lines(c, 1) == b"ACK 4\n"
        assert r.state() == (r.L_UP, r.R_UP) and (r.f.accepted, r.f.malformed) == (2, 2)


def test_tcp_clients_come_and_go_and_udp_goes_on(board):
    """A closed or reset client is dropped; a new connection replaces the old one; UDP is served throughout.
    seq is the board's, not the connection's: the test's seq keep counting across connections."""
    with Served(board, cfg_copy(board.config, WATCHDOG_MS=60_000)) as s:
        r = s.rig
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.settimeout(1.0)
        try:
            with s.connect() as c:
                c.sendall(b"SNN1 1 L UP 2000\n")
                assert read_lines(c, 1) == b"ACK 1\n"
                c.sendall(b"SNN1 2 PI")  # a partial line, then nothing: the loop goes on at its own pace
                n, t = s.ticks, time.monotonic()
                time.sleep(0.2)
                assert 2 <= (s.ticks - n) <= 4 * (time.monotonic() - t) / 0.02  # every ~20 ms, no busy loop
                c.shutdown(socket.SHUT_WR)  # done (its unfinished line dies with it): dropped, closed by the board
                assert c.recv(100) == b""
            udp.sendto(b"SNN1 2 PING\n", ("127.0.0.1", s.udp_port))  # the board goes on after the close
            assert udp.recv(100) == b"ACK 2\n"
            c = s.connect()
            c.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            c.sendall(b"SNN1 3 R UP 2000\n")
            assert read_lines(c, 1) == b"ACK 3\n"
            c.close()  # with linger 0: a reset, the board's recv fails
            with s.connect() as c1:
                c1.sendall(b"SNN1 4 PING\n")
                assert read_lines(c1, 1) == b"ACK 4\n"
                with s.connect() as c2:  # a second connection replaces the first
                    assert c1.recv(100) == b""  # closed by the board
                    c2.sendall(b"SNN1 5 L DOWN\nSNN1 5 R DOWN\nSNN1 6 R DOWN\n")  # the duplicate 5 is stale
                    assert read_lines(c2, 2) == b"ACK 5\nACK 6\n"
                    udp.sendto(b"SNN1 7 PING\n", ("127.0.0.1", s.udp_port))
                    assert udp.recv(100) == b"ACK 7\n"
            assert r.state() == (r.L_DOWN, r.R_DOWN)
            assert (r.f.accepted, r.f.stale, r.f.malformed) == (7, 1, 0)
        finally:
            udp.close()


def test_tcp_a_new_host_at_seq_0_is_stale_until_the_watchdog_trips(board, host):
    """A new connection is just another message source: a host that reconnects with its seq going on is obeyed
    at once, a restarted one (seq from 0 again) only after the watchdog has tripped, as over UDP."""
    clock = SimpleNamespace(t=1000)  # the board's ms clock, moved by the test only
    with Served(board, clock=clock) as s:
        r = s.rig
        first = host.TcpActuator("127.0.0.1", s.tcp_port, hold_ms=50)
        again = host.TcpActuator("127.0.0.1", s.tcp_port, hold_ms=50)
        fresh = host.TcpActuator("127.0.0.1", s.tcp_port, hold_ms=50)
        try:
            for _ in range(3):
                first.send(True, False)
            assert acked(first) and r.f.last_seq == first.seq - 1
            first.close()
            again.seq = first.seq  # the same host reconnecting: its seq goes on
            assert again.send(False, True) == 1 and acked(again, since=first.seq)
            last = again.seq - 1
            assert r.f.last_seq == last and r.state() == (r.L_UP, r.R_UP)
            assert fresh.send(True, False) == 1  # seq 0 again: stale
            assert wait_for(lambda: r.f.stale >= 1)
            fresh.tick()
            assert fresh.acks == 0 and r.f.last_seq == last and r.f.watchdog_trips == 0
            clock.t += r.cfg.WATCHDOG_MS  # silence: the trip lowers both and resets seq tracking
            assert wait_for(lambda: r.f.watchdog_trips == 1)
            assert r.state() == (r.L_DOWN, r.R_DOWN) and r.f.last_seq is None
            n = fresh.seq
            assert fresh.send(True, False) == 1 and acked(fresh, since=n)  # now any seq is taken
            assert r.f.last_seq == n and r.state() == (r.L_UP, r.R_DOWN)
        finally:
            for act in (first, again, fresh):
                act.close()


# -- main() ------------------------------------------------------------------------------------------------------


def test_main_joins_wifi_serves_and_lowers_on_exit(board, monkeypatch, capsys):
    monkeypatch.setattr(board.config, "PORT", 0)  # any free port instead of 5005
    loops = []
    board.fw.main(stop=lambda: loops.append(1) or len(loops) > 3)
    (wlan,) = board.wlans
    assert wlan.interface == board.network.STA_IF and wlan.activity == [True]
    assert wlan.credentials == (board.config.WIFI_SSID, board.config.WIFI_PASSWORD)
    assert wlan.polls >= 3  # it waited for the connection
    assert sorted(board.pwms) == [4, 5]
    left, right = board.pwms[4].duties, board.pwms[5].duties
    c = board.config
    # lowered at boot and again on the way out
    assert left == [duty(c, c.LEFT_LOWERED_DEG)] * 2 and right == [duty(c, c.RIGHT_LOWERED_DEG)] * 2
    assert "192.168.1.50 UDP and TCP port 0" in capsys.readouterr().out


def test_main_with_tcp_off_serves_udp_only(board, monkeypatch, capsys):
    monkeypatch.setattr(board.config, "PORT", 0)
    monkeypatch.setattr(board.config, "TCP", False)
    monkeypatch.setattr(board.fw, "WIFI_POLL_MS", 5)  # the fake Wi-Fi joins sooner
    loops = []
    board.fw.main(stop=lambda: loops.append(1) or len(loops) > 3)
    assert len(loops) == 4
    assert "192.168.1.50 UDP port 0" in capsys.readouterr().out


def _free_port_for_udp_and_tcp():
    for _ in range(20):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as t, \
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
            t.bind(("0.0.0.0", 0))
            try:
                u.bind(("0.0.0.0", t.getsockname()[1]))
            except OSError:
                continue
            return t.getsockname()[1]
    pytest.skip("no port free for both UDP and TCP")


def test_main_serves_the_host_over_tcp_and_udp_on_the_config_port(board, host, monkeypatch):
    port = _free_port_for_udp_and_tcp()
    monkeypatch.setattr(board.config, "PORT", port)
    monkeypatch.setattr(board.config, "WATCHDOG_MS", 60_000)
    monkeypatch.setattr(board.fw, "WIFI_POLL_MS", 5)  # the fake Wi-Fi joins sooner
    done, errors = threading.Event(), []

    def run():
        try:
            board.fw.main(stop=done.is_set)
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    def listening():
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()  # a client that comes and goes
            return True
        except OSError:
            return False

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    tcp = host.TcpActuator("127.0.0.1", port, hold_ms=2000)
    udp = host.UdpActuator("127.0.0.1", port, hold_ms=2000)
    try:
        assert wait_for(listening)  # after the (fake) Wi-Fi has joined
        assert tcp.send(True, False) == 1 and acked(tcp)
        udp.seq = tcp.seq  # one board, one seq: the UDP host goes on from the TCP host's
        assert udp.send(False, True) == 1 and acked(udp, since=tcp.seq)
        c = board.config
        assert board.pwms[4].duties[-1] == duty(c, c.LEFT_RAISED_DEG)
        assert board.pwms[5].duties[-1] == duty(c, c.RIGHT_RAISED_DEG)
    finally:
        tcp.close()
        udp.close()
        done.set()
        thread.join(2.0)
    assert not thread.is_alive() and errors == []
    assert board.pwms[4].duties[-1] == duty(c, c.LEFT_LOWERED_DEG)  # main() lowered both on its way out
    assert board.pwms[5].duties[-1] == duty(c, c.RIGHT_LOWERED_DEG)


def test_main_lowers_the_flippers_when_serving_fails(board, monkeypatch):
    monkeypatch.setattr(board.config, "PORT", 0)

    def boom():
        assert board.pwms[5].duties[-1] == duty(board.config, board.config.RIGHT_LOWERED_DEG)
        board.pwms[5].duty(99)  # as if a flipper were up when the program stops
        raise KeyboardInterrupt  # Ctrl-C from mpremote

    with pytest.raises(KeyboardInterrupt):
        board.fw.main(stop=boom)
    assert board.pwms[5].duties[-1] == duty(board.config, board.config.RIGHT_LOWERED_DEG)


def test_any_datagram_is_obeyed_or_counted_and_never_crashes_the_board(board):
    """Property (hypothesis): arbitrary bytes through Flippers.handle never raise; each one is accepted (and
    acked), stale, or malformed, and the counters add up."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    f = board.fw.make_flippers(board.config)
    clock = [0]
    valid = st.builds(lambda seq, side, act, hold: f"SNN1 {seq} {side} {act} {hold}\n".encode(),
                      st.integers(0, 2 ** 32 - 1), st.sampled_from("LR"), st.sampled_from(["UP", "DOWN"]),
                      st.integers(0, 9999))

    @settings(max_examples=400, deadline=None, derandomize=True, database=None)
    @given(st.one_of(st.binary(max_size=80), valid), st.integers(0, 700))
    def check(data, dt):
        clock[0] += dt
        before = f.accepted + f.malformed + f.stale
        reply = f.handle(data, clock[0])
        f.tick(clock[0])
        assert f.accepted + f.malformed + f.stale == before + 1
        assert reply is None or reply.startswith(b"ACK ")

    check()
    assert f.accepted and f.malformed
