"""SpiNNaker live mode without a board.

The generated script's ``--live`` bridge (``run_live`` / ``LiveBridge``) runs with a REAL
sPyNNaker ``SpynnakerLiveSpikesConnection`` against a loopback peer that plays, at the packet
level and with spinnman's own message classes,

- the toolchain's side of the notification protocol (database location, confirmation,
  start / resume, pause / stop) on the connection's notify port, and
- the board's side of the live protocol on ``(board IP, 17893)``: it answers the connection's
  IP-tag SCP request, parses the SDP-wrapped EIEIO spikes the connection injects, and sends
  live-output EIEIO packets with time-step payloads to the tag's target.

The database the connection reads is the one the real toolchain writes for the deployment's
own live set-up (``build(sim, live=True)`` + ``activate_live_output``) in a virtual-board run
(a subprocess; sPyNNaker keeps global state per process). On a virtual SpiNN-5 board the
Ethernet chip's address is 127.0.0.0, so the peer binds 127.0.0.0:17893 — the connection's
port is fixed (spinnman's ``SCP_SCAMP_PORT``).
"""

import importlib.util
import os
import queue
import shutil
import socket
import sqlite3
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from backends.spinnaker import write_deployment
from snn_graph import LIF, TDE, AllToAll, Graph, OneToOne, Population, Projection, SpikeSource

spinnman = pytest.importorskip("spinnman")

from spinn_front_end_common.utilities.database import DatabaseReader  # noqa: E402
from spinnman.constants import SCP_SCAMP_PORT  # noqa: E402
from spinnman.messages.eieio import EIEIOType, read_eieio_command_message, read_eieio_data_message  # noqa: E402
from spinnman.messages.eieio.command_messages import (NotificationProtocolDatabaseLocation,  # noqa: E402
                                                      NotificationProtocolPauseStop,
                                                      NotificationProtocolStartResume)
from spinnman.messages.eieio.data_messages import EIEIODataHeader, EIEIODataMessage  # noqa: E402
from spinnman.messages.scp.enums import SCPCommand, SCPResult  # noqa: E402
from spinnman.messages.scp.impl import IPTagSet  # noqa: E402
from spinnman.messages.sdp import SDPFlag, SDPHeader, SDPMessage  # noqa: E402

TIMEOUT = 5.0  # s: how long any one packet may take (generous; nothing asserts speed)
LPG_LABEL = "LiveSpikeReceiver"  # sPyNNaker's default live packet gatherer
N_LATENCY = 50


def live_graph() -> Graph:
    """Two sources of different sizes (256, 8) -> TDE map (256) -> readout (8)."""
    tde = TDE(cm=0.25, tau_m=10.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-85.0, v_thresh=-50.0, tau_syn_E=20.0,
              tau_syn_E2=7.0, tau_syn_I=15.0, scaling_factor=100.0)
    lif = LIF(cm=0.25, tau_m=10.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-70.0, v_thresh=-50.0, tau_syn_E=5.0,
              tau_syn_I=9.0)
    pops = {"cam": Population("cam", (16, 16), SpikeSource()), "cue": Population("cue", (8,), SpikeSource()),
            "map": Population("map", (16, 16), tde), "out": Population("out", (8,), lif)}
    projs = [Projection("cam", "map", OneToOne(), "facilitation", 0.2, 1.0),
             Projection("cue", "map", AllToAll(), "trigger", 0.3, 1.0),
             Projection("map", "out", AllToAll(), "excitatory", 0.05, 1.0)]
    return Graph(pops, projs, 1.0, "live_test")


