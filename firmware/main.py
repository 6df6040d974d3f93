"""Flipper board: an ESP8266 under MicroPython that moves two pinball flippers (hobby servos) on commands
sent by the host over Wi-Fi: UDP (one message per datagram) and, with config.TCP, TCP (one message per line,
one client at a time) on the same port.

Protocol (ASCII, each message ends with "\\n", at most 64 bytes with it):

    SNN1 <seq> <L|R> <UP|DOWN> [<hold_ms>]
    SNN1 <seq> PING

UP raises a flipper until hold_ms after that UP (default config.HOLD_MS); DOWN lowers it at once; PING only
keeps the watchdog fed. Only messages whose seq is newer than the last accepted one are obeyed; with no
accepted message for config.WATCHDOG_MS both flippers are lowered. README.md beside this file has the details.

The protocol logic (parse, Flippers, LineReader) is pure Python on purpose: tests run it under CPython with
stand-in `machine` and `network` modules. Only errno, machine, network, select, socket and time are used, as
MicroPython has them.
"""

import errno
import machine
import network
import select
import socket

import config

try:
    from time import sleep_ms, ticks_diff, ticks_ms
except ImportError:
    # CPython (the tests): the same wrapping millisecond clock MicroPython has, built on time.monotonic().
    import time as _time

    _TICKS_PERIOD = 1 << 30  # MicroPython's ticks_ms() wraps at 2**30 (TICKS_MAX + 1)
    _TICKS_HALF = _TICKS_PERIOD // 2

    def ticks_ms():
        return int(_time.monotonic() * 1000) & (_TICKS_PERIOD - 1)

    def ticks_diff(a, b):
        """a - b in ms, correct across one wrap of the clock (MicroPython's definition)."""
        return ((a - b + _TICKS_HALF) & (_TICKS_PERIOD - 1)) - _TICKS_HALF

    def sleep_ms(ms):
        _time.sleep(ms / 1000)


MAGIC = "SNN1"
MAX_LEN = 64  # bytes of one message, its "\n" included
SEQ_MASK = 0xFFFFFFFF  # seq is a 32-bit counter: the host adds 1 per message, modulo 2**32
SEQ_HALF = 1 << 31  # a seq up to 2**31 - 1 ahead of the last accepted one is newer; anything else is old
HOLD_MIN_MS = 10
HOLD_MAX_MS = 2000
HOLD_DIGITS = 4  # hold_ms is 1-4 decimal digits (0..9999), then clamped; a longer number is malformed
SIDES = {"L": 0, "R": 1}
POLL_MS = 20  # socket timeout / poll wait: tick() runs at least every ~20 ms even when no message comes
TCP_RECV = 256  # bytes read from the TCP client per loop, so a flood cannot starve tick()
WIFI_POLL_MS = 100


def _decimal(text, max_digits):
    """The value of 1..max_digits ASCII decimal digits, or None (int() alone would also take '+1', ' 1', '1_0')."""
    if not text or len(text) > max_digits:
        return None
    for c in text:
        if c < "0" or c > "9":
            return None
    return int(text)


def clamp_hold(ms):
    return min(max(ms, HOLD_MIN_MS), HOLD_MAX_MS)


def parse(data, default_hold_ms):
    """One message -> (seq, side, action, hold_ms), or None when it is malformed.

    side is 0 (L) or 1 (R), None for PING; action is "UP", "DOWN" or "PING"; hold_ms is already clamped.
    A single trailing "\\n" is taken off (so a datagram and a line read from a stream parse alike); what remains
    must be printable ASCII, fields separated by exactly one space.
    """
    n = len(data)
    if n == 0 or n > MAX_LEN:
        return None
    if data[n - 1] == 10:  # b"\n"
        data = data[:n - 1]
    for b in data:  # checked by hand: MicroPython's decode() does not reject non-ASCII or invalid UTF-8
        if b < 0x20 or b > 0x7E:
            return None
    fields = bytes(data).decode().split(" ")
    if len(fields) < 3 or fields[0] != MAGIC:
        return None
    seq = _decimal(fields[1], 10)
    if seq is None or seq > SEQ_MASK:
        return None
    if len(fields) == 3:
        if fields[2] == "PING":
            return seq, None, "PING", 0
        return None
    if len(fields) > 5:
        return None
    side = SIDES.get(fields[2])
    action = fields[3]
    if side is None or (action != "UP" and action != "DOWN"):
        return None
    hold = default_hold_ms
    if len(fields) == 5:  # allowed after DOWN too, as the grammar has it; checked there, then unused
        hold = _decimal(fields[4], HOLD_DIGITS)
        if hold is None:
            return None
        hold = clamp_hold(hold)
    return seq, side, action, hold


class Servo:
    """A hobby servo on one GPIO: 50 Hz PWM whose pulse width (min_ms..max_ms) follows the angle (0..range_deg).

    ESP8266 PWM duty is 0..1023 of the period, so one step is 20 ms / 1023 = 19.6 us, about 1.8 deg here.
    """

    def __init__(self, pin, freq_hz=50, min_ms=0.5, max_ms=2.5, range_deg=180):
        self.pwm = machine.PWM(machine.Pin(pin), freq=freq_hz)
        self.period_ms = 1000 / freq_hz
        self.min_ms = min_ms
        self.max_ms = max_ms
        self.range_deg = range_deg

    def duty_for(self, deg):
        deg = min(max(deg, 0), self.range_deg)
        pulse_ms = self.min_ms + (self.max_ms - self.min_ms) * deg / self.range_deg
        return round(pulse_ms / self.period_ms * 1023)

    def angle(self, deg):
        self.pwm.duty(self.duty_for(deg))


class Flipper:
    """One flipper: its servo, its lowered/raised angles, and when its current UP started and for how long."""

    def __init__(self, servo, lowered_deg, raised_deg):
        self.servo = servo
        self.lowered_deg = lowered_deg
        self.raised_deg = raised_deg
        self.raised = False
        self.up_ms = 0
        self.hold_ms = 0
        self.lower(force=True)  # a known position from power-up on

    def raise_for(self, now_ms, hold_ms):
        """Raise now, lower hold_ms from now: a later UP restarts the hold from its own time."""
        if not self.raised:
            self.servo.angle(self.raised_deg)
            self.raised = True
        self.up_ms = now_ms
        self.hold_ms = hold_ms

    def lower(self, force=False):
        """Lower; the duty is written only on a change, unless forced (boot, watchdog, shutdown re-assert it)."""
        if self.raised or force:
            self.servo.angle(self.lowered_deg)
        self.raised = False

    def tick(self, now_ms):
        # ticks_diff, not subtraction: ticks_ms() wraps (every ~12.4 days on the board)
        if self.raised and ticks_diff(now_ms, self.up_ms) >= self.hold_ms:
            self.lower()