# The deployment's own live set-up, mapped on a virtual SpiNN-5 board by the real toolchain; the
# toolchain's database notification (NotificationProtocolDatabaseLocation) tells where the database is.
_WRITE_DATABASE = r"""
import importlib.util, shutil, socket, sys
from spinnman.constants import EIEIO_COMMAND_IDS
from spinnman.messages.eieio.command_messages import EIEIOCommandHeader, NotificationProtocolDatabaseLocation

script, copy_to = sys.argv[1], sys.argv[2]
spec = importlib.util.spec_from_file_location("deploy", script)
mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)
notify = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
notify.bind(("127.0.0.1", 0))
notify.settimeout(60)
mod.PORTS["spynnaker_notify"] = notify.getsockname()[1]  # a free port, not the deployment's 19999
import pyNN.spiNNaker as sim

sim.setup(timestep=mod.DT)
pops, _ = mod.build(sim, None, live=True)
mod.activate_live_output(sim, pops)
sim.run(10)  # virtual: maps, writes the database, notifies; nothing executes
data, toolchain = notify.recvfrom(65536)
assert EIEIOCommandHeader.from_bytestring(data, 0).command == EIEIO_COMMAND_IDS.DATABASE.value, data[:2]
path = data[2:].decode()
shutil.copy(path, copy_to)
notify.sendto(NotificationProtocolDatabaseLocation().bytestring, toolchain)  # "read it"
sim.end()
print("DATABASE", path)
"""


@pytest.fixture(scope="module")
def live_deployment(tmp_path_factory):
    """(generated script path, database the real toolchain wrote for its live mode)."""
    root = tmp_path_factory.mktemp("spinnaker_live")
    script = write_deployment(live_graph(), root / "deployment")
    cfg = root / "config"
    cfg.mkdir()
    (cfg / ".spynnaker.cfg").write_text(
        "[Machine]\nvirtual_board = True\nversion = 5\n\n"
        f"[Reports]\ndefault_report_file_path = {root / 'reports'}\nmax_reports_kept = 1\n")
    (root / "home").mkdir()
    env = dict(os.environ, XDG_CONFIG_HOME=str(cfg), HOME=str(root / "home"))
    db = root / "input_output_database.sqlite3"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _WRITE_DATABASE, str(script), str(db)], cwd=root,
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and db.is_file(), (proc.stdout[-3000:], proc.stderr[-3000:])
    print(f"\nvirtual-board run wrote the live database in {time.perf_counter() - t0:.1f} s")
    return script, db