class Flippers:
    """The protocol: messages in, servo moves and ACK lines out. Pure logic, no I/O, clock passed in.

    cfg is anything with config.py's names (the config module on the board). Counters: accepted (obeyed
    messages, PING included), malformed, stale (well-formed but not newer than the last accepted seq) and
    watchdog_trips. last_seq is None at boot and after a watchdog trip: then any seq is accepted.
    """

    def __init__(self, left, right, cfg):
        self.left = Flipper(left, cfg.LEFT_LOWERED_DEG, cfg.LEFT_RAISED_DEG)
        self.right = Flipper(right, cfg.RIGHT_LOWERED_DEG, cfg.RIGHT_RAISED_DEG)
        self.sides = (self.left, self.right)
        self.hold_ms = clamp_hold(cfg.HOLD_MS)
        self.watchdog_ms = cfg.WATCHDOG_MS
        self.ack = cfg.ACK
        self.last_seq = None
        self.last_ok_ms = 0
        self.accepted = 0
        self.malformed = 0
        self.stale = 0
        self.watchdog_trips = 0

    def handle(self, data, now_ms):
        """Obey one message received at now_ms; return the ACK line to send back, or None (also when ACK is off)."""
        # Time first: a message after a long silence meets a tripped watchdog (seq reset), as it would have
        # had tick() run in between.
        self.tick(now_ms)
        try:
            msg = parse(data, self.hold_ms)
        except Exception:  # parse checks everything itself; this only keeps odd input (a str, say) from crashing
            msg = None
        if msg is None:
            self.malformed += 1
            return None
        seq, side, action, hold = msg
        if self.last_seq is not None:
            ahead = (seq - self.last_seq) & SEQ_MASK
            if ahead == 0 or ahead >= SEQ_HALF:  # a duplicate, or older (UDP reordering, a restarted host)
                self.stale += 1
                return None
        self.last_seq = seq
        self.last_ok_ms = now_ms
        self.accepted += 1
        if action == "UP":
            self.sides[side].raise_for(now_ms, hold)
        elif action == "DOWN":
            self.sides[side].lower()
        if self.ack:
            return ("ACK %d\n" % seq).encode()
        return None

    def tick(self, now_ms):
        """Lower flippers whose hold has run out; trip the watchdog after WATCHDOG_MS without an accepted message.

        The watchdog is armed by the first accepted message and disarmed by its trip, so one silence counts
        once and the idle board at boot counts none.
        """
        if self.last_seq is not None and ticks_diff(now_ms, self.last_ok_ms) >= self.watchdog_ms:
            self.lower_all()
            self.watchdog_trips += 1
            self.last_seq = None
        for f in self.sides:
            f.tick(now_ms)

    def lower_all(self):
        for f in self.sides:
            f.lower(force=True)


class LineReader:
    """Cuts a TCP byte stream into messages: lines, each ending with "\\n" (kept, as parse() takes it).

    A partial line waits for the rest. A line longer than MAX_LEN is handed on cut to MAX_LEN + 1 bytes (so
    handle() counts it malformed, once) as soon as that much of it is in, and the rest of it, up to its "\\n",
    is dropped: the lines after it are read as usual, and the buffer never holds more than MAX_LEN + 1 bytes
    between reads.
    """

    def __init__(self):
        self.buf = b""
        self.skipping = False  # inside an overlong line already handed on

    def feed(self, data):
        """The complete lines that data finishes (with what came before), oldest first."""
        buf = self.buf + data
        lines = []
        while True:
            i = buf.find(b"\n")
            if i < 0:
                break
            if self.skipping:
                self.skipping = False
            else:
                lines.append(buf[:i + 1][:MAX_LEN + 1])
            buf = buf[i + 1:]
        if self.skipping:
            buf = b""
        elif len(buf) > MAX_LEN:  # no "\n" within MAX_LEN + 1 bytes: too long whatever follows
            lines.append(buf[:MAX_LEN + 1])
            buf = b""
            self.skipping = True
        self.buf = buf
        return lines


class TcpClient:
    """The one TCP connection being served: a non-blocking socket, its LineReader, its place in the poller."""

    def __init__(self, conn, poller):
        conn.setblocking(False)
        self.conn = conn
        self.poller = poller
        self.reader = LineReader()
        poller.register(conn, select.POLLIN)

    def serve(self, flippers, now):
        """Read what has come (at most TCP_RECV bytes), obey its lines, ACK on this connection.

        False when the client is gone (closed, reset, any error but "nothing to read yet"): drop it.
        """
        try:
            data = self.conn.recv(TCP_RECV)
        except OSError as e:
            return e.args[0] == errno.EAGAIN  # nothing yet (poll woke for another socket), else a dead link
        if not data:  # the peer closed
            return False
        for line in self.reader.feed(data):
            reply = flippers.handle(line, now)
            if reply is not None:
                try:
                    self.conn.send(reply)  # non-blocking: an ACK that does not fit now is lost, as over UDP
                except OSError:
                    pass
        return True

    def close(self):
        try:
            self.poller.unregister(self.conn)
        except (OSError, KeyError, ValueError):
            pass
        self.conn.close()


def make_flippers(cfg):
    """Both servos on cfg's pins and pulse range, wrapped in the protocol."""

    def servo(pin):
        return Servo(pin, cfg.SERVO_FREQ_HZ, cfg.SERVO_MIN_MS, cfg.SERVO_MAX_MS, cfg.SERVO_RANGE_DEG)

    return Flippers(servo(cfg.LEFT_PIN), servo(cfg.RIGHT_PIN), cfg)


def serve(sock, flippers, stop=None, max_iterations=None, clock=ticks_ms, listener=None):
    """Feed flippers the datagrams of a bound UDP socket and, given a listening TCP socket, the lines of its
    one client; ACKs go back to each datagram's sender, and over the connection a line came on.

    Runs until stop() returns true or after max_iterations loops (None: forever). Every loop waits at most
    POLL_MS (the UDP socket's timeout, or poll() over all sockets with TCP), reads one datagram and one chunk
    of the TCP stream if there are any, and ends with tick() (hold expiry, watchdog). A new TCP connection
    replaces the old one; a client that closes or fails is dropped, and serving goes on.
    """
    poller = None
    if listener is None:
        sock.settimeout(POLL_MS / 1000)
    else:
        sock.setblocking(False)
        listener.setblocking(False)
        poller = select.poll()
        poller.register(sock, select.POLLIN)
        poller.register(listener, select.POLLIN)
    client = None
    n = 0
    try:
        while max_iterations is None or n < max_iterations:
            if stop is not None and stop():
                break
            n += 1
            if poller is not None:
                poller.poll(POLL_MS)  # which socket woke it does not matter: each is tried, none blocks
            try:
                # one byte more than a message may have: a longer datagram arrives cut to MAX_LEN + 1, refused
                data, addr = sock.recvfrom(MAX_LEN + 1)
            except OSError:  # the timeout (ETIMEDOUT on the board, TimeoutError in CPython), EAGAIN, or transient
                data = None
            now = clock()
            if data is not None:
                reply = flippers.handle(data, now)
                if reply is not None:
                    try:
                        sock.sendto(reply, addr)
                    except OSError:  # e.g. ENOMEM on the ESP8266 under load: the host copes with a lost ACK
                        pass
            if listener is not None:
                try:
                    conn = listener.accept()[0]
                except OSError:  # none waiting (EAGAIN), or one that went away before it was taken
                    conn = None
                if conn is not None:
                    if client is not None:
                        client.close()  # one client at a time: the newest wins (a host that reconnected)
                    client = TcpClient(conn, poller)
                if client is not None and not client.serve(flippers, now):
                    client.close()
                    client = None
            flippers.tick(now)
    finally:
        if client is not None:
            client.close()


def connect_wifi(cfg):
    """Join cfg's Wi-Fi as a station and wait for it (forever: the flippers stay lowered meanwhile)."""
    wlan = network.WLAN(network.STA_IF)
    wlan.active(True)
    if not wlan.isconnected():
        wlan.connect(cfg.WIFI_SSID, cfg.WIFI_PASSWORD)
        waited = 0
        while not wlan.isconnected():
            sleep_ms(WIFI_POLL_MS)
            waited += WIFI_POLL_MS
            if waited % 5000 == 0:
                print("flippers: still joining", cfg.WIFI_SSID)
    return wlan


def main(stop=None):
    """Boot: lower both flippers, join Wi-Fi, serve UDP (and with config.TCP also TCP) on config.PORT; lower
    both again on any exit (Ctrl-C too)."""
    flippers = make_flippers(config)  # before Wi-Fi, so the servos take their rest position at power-up
    wlan = connect_wifi(config)
    addr = socket.getaddrinfo("0.0.0.0", config.PORT)[0][-1]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener = None
    try:
        sock.bind(addr)
        if config.TCP:
            listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a soft reset can bind it again
            listener.bind(addr)
            listener.listen(1)
        print("flippers: listening on", wlan.ifconfig()[0], "UDP" + (" and TCP" if config.TCP else ""),
              "port", config.PORT)
        serve(sock, flippers, stop=stop, listener=listener)
    finally:
        # PWM keeps its last duty after the program ends: never leave a flipper raised
        flippers.lower_all()
        sock.close()
        if listener is not None:
            listener.close()


if __name__ == "__main__":  # MicroPython runs main.py as __main__ at boot; tests import it under another name
    main()