def load_script(path):
    spec = importlib.util.spec_from_file_location(f"deploy_{id(path)}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Toolchain:
    """The toolchain's side of the notification protocol (as NotificationProtocol sends it)."""

    def __init__(self, notify_port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(TIMEOUT)
        self.addr = ("127.0.0.1", notify_port)
        self.stopped = False

    def database_ready(self, path):
        self.sock.sendto(NotificationProtocolDatabaseLocation(str(path)).bytestring, self.addr)
        msg = read_eieio_command_message(self.sock.recv(1024), 0)  # the connection read it
        assert isinstance(msg, NotificationProtocolDatabaseLocation) and msg.database_path is None

    def start(self):
        self.sock.sendto(NotificationProtocolStartResume().bytestring, self.addr)

    def stop(self):
        self.sock.sendto(NotificationProtocolPauseStop().bytestring, self.addr)
        self.stopped = True

    def close(self):
        self.sock.close()


class BoardPeer:
    """The board's side of sPyNNaker's live protocol, on (the database's board IP, 17893).

    Reads the database with sPyNNaker's own DatabaseReader; answers IP-tag SCP requests
    (CMD_IPTAG set, use_sender) with an SCP OK; parses the SDP-wrapped EIEIO spikes the
    connection injects (queued as (label of the core, EIEIO type, keys, arrival time)); sends
    live output to the tag's target the way a LivePacketGather does."""

    def __init__(self, db_path, sources, outputs):
        with DatabaseReader(str(db_path)) as db:
            self.core_label = {}
            for label in sources:
                (x, y, p), = db.get_placements(label)  # one core per injector here
                self.core_label[(x, y, p)] = label
                ip = db.get_ip_address(x, y)
            self.atom_to_key = {label: db.get_atom_id_to_key_mapping(label) for label in outputs}
            self.output_tags = {label: db.get_live_output_details(label, LPG_LABEL) for label in outputs}
        self.ip = ip
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((ip, SCP_SCAMP_PORT))  # raises OSError if taken
        except OSError:
            self.sock.close()
            raise
        self.sock.settimeout(0.05)
        self.injected = queue.Queue()
        self.tag_requests = []
        self.tag_target = None
        self.tag_set = threading.Event()
        self.errors = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="board peer", daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                break
            t = time.perf_counter()
            try:
                self._handle(data, addr, t)
            except Exception as e:  # reported by the test, not lost in a thread
                self.errors.append(repr(e))

    def _handle(self, data, addr, t):
        assert data[:2] == b"\0\0", data[:2]  # the two pad bytes in front of SDP over UDP
        sdp = SDPMessage.from_bytestring(data, 2)
        h = sdp.sdp_header
        if h.destination_port == 0:  # SCP to SCAMP
            command, seq = struct.unpack_from("<2H", data, sdp.offset)
            arg1, arg2, arg3 = struct.unpack_from("<3I", data, sdp.offset + 4)
            assert command == SCPCommand.CMD_IPTAG.value and (arg1 >> 16) & 0xF == 1, (command, hex(arg1))
            self.tag_requests.append({"chip": (h.destination_chip_x, h.destination_chip_y), "tag": arg1 & 0xFF,
                                      "strip": bool(arg1 >> 28 & 1), "use_sender": bool(arg1 >> 30 & 1),
                                      "flags": h.flags})
            self.tag_target = addr  # use_sender: the tag points at whoever asked
            reply = b"\0\0" + SDPMessage(
                SDPHeader(flags=SDPFlag.REPLY_NOT_EXPECTED, tag=0xFF, destination_port=h.source_port,
                          destination_cpu=h.source_cpu, destination_chip_x=h.source_chip_x,
                          destination_chip_y=h.source_chip_y, source_port=0, source_cpu=0,
                          source_chip_x=h.destination_chip_x, source_chip_y=h.destination_chip_y),
                data=struct.pack("<2HI", SCPResult.RC_OK.value, seq, arg1 & 0xFF)).bytestring
            IPTagSet(0, 0, [0, 0, 0, 0], 0, 0).get_scp_response().read_bytestring(reply, 2)  # spinnman accepts it
            self.sock.sendto(reply, addr)
            self.tag_set.set()
            return
        assert h.flags == SDPFlag.REPLY_NOT_EXPECTED and h.destination_port == 1, (h.flags, h.destination_port)
        msg = read_eieio_data_message(data, sdp.offset)
        keys = []
        while msg.is_next_element:
            keys.append(msg.next_element.key)
        label = self.core_label[(h.destination_chip_x, h.destination_chip_y, h.destination_cpu)]
        self.injected.put((label, msg.eieio_header.eieio_type, keys, t))

    def receive_injected(self, n_ids):
        """(label, ids, first arrival) of the next n_ids injected ids (sPyNNaker splits >127 ids)."""
        label, ids, first = None, [], None
        while len(ids) < n_ids:
            got, kind, keys, t = self.injected.get(timeout=TIMEOUT)
            assert kind == EIEIOType.KEY_16_BIT  # neuron ids as 16-bit keys, the injector adds its base key
            assert label in (None, got), (label, got)
            label, first = got, first or t
            ids += keys
        return label, ids, first

    def send_live_output(self, spikes, time_step, fmt="prefix"):
        """One LivePacketGather packet: spikes = [(label, neuron id)], keys from the database.

        fmt "prefix": sPyNNaker's default live output (activate_live_output_for: KEY_32_BIT,
        time step as payload prefix, T flag); "payload": KEY_PAYLOAD_32_BIT, time as each payload."""
        assert self.tag_target is not None, "no IP tag set yet"
        if fmt == "prefix":
            msg = EIEIODataMessage.create(EIEIOType.KEY_32_BIT, timestamp=time_step)
            for label, i in spikes:
                msg.add_key(self.atom_to_key[label][i])
        else:
            msg = EIEIODataMessage(EIEIODataHeader(EIEIOType.KEY_PAYLOAD_32_BIT, is_time=True))
            for label, i in spikes:
                msg.add_key_and_payload(self.atom_to_key[label][i], time_step)
        t = time.perf_counter()
        self.sock.sendto(msg.bytestring, self.tag_target)  # the tag strips SDP: bare EIEIO
        return t

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


class Host:
    """The host program's side of the UDP bridge."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(TIMEOUT)
        self.port = self.sock.getsockname()[1]

    def send(self, data, port):
        t = time.perf_counter()
        self.sock.sendto(data, ("127.0.0.1", port))
        return t

    def recv(self):
        data = self.sock.recv(65536)
        return data, time.perf_counter()

    def close(self):
        self.sock.close()


def start_session(peer, toolchain, host, db):
    """Toolchain notifies -> the connection reads the database and sets its tag -> start."""
    toolchain.database_ready(db)
    assert peer.tag_set.wait(TIMEOUT), "the connection never reprogrammed its IP tag"
    toolchain.start()
    data, _ = host.recv()
    assert data == struct.pack("<BBH", 0, 0, 0xFFFF), data  # the start marker


def check_injection(mod, peer, host, bridge_in):
    """Every source: host datagram -> the ids arrive on that source's core, as 16-bit EIEIO keys."""
    rng = np.random.default_rng(3)
    for index, label in enumerate(mod.SOURCES):
        size = mod.SOURCES[label]["size"]
        for n in (1, min(size, 200)):
            ids = np.sort(rng.choice(size, n, replace=False)).astype(np.uint16)
            host.send(mod.pack_spikes(index, ids), bridge_in)
            got_label, got, _ = peer.receive_injected(n)
            assert got_label == label and got == ids.tolist(), (label, n)


def check_live_output(mod, peer, host):
    """Board live output -> pack_spikes(population index, ids, time step) datagrams to the host."""
    sizes = {label: len(peer.atom_to_key[label]) for label in mod.LIVE_OUTPUT}
    for fmt in ("prefix", "payload"):
        for step, label in enumerate(mod.LIVE_OUTPUT, start=3):
            ids = sorted(set(np.linspace(0, sizes[label] - 1, min(sizes[label], 31)).astype(int).tolist()))
            peer.send_live_output([(label, i) for i in ids], step, fmt)
            data, _ = host.recv()
            assert data == mod.pack_spikes(mod.LIVE_OUTPUT.index(label), ids, step), (fmt, label)
            assert mod.unpack_spikes(data, with_time=True)[1] == step
        # one packet holding both populations at one time step: one datagram per population
        a, b = mod.LIVE_OUTPUT
        peer.send_live_output([(a, 1), (b, 2), (a, 5)], 70000, fmt)
        got = {host.recv()[0] for _ in range(2)}
        assert got == {mod.pack_spikes(0, [1, 5], 70000), mod.pack_spikes(1, [2], 70000)}, fmt


def measure_latency(mod, peer, host, bridge_in):
    label = next(iter(mod.SOURCES))
    up, down = [], []
    for k in range(N_LATENCY):
        ids = [k % mod.SOURCES[label]["size"]]
        t0 = host.send(mod.pack_spikes(0, ids), bridge_in)
        _, got, t1 = peer.receive_injected(1)
        assert got == ids
        up.append(t1 - t0)
    out = mod.LIVE_OUTPUT[0]
    for k in range(N_LATENCY):
        t0 = peer.send_live_output([(out, k % len(peer.atom_to_key[out]))], 100 + k)
        data, t1 = host.recv()
        assert mod.unpack_spikes(data, with_time=True)[1] == 100 + k
        down.append(t1 - t0)
    return float(np.median(up)) * 1e3, float(np.median(down)) * 1e3


def relocated(db, ip, tmp_path):
    """A copy of the toolchain's database with the board at another loopback address (used only
    when another process holds port 17893 on the virtual board's own 127.0.0.0)."""
    out = tmp_path / f"database_{ip}.sqlite3"
    shutil.copy(db, out)
    with sqlite3.connect(out) as c:
        (old,), = set(c.execute("SELECT ip_address FROM Machine_chip WHERE ip_address IS NOT NULL"))
        c.execute("UPDATE Machine_chip SET ip_address = ? WHERE ip_address = ?", (ip, old))
        c.execute("UPDATE IP_tags SET board_address = ? WHERE board_address = ?", (ip, old))
    c.close()
    return out


def wait_for(condition, timeout=TIMEOUT):
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            return False
        time.sleep(0.005)
    return True


def wait_threads_gone(prefixes, timeout=6.0):
    """sPyNNaker's DatabaseConnection thread polls its closed socket every 3 s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        left = [t.name for t in threading.enumerate() if t.name.startswith(prefixes) and t.is_alive()]
        if not left:
            return []
        time.sleep(0.05)
    return left


@pytest.fixture
def loopback(live_deployment, tmp_path, monkeypatch):
    """The generated script as a module with free ports, a board peer, a toolchain and a host."""
    script, db = live_deployment
    cfg = tmp_path / "config"  # in case anything in sPyNNaker reads its configuration
    cfg.mkdir()
    (cfg / ".spynnaker.cfg").write_text("[Machine]\nvirtual_board = True\nversion = 5\n")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(cfg))
    monkeypatch.chdir(tmp_path)
    mod = load_script(script)
    mod.PORTS.update(spynnaker_notify=free_port(), bridge_in=free_port())
    peer, tried = None, []
    for ip in [None] + [f"127.0.0.{n}" for n in range(2, 12)]:
        try:
            peer_db = db if ip is None else relocated(db, ip, tmp_path)
            peer = BoardPeer(peer_db, list(mod.SOURCES), mod.LIVE_OUTPUT)
            break
        except OSError as e:
            tried.append(f"{ip or 'the database address'}: {e}")
    if peer is None:
        pytest.skip(f"the board's side needs UDP port {SCP_SCAMP_PORT} (spinnman's fixed SCAMP port, where the "
                    f"connection sends) on a loopback address; all taken: {'; '.join(tried)}")
    db = peer_db
    toolchain, host = Toolchain(mod.PORTS["spynnaker_notify"]), Host()
    mod.PORTS["bridge_out"] = host.port
    yield SimpleNamespace(mod=mod, db=db, peer=peer, toolchain=toolchain, host=host)
    if not toolchain.stopped:  # the test stopped half-way: release the connection's notification thread
        toolchain.stop()
    toolchain.close()
    host.close()
    peer.close()
    assert not peer.errors, peer.errors
    left = wait_threads_gone(("SpyNNakerDatabaseConnection", "live bridge", "board peer", "start_resume callback",
                              "pause_stop callback"))
    assert not left, f"threads left running: {left}"


def test_run_live_bridges_host_and_board_through_a_real_live_connection(loopback, capsys):
    """The production path: run_live builds the real SpynnakerLiveSpikesConnection, registers the
    bridge and calls sim.run(duration); here sim.run is the session the board and toolchain play."""
    from spynnaker.pyNN.connections import SpynnakerLiveSpikesConnection

    lb = loopback
    mod, peer, toolchain, host = lb.mod, lb.peer, lb.toolchain, lb.host
    activated, result = [], {}

    def session(duration_ms):
        result["duration"] = duration_ms
        start_session(peer, toolchain, host, lb.db)
        check_injection(mod, peer, host, mod.PORTS["bridge_in"])
        check_live_output(mod, peer, host)
        result["latency"] = measure_latency(mod, peer, host, mod.PORTS["bridge_in"])
        host.send(b"\x00", mod.PORTS["bridge_in"])  # malformed: skipped, reported at the end
        host.send(mod.pack_spikes(0, [7]), mod.PORTS["bridge_in"])
        assert peer.receive_injected(1)[1] == [7]
        toolchain.stop()

    sim = SimpleNamespace(
        run=session,
        external_devices=SimpleNamespace(
            SpynnakerLiveSpikesConnection=SpynnakerLiveSpikesConnection,
            activate_live_output_for=lambda pop, **kw: activated.append((pop, kw))))
    pops = {label: f"<population {label}>" for label in mod.LIVE_OUTPUT}
    mod.run_live(sim, pops, 1234.0)
    assert result["duration"] == 1234.0
    assert "skipped malformed host datagrams {'short': 1}, 0 refused injection(s)" in capsys.readouterr().err
    assert activated == [(pops[label], {"database_notify_port_num": mod.PORTS["spynnaker_notify"]})
                         for label in mod.LIVE_OUTPUT]
    # the connection pointed one stripping tag, the database's, at itself
    tags = {(t["chip"], t["tag"], t["strip"], t["use_sender"]) for t in peer.tag_requests}
    want = {((x, y), tag, True, True) for _, _, _, _, tag, x, y in peer.output_tags.values()}
    assert tags == want, (tags, want)
    assert all(strip for _, _, strip, *_ in peer.output_tags.values())
    up, down = result["latency"]
    with capsys.disabled():
        print(f"\nlive bridge latency over loopback, median of {N_LATENCY}: host -> board {up:.3f} ms, "
              f"board -> host {down:.3f} ms (board IP {peer.ip})")
    # run_live closed the bridge: its input port is free again
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", mod.PORTS["bridge_in"]))


def test_malformed_host_datagrams_are_counted_and_skipped(loopback):
    lb = loopback
    mod, peer, toolchain, host = lb.mod, lb.peer, lb.toolchain, lb.host
    from spynnaker.pyNN import external_devices

    conn = mod.live_connection(external_devices)
    bridge = mod.LiveBridge(conn, in_port=0, out_port=host.port)
    try:
        bridge.register()
        start_session(peer, toolchain, host, lb.db)
        sizes = [s["size"] for s in mod.SOURCES.values()]
        bad = {
            "short": [b"", b"\x00", b"\x00\x00\x01"],
            "length": [struct.pack("<BBH", 0, 0, 3) + b"\x01\x00",  # says 3 ids, holds 1
                       mod.pack_spikes(0, [1, 2]) + b"\x00",  # a stray byte
                       struct.pack("<BBH", 0, 0, 0xFFFF)],  # the start marker is board -> host only
            "source": [mod.pack_spikes(len(sizes), [0]), mod.pack_spikes(255, [0])],
            "range": [mod.pack_spikes(1, [sizes[1]]), mod.pack_spikes(0, [0, sizes[0]]),
                      mod.pack_spikes(1, [0, 65535])],
        }
        for k, (reason, datagrams) in enumerate(bad.items()):
            for d in datagrams:
                host.send(d, bridge.in_port)
            # a valid datagram right after each kind still gets through, and only it
            ids = [k, sizes[1] - 1]
            host.send(mod.pack_spikes(1, ids), bridge.in_port)
            label, got, _ = peer.receive_injected(2)
            assert (label, got) == (list(mod.SOURCES)[1], ids), reason
        host.send(mod.pack_spikes(0, []), bridge.in_port)  # empty: valid, nothing to inject
        host.send(mod.pack_spikes(0, [sizes[0] - 1]), bridge.in_port)
        assert peer.receive_injected(1)[1] == [sizes[0] - 1]
        assert wait_for(lambda: bridge.counts["spikes_in"] == 2 * len(bad) + 1), bridge.counts
        assert dict(bridge.malformed) == {reason: len(d) for reason, d in bad.items()}
        assert bridge.counts["datagrams_in"] == sum(map(len, bad.values())) + len(bad) + 2
        assert peer.injected.empty()  # nothing malformed reached the board
        toolchain.stop()
        assert bridge.paused.wait(TIMEOUT)
    finally:
        bridge.stop()
        conn.close()
    assert not bridge._pump_thread


def test_bridge_survives_a_connection_that_cannot_send_and_stops_promptly(live_deployment, tmp_path):
    """Injections the connection refuses (no database read yet) are counted; stop() ends the pump
    within a receive timeout, closes both sockets, and is idempotent."""
    mod = load_script(live_deployment[0])

    class NotReady:
        def send_spikes(self, label, ids):
            raise KeyError(label)  # what LiveEventConnection raises before it read the database

    host = Host()
    bridge = mod.LiveBridge(NotReady(), in_port=0, out_port=host.port)
    try:
        bridge.on_start()
        assert host.recv()[0] == struct.pack("<BBH", 0, 0, 0xFFFF)
        for _ in range(3):
            host.send(mod.pack_spikes(0, [1]), bridge.in_port)
        assert wait_for(lambda: bridge.counts["send_errors"] == 3), bridge.counts
        assert bridge._pump_thread.is_alive() and bridge.counts["datagrams_in"] == 3 and not bridge.malformed
        bridge.forward(mod.LIVE_OUTPUT[1], 9, [4, 2])
        assert host.recv()[0] == mod.pack_spikes(1, [4, 2], 9)
    finally:
        thread = bridge._pump_thread
        t0 = time.perf_counter()
        bridge.stop()
        assert time.perf_counter() - t0 < 2.0 and not thread.is_alive()
        bridge.stop()
        host.close()
    bridge.forward(mod.LIVE_OUTPUT[0], 1, [0])  # after stop: counted, not raised
    assert bridge.counts["forward_errors"] == 1
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", bridge.in_port))


def test_readme_documents_the_malformed_datagram_rule(live_deployment):
    text = (Path(live_deployment[0]).parent / "README.md").read_text()
    assert "skipped and counted" in text and "17893" in text


def test_pinball_deployment_bridge_uses_its_own_sources_and_outputs(tmp_path):
    """The pinball deployment (snn-compile -o): one 128 x 128 source, three live outputs; the same
    bridge, with any connection-like object (here a recorder) in place of sPyNNaker's."""
    from snn_compile.cli import main as cli

    root = Path(__file__).resolve().parents[1]
    assert cli([str(root / "pinball_model/pinball.yaml"), "--target", "spinnaker", "-o", str(tmp_path / "d")]) == 0
    mod = load_script(tmp_path / "d" / "run_pinball.py")
    assert list(mod.SOURCES) == ["input"] and mod.SOURCES["input"]["size"] == 128 * 128

    class Recorder:
        def __init__(self):
            self.sent, self.receive, self.start, self.pause = queue.Queue(), [], [], []

        def send_spikes(self, label, ids):
            self.sent.put((label, ids))

        def add_receive_callback(self, label, callback):
            self.receive.append(label)

        def add_start_resume_callback(self, label, callback):
            self.start.append(label)

        def add_pause_stop_callback(self, label, callback):
            self.pause.append(label)

    conn, host = Recorder(), Host()
    bridge = mod.LiveBridge(conn, in_port=0, out_port=host.port)
    try:
        bridge.register()
        assert conn.receive == mod.LIVE_OUTPUT and conn.start == conn.pause == ["input"]
        bridge.on_start("input", conn)
        assert host.recv()[0] == struct.pack("<BBH", 0, 0, 0xFFFF)
        for d in (mod.pack_spikes(0, [16384]), mod.pack_spikes(1, [0]), mod.pack_spikes(0, [0, 127, 16383])):
            host.send(d, bridge.in_port)
        assert conn.sent.get(timeout=TIMEOUT) == ("input", [0, 127, 16383])
        assert dict(bridge.malformed) == {"range": 1, "source": 1}
        bridge.forward("angle_readout", 42, [35])
        assert host.recv()[0] == mod.pack_spikes(2, [35], 42)
    finally:
        bridge.stop()
        host.close()


def test_any_host_datagram_is_injected_whole_or_counted_as_malformed(live_deployment):
    """Property (hypothesis): for arbitrary bytes, the bridge's check gives either a source with ids all inside
    it (and the datagram is exactly what pack_spikes makes of them) or a reason; handle() never raises."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    mod = load_script(live_deployment[0])

    class Sink:
        def __init__(self):
            self.sent = []

        def send_spikes(self, label, ids):
            self.sent.append((label, ids))

    sink = Sink()
    bridge = mod.LiveBridge(sink, in_port=0, out_port=1)
    sizes = {s: mod.SOURCES[s]["size"] for s in mod.SOURCES}
    reasons = {"short", "length", "source", "range"}
    valid = st.builds(lambda i, ids: mod.pack_spikes(i, ids), st.integers(0, len(sizes) - 1),
                      st.lists(st.integers(0, 7), max_size=20))

    @settings(max_examples=300, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(st.one_of(st.binary(max_size=80), valid))
    def check(data):
        label, ids = bridge.check(data)
        if ids is None:
            assert label in reasons
            assert bridge.handle(data) is False
        else:
            assert label in sizes and all(0 <= i < sizes[label] for i in ids.tolist())
            assert mod.pack_spikes(list(sizes).index(label), ids) == data
            assert bridge.handle(data) is True

    try:
        check()
    finally:
        bridge.stop()
    assert sink.sent and sum(bridge.malformed.values()) > 0
