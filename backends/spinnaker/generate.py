"""Write a self-contained sPyNNaker deployment of a graph.

``write_deployment(graph, out_dir)`` writes:

- ``run_<name>.py``: a readable PyNN script (``import pyNN.spiNNaker as sim``),
  one ``sim.Population`` per IR population and one ``sim.Projection`` per IR
  projection, named as in the YAML (and so as in the paper). It needs only
  numpy and sPyNNaker, not snn-compile. Offline mode: events file ->
  ``SpikeSourceArray`` -> record -> the spikes npz every target writes.
  Live mode: sPyNNaker's live spike injection and live output, bridged to UDP
  for a host-side closed loop (protocol in the README).
- ``connections/<projection>.npz``: each projection's expansion (pre, post,
  weight magnitude in nA, delay in ms), loaded by ``FromListConnector``.
- ``network.json``: what the script builds (sizes, cell types, receptors, files).
- ``spynnaker.cfg.template``: the board configuration to copy to ``~/.spynnaker.cfg``.
- ``README.md``: how to run it on a board.

Names, parameters, receptors, weight signs and units come from
:mod:`backends.spinnaker.translation`.
"""

from __future__ import annotations

import inspect
import json
import re
import textwrap
from pathlib import Path

import numpy as np

from snn_graph.atomic import atomic_path, write_text
from snn_graph.cache import provenance
from snn_graph.graph import Graph, Population

from .board import board_configured
from .translation import (LIVE_SOURCE, WEIGHT_SIGN, cell_type, pynn_parameters, pynn_receptor,
                          weight_factor)

SPYNNAKER_VERSION = "1!7.4.1"
PYNN_VERSION = "0.13.0"
#: Live I/O ports (sPyNNaker database notification / UDP bridge to the host loop).
LIVE_PORTS = {"spynnaker_notify": 19999, "bridge_in": 17893, "bridge_out": 17894}


def file_stem(label: str) -> str:
    """A projection label as a file name: 'ds_0->ds_wta' -> 'ds_0__ds_wta'."""
    return re.sub(r"[^A-Za-z0-9_.]+", "__", label).strip("_")


def script_name(graph: Graph) -> str:
    return f"run_{file_stem(graph.name or 'network')}.py"


def projection_labels(graph: Graph) -> list[str]:
    """A unique label per projection (PyNN labels and file names must not collide):
    the IR label, plus ':receptor' and then '#k' where two projections would share one."""
    base = [p.label for p in graph.projections]
    labels = [f"{p.label}:{p.receptor}" if base.count(p.label) > 1 else p.label for p in graph.projections]
    seen: dict[str, int] = {}
    out = []
    for label in labels:
        k = seen.get(label, 0)
        seen[label] = k + 1
        out.append(label if labels.count(label) == 1 else f"{label}#{k}")
    return out


def _fmt(v: float) -> str:
    """A number as the script writes it: Python's shortest text that reads back as the very float."""
    return repr(float(v))


def _layers(graph: Graph) -> list[list[str]]:
    """Populations grouped by feed-forward depth, in layer order."""
    depth: dict[str, int] = {}
    for name in graph.layer_order():
        ins = [p.pre for p in graph.projections if p.post == name and not p.recurrent and p.pre != name]
        depth[name] = 1 + max((depth[i] for i in ins), default=-1)
    groups: dict[int, list[str]] = {}
    for name in graph.layer_order():
        groups.setdefault(depth[name], []).append(name)
    return [groups[k] for k in sorted(groups)]


def _population_code(graph: Graph, name: str) -> str:
    pop = graph.populations[name]
    ct = cell_type(pop.model.kind)
    shape = "x".join(map(str, pop.shape))
    if pop.is_source:
        return (f"    # {name}: {shape} = {pop.size:,} spike sources "
                f"({pop.model.polarity} events; neuron = y * {pop.shape[-1]} + x"
                f"{' + H * W for ON' if pop.model.polarity == 'channels' else ''})\n"
                f"    pops[{name!r}] = sim.Population(\n"
                f"        {pop.size}, source_cell(sim, {name!r}, spike_times, live), label={name!r})\n")
    params, initial = pynn_parameters(pop)
    args = textwrap.fill(", ".join(f"{k}={_fmt(v)}" for k, v in params.items()), 96,
                         initial_indent=" " * 12, subsequent_indent=" " * 12)
    per_neuron = {ct.initial[Population.INITIAL[var]] for var in pop.initial}  # PyNN state names
    init = ", ".join(f"{k!r}: initial_state({name!r}, {k!r})" if k in per_neuron else f"{k!r}: {_fmt(v)}"
                     for k, v in initial.items())
    return (f"    # {name}: {shape} = {pop.size:,} {pop.model.kind} neurons ({ct.pynn})\n"
            f"    pops[{name!r}] = sim.Population(\n"
            f"        {pop.size}, sim.{ct.pynn}(\n"
            f"{args}),\n"
            f"        initial_values={{{init}}}, label={name!r})\n")


def _projection_code(graph: Graph, proj, label: str, n_syn: int, delays: str) -> str:
    post = graph.populations[proj.post]
    receptor = pynn_receptor(post, proj.receptor)
    conn = proj.connector.to_dict()
    desc = conn.pop("type")
    args = ", ".join(f"{k}={v}" for k, v in conn.items())
    comment = (f"    # {label}: {desc}({args}), {proj.receptor} -> {receptor!r}, weight {proj.weight:g} nA, "
               f"delay {delays} ms, {n_syn:,} synapses")
    if n_syn == 0:  # sPyNNaker takes no empty connection list, and the projection changes nothing
        return comment + ": none to build\n"
    return (f"{comment}\n"
            f"    projs[{label!r}] = sim.Projection(\n"
            f"        pops[{proj.pre!r}], pops[{proj.post!r}], sim.FromListConnector(connections({file_stem(label)!r})),\n"
            f"        synapse_type=sim.StaticSynapse(), receptor_type={receptor!r}, label={label!r})\n")


def write_deployment(graph: Graph, out_dir, source_file: str | None = None) -> Path:
    """Write the deployment of ``graph`` into ``out_dir``; returns the script path."""
    out = Path(out_dir)
    (out / "connections").mkdir(parents=True, exist_ok=True)
    dt = graph.dt
    layers = _layers(graph)
    pop_code, proj_code, projections = [], [], []
    for k, names in enumerate(layers):
        pop_code.append(f"    # ---- layer {k}: {', '.join(names)} ----\n")
        pop_code += [_population_code(graph, n) for n in names]
    for proj, label in zip(graph.projections, projection_labels(graph)):
        syn = graph.expand(proj)
        post = graph.populations[proj.post]
        sign = WEIGHT_SIGN[proj.receptor] * weight_factor(post, dt)
        delay_ms = syn.delay.astype(np.float64) * dt
        with atomic_path(out / "connections" / f"{file_stem(label)}.npz") as tmp:
            np.savez_compressed(tmp, pre=syn.pre.astype(np.uint32), post=syn.post.astype(np.uint32),
                                weight=sign * syn.weight.astype(np.float64), delay=delay_ms)
        lo, hi = (delay_ms.min(), delay_ms.max()) if len(syn) else (proj.delay, proj.delay)
        d = f"{lo:g}" if lo == hi else f"{lo:g}-{hi:g}"
        proj_code.append(_projection_code(graph, proj, label, len(syn), d))
        projections.append({"label": label, "pre": proj.pre, "post": proj.post,
                            "receptor": proj.receptor, "pynn_receptor": pynn_receptor(post, proj.receptor),
                            "connector": proj.connector.kind, "synapses": int(len(syn)),
                            "file": f"connections/{file_stem(label)}.npz"})
    for pop in graph.populations.values():  # per-neuron initial state, by PyNN state name
        if pop.initial:
            (out / "initial").mkdir(exist_ok=True)
            names = cell_type(pop.model.kind).initial
            with atomic_path(out / "initial" / f"{file_stem(pop.name)}.npz") as tmp:
                np.savez_compressed(tmp, **{names[Population.INITIAL[var]]: a for var, a in pop.initial.items()})
    current_code = []
    for k, c in enumerate(graph.currents):  # each as sPyNNaker's StepCurrentSource (times in ms, amplitudes in nA)
        (out / "currents").mkdir(exist_ok=True)
        arrays = {"times": c.steps * dt, "amplitudes": c.amplitudes}
        if c.neurons is not None:
            arrays["neurons"] = c.neurons
        with atomic_path(out / "currents" / f"{k}.npz") as tmp:
            np.savez_compressed(tmp, **arrays)
        changes = f"{len(c.steps)} change{'s' if len(c.steps) != 1 else ''}"
        current_code.append(f"    current(sim, pops[{c.population!r}], {k})  # {c.label}: {changes}\n")
    sources = {p.name: {"width": int(p.shape[-1]), "height": int(p.shape[-2]) if len(p.shape) >= 2 else 1,
                        "polarity": p.model.polarity, "size": p.size} for p in graph.sources()}
    neurons = [n for n in graph.layer_order() if not graph.populations[n].is_source]
    # the final readouts feed no other population (feedback, marked recurrent, does not count)
    readouts = [n for n in neurons if not any(p.pre == n and p.post != n and not p.recurrent for p in graph.projections)]
    live_out = list(dict.fromkeys(neurons[:1] + readouts))  # position (first map) + final readouts
    network = {
        "name": graph.name, "dt_ms": dt, "generated_from": source_file,
        "spynnaker": SPYNNAKER_VERSION, "pynn": PYNN_VERSION,
        "populations": [{"name": n, "shape": list(graph.populations[n].shape),
                         "size": graph.populations[n].size, "model": graph.populations[n].model.kind,
                         "pynn": cell_type(graph.populations[n].model.kind).pynn} for n in graph.layer_order()],
        "projections": projections, "sources": sources, "record": neurons, "live_output": live_out,
        "live_ports": LIVE_PORTS,
    }
    written_by = provenance()
    write_text(out / "network.json", json.dumps({**network, "written_by": written_by}, indent=2) + "\n")
    script = out / script_name(graph)
    write_text(script, _SCRIPT.format(
        name=graph.name, n_neurons=f"{graph.n_neurons:,}", n_pops=len(graph.populations),
        n_proj=len(graph.projections), source=source_file or "(built in Python)", script=script.name,
        dt=_fmt(dt), sources=json.dumps(sources), record=neurons, live_out=live_out,
        ports=json.dumps(LIVE_PORTS), live_source=LIVE_SOURCE,
        populations="".join(pop_code), projections="\n".join(proj_code) + ("\n" + "".join(current_code) if current_code else ""),
        board_configured=inspect.getsource(board_configured).rstrip(), provenance=written_by,
    ))
    write_text(out / "spynnaker.cfg.template", _CFG)
    write_text(out / "README.md", _README.format(name=graph.name, script=script.name, **LIVE_PORTS,
                                                  live_out=", ".join(live_out),
                                                  sources=", ".join(sources), spynnaker=SPYNNAKER_VERSION,
                                                  pynn=PYNN_VERSION, provenance=written_by))
    return script


_CFG = """\
# Copy to ~/.spynnaker.cfg (or $XDG_CONFIG_HOME/.spynnaker.cfg) and fill in ONE of
# machine_name (a board on your network) or spalloc_server (a shared machine).
[Machine]
# The IP address or host name of the board's Ethernet chip, e.g. 192.168.240.253
machine_name = None
# SpiNN-5 (48 chips) = 5, SpiNN-3 (4 chips) = 3
version = 5
# Or allocate a board from a spalloc server (then leave machine_name = None):
# spalloc_server = spalloc://user@spinnaker.cs.man.ac.uk
virtual_board = False
"""

_README = """\
# SpiNNaker deployment of `{name}`

Generated by {provenance} for sPyNNaker {spynnaker} / PyNN {pynn}. The files:

| file | what |
|---|---|
| `{script}` | the network as a PyNN script; run it on a board |
| `connections/*.npz` | each projection's connection list: `pre`, `post`, `weight` (nA, magnitude), `delay` (ms) |
| `initial/*.npz` | where a population's neurons start apart: each neuron's initial `v` (and `u`), by PyNN state name |
| `currents/*.npz` | injected currents: `times` (ms), `amplitudes` (nA), `neurons` (absent: all), as `StepCurrentSource`s |
| `network.json` | populations, cell types, receptors and files the script builds |
| `spynnaker.cfg.template` | the board configuration |

## Run on a board

1. `pip install numpy "spynnaker=={spynnaker}" "pynn=={pynn}"` (Python 3.11).
2. Copy `spynnaker.cfg.template` to `~/.spynnaker.cfg` and set `machine_name` to your
   board's IP address (or `spalloc_server`); `version = 5` for a SpiNN-5 board.
3. Offline: `python {script} --input events.npy --duration 1000 --out spikes.npz`.
   `events.npy` is a structured array with fields `x`, `y`, `t` (µs), `p` (1 = ON) or an
   (N, 4) table in that column order; events of one pixel within one time step are one spike.
   `spikes.npz` holds, for every population P, `P.times` (time step) and `P.indices`, plus `dt`,
   `start_step`, `n_steps` — the format every snn-compile target writes, so
   `snn_graph.Recording.from_npz("spikes.npz")` compares a board run with any other target.
4. Live (closed loop): `python {script} --live --duration 600000`, then start the host loop.

Without a configured board the script stops with a message saying what to configure.
`python {script} --virtual` maps the network on a virtual SpiNN-5 board (nothing executes).

## Live protocol

The script builds the input population(s) ({sources}) as sPyNNaker `SpikeInjector`s and
activates live output for {live_out}. sPyNNaker's `SpynnakerLiveSpikesConnection`
(database notification on port {spynnaker_notify}) carries spikes between board and this
script; the script bridges them to a host program over UDP on localhost:

- **host -> board** (UDP port {bridge_in}): one datagram per event package (an AECP
  package): `uint8 source index` (order of `sources` in network.json), `uint8 0`,
  `uint16 n`, then `n` little-endian `uint16` neuron ids (`y * width + x`). The script
  injects them at once; they reach their targets after the projection delays.
- **board -> host** (UDP port {bridge_out}): one datagram per received batch:
  `uint8 population index` (order of `live_output` in network.json), `uint8 0`, `uint16 n`,
  `uint32 time step`, then `n` `uint16` neuron ids.
- The simulation starts when sPyNNaker's start (or resume) callback fires; the script then
  sends a datagram with `n = 0xFFFF` to the host (start marker) and starts injecting.
- A host datagram that breaks this format is skipped and counted, never fatal: shorter than
  4 bytes, a length other than `4 + 2 n`, an unknown source index, or an id at or beyond that
  source's size (the second byte is ignored). The counts by reason (and of injections
  sPyNNaker refused) are printed at the end of the run. Datagrams sent before the start
  marker wait in the socket's buffer and are injected at the start.
- Under the UDP bridge, sPyNNaker's own live protocol: the database notification on port
  {spynnaker_notify}, injected spikes as 16-bit EIEIO keys (the neuron ids) in SDP to the
  board's port 17893, live output as EIEIO key + time-step payload packets to an IP tag that
  the connection points at itself (snn-compile's tests/test_spinnaker_live.py plays the
  board's side of it).

The host side decodes (x, y, v, phi) from the live outputs and drives the flippers.
"""

_SCRIPT = '''\
#!/usr/bin/env python3
"""{name}: {n_neurons} neurons, {n_pops} populations, {n_proj} projections, for SpiNNaker.

Generated by {provenance} from {source}. Populations and projections are
named as in the network file. Weights are magnitudes in nA (the receptor
gives the sign), delays in ms, time step {dt} ms.

  offline:  python {script} --input events.npy --duration 1000 --out spikes.npz
  live:     python {script} --live --duration 600000
  virtual:  python {script} --virtual           (map on a virtual SpiNN-5 board)

See README.md for the board configuration and the live protocol.
"""

import argparse
import collections
import json
import re
import socket
import struct
import sys
import threading
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DT = {dt}  # ms
SOURCES = {sources}
RECORD = {record}
LIVE_OUTPUT = {live_out}
PORTS = {ports}


def connections(stem):
    """(pre, post, weight nA, delay ms) rows of one projection, as FromListConnector takes them."""
    with np.load(HERE / "connections" / (stem + ".npz")) as z:
        return np.column_stack([z["pre"].astype(float), z["post"].astype(float), z["weight"], z["delay"]])


def initial_state(population, variable):
    """Each neuron's initial value of one state variable (initial/<population>.npz), where they differ."""
    with np.load(HERE / "initial" / (re.sub(r"[^A-Za-z0-9_.]+", "__", population).strip("_") + ".npz")) as z:
        return z[variable]


def current(sim, population, k):
    """Inject current k (currents/<k>.npz) into its neurons: a StepCurrentSource, as the network file's."""
    with np.load(HERE / "currents" / (str(k) + ".npz")) as z:
        source = sim.StepCurrentSource(times=z["times"].tolist(), amplitudes=z["amplitudes"].tolist())
        target = population[z["neurons"].tolist()] if "neurons" in z.files else population
    source.inject_into(target)


def read_events(path):
    """A structured (x, y, t us, p) array or an (N, 4) table -> dict of columns."""
    a = np.load(path, allow_pickle=False)
    if a.dtype.names is None:
        if a.ndim != 2 or a.shape[1] != 4:
            sys.exit(f"{{path}}: expected a structured x, y, t, p array or an (N, 4) table, got shape {{a.shape}}")
        return {{"x": a[:, 0], "y": a[:, 1], "t": a[:, 2], "p": a[:, 3]}}
    missing = [f for f in "xytp" if f not in a.dtype.names]
    if missing:
        sys.exit(f"{{path}}: event array lacks field(s) {{', '.join(missing)}}")
    return {{f: a[f] for f in "xytp"}}


def spike_times_from_events(ev, source, duration_ms):
    """Events -> per-neuron spike times (ms): step floor(t / dt), one spike per neuron per step."""
    s = SOURCES[source]
    keep = np.ones(len(ev["t"]), bool)
    if s["polarity"] == "positive":
        keep = ev["p"] > 0
    elif s["polarity"] == "negative":
        keep = ev["p"] <= 0
    x, y = ev["x"][keep].astype(np.int64), ev["y"][keep].astype(np.int64)
    t = ev["t"][keep].astype(np.int64)
    bad = (x < 0) | (x >= s["width"]) | (y < 0) | (y >= s["height"])
    if bad.any():
        sys.exit(f"{{int(bad.sum())}} events lie outside {{source}} ({{s['width']}}x{{s['height']}}): crop them first")
    steps = np.floor(t / (DT * 1000.0)).astype(np.int64)
    inside = steps < int(round(duration_ms / DT))
    idx = y * s["width"] + x
    if s["polarity"] == "channels":  # channel 0 OFF, channel 1 ON
        idx = idx + (ev["p"][keep] > 0).astype(np.int64) * (s["width"] * s["height"])
    key = np.unique(steps[inside] * s["size"] + idx[inside])
    step, neuron = key // s["size"], key % s["size"]
    times = [[] for _ in range(s["size"])]
    for n, st in zip(neuron.tolist(), step.tolist()):
        times[n].append(st * DT)
    return times


def source_cell(sim, name, spike_times, live):
    if live:
        return sim.{live_source}(database_notify_port_num=PORTS["spynnaker_notify"])
    return sim.SpikeSourceArray(spike_times=spike_times.get(name, []) if spike_times else [])


def build(sim, spike_times=None, live=False):
    """Create every population and projection; returns (populations, projections) by name."""
    pops, projs = {{}}, {{}}
{populations}
{projections}
    return pops, projs


{board_configured}


def write_spikes(pops, duration_ms, out):
    arrays = {{"dt": np.float64(DT), "start_step": np.int64(0), "n_steps": np.int64(round(duration_ms / DT))}}
    for name in RECORD:
        trains = pops[name].get_data("spikes").segments[0].spiketrains
        steps, idx = [], []
        for i, st in enumerate(trains):
            s = np.rint(np.asarray(st.magnitude, float) / DT).astype(np.int64)
            steps.append(s)
            idx.append(np.full(len(s), i, np.int64))
        steps = np.concatenate(steps) if steps else np.zeros(0, np.int64)
        idx = np.concatenate(idx) if idx else np.zeros(0, np.int64)
        order = np.lexsort((idx, steps))
        arrays[name + ".times"], arrays[name + ".indices"] = steps[order], idx[order]
    np.savez_compressed(out, **arrays)


def pack_spikes(index, ids, time_step=None):
    """One bridge datagram (see README.md, live protocol)."""
    ids = np.asarray(ids, "<u2")
    head = struct.pack("<BBH", index, 0, len(ids))
    if time_step is not None:
        head += struct.pack("<I", time_step)
    return head + ids.tobytes()


def unpack_spikes(data, with_time=False):
    index, _, n = struct.unpack_from("<BBH", data)
    off = 4
    t = None
    if with_time:
        (t,) = struct.unpack_from("<I", data, 4)
        off = 8
    return index, t, np.frombuffer(data, "<u2", count=n if n != 0xFFFF else 0, offset=off)


def activate_live_output(sim, pops):
    """Live output (sPyNNaker's default LivePacketGather) for every LIVE_OUTPUT population."""
    for label in LIVE_OUTPUT:
        sim.external_devices.activate_live_output_for(
            pops[label], database_notify_port_num=PORTS["spynnaker_notify"])


def live_connection(external_devices):
    """sPyNNaker's live connection: injects into SOURCES, receives LIVE_OUTPUT."""
    return external_devices.SpynnakerLiveSpikesConnection(
        receive_labels=LIVE_OUTPUT, local_port=PORTS["spynnaker_notify"], send_labels=list(SOURCES))


class LiveBridge:
    """UDP <-> sPyNNaker live spikes for a host-side closed loop (README.md, live protocol).

    ``connection`` is what injects and receives: a ``SpynnakerLiveSpikesConnection``
    on a board, anything with ``send_spikes(label, ids)``, ``add_receive_callback``,
    ``add_start_resume_callback`` and ``add_pause_stop_callback`` elsewhere. ``in_port`` 0
    binds a free port (``self.in_port`` says which). Host datagrams that do not follow the
    protocol are counted in ``self.malformed`` (by reason) and skipped, injections the
    connection refuses in ``self.counts["send_errors"]``; neither stops the bridge.
    """

    RECV_TIMEOUT = 0.1  # s: how often the pump looks at the stop flag

    def __init__(self, connection, host="127.0.0.1", in_port=None, out_port=None):
        self.connection = connection
        self.sources = list(SOURCES)
        self.sizes = [SOURCES[s]["size"] for s in self.sources]
        self.outputs = list(LIVE_OUTPUT)
        self.out_addr = (host, PORTS["bridge_out"] if out_port is None else out_port)
        self.malformed = collections.Counter()  # reason -> datagrams skipped
        self.counts = collections.Counter()  # datagrams / spikes in and out, errors
        self.started = threading.Event()  # sPyNNaker's start / resume notification came
        self.paused = threading.Event()  # ... and its pause / stop notification after it
        self._stop = threading.Event()
        self._pump_thread = None
        self._lock = threading.Lock()
        self._out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._in = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._in.bind((host, PORTS["bridge_in"] if in_port is None else in_port))
        except OSError:
            self._in.close()
            self._out.close()
            raise
        self._in.settimeout(self.RECV_TIMEOUT)
        self.in_port = self._in.getsockname()[1]

    def register(self):
        """Forward every live output to the host; start the pump when the simulation starts."""
        for label in self.outputs:
            self.connection.add_receive_callback(label, self.forward)
        self.connection.add_start_resume_callback(self.sources[0], self.on_start)
        self.connection.add_pause_stop_callback(self.sources[0], self.on_pause)

    def on_start(self, label=None, connection=None):
        """sPyNNaker's start / resume callback: tell the host, then pump its spikes in."""
        self.paused.clear()
        self._out.sendto(struct.pack("<BBH", 0, 0, 0xFFFF), self.out_addr)
        self.start()
        self.started.set()

    def on_pause(self, label=None, connection=None):
        self.paused.set()

    def start(self):
        with self._lock:
            if self._pump_thread is None and not self._stop.is_set():
                self._pump_thread = threading.Thread(target=self._pump, name="live bridge pump", daemon=True)
                self._pump_thread.start()

    def stop(self, timeout=2.0):
        """Stop the pump and close the sockets (idempotent)."""
        self._stop.set()
        with self._lock:
            thread, self._pump_thread = self._pump_thread, None
        if thread is not None:
            thread.join(timeout)
        self._in.close()
        self._out.close()

    def forward(self, label, time, ids):
        """Receive callback: a batch of one live output at one time step -> one host datagram."""
        try:
            self._out.sendto(pack_spikes(self.outputs.index(label), ids, int(time)), self.out_addr)
            self.counts["datagrams_out"] += 1
            self.counts["spikes_out"] += len(ids)
        except OSError:  # the host is not listening (yet), or the bridge is stopping
            self.counts["forward_errors"] += 1

    def check(self, data):
        """(source label, ids) of a host datagram, or (reason, None) if it breaks the protocol."""
        if len(data) < 4:
            return "short", None
        index, _, n = struct.unpack_from("<BBH", data)
        if len(data) != 4 + 2 * n:
            return "length", None
        if index >= len(self.sources):
            return "source", None
        ids = np.frombuffer(data, "<u2", count=n, offset=4)
        if n and int(ids.max()) >= self.sizes[index]:
            return "range", None
        return self.sources[index], ids

    def handle(self, data):
        """Inject one host datagram; False if it was skipped."""
        self.counts["datagrams_in"] += 1
        label, ids = self.check(data)
        if ids is None:
            if not self.malformed[label]:
                print(f"live bridge: skipping a malformed host datagram ({{label}}, {{len(data)}} bytes); "
                      "counting the rest", file=sys.stderr)
            self.malformed[label] += 1
            return False
        if len(ids):
            try:
                self.connection.send_spikes(label, ids.tolist())
            except Exception as e:  # the connection is not ready or closing: drop, keep going
                self.counts["send_errors"] += 1
                if self.counts["send_errors"] == 1:
                    print(f"live bridge: cannot inject into {{label}}: {{e!r}}", file=sys.stderr)
                return False
            self.counts["spikes_in"] += len(ids)
        return True

    def _pump(self):
        while not self._stop.is_set():
            try:
                data = self._in.recv(65536)
            except socket.timeout:
                continue
            except OSError:  # closed by stop()
                break
            self.handle(data)


def run_live(sim, pops, duration_ms):
    """Bridge sPyNNaker's live spikes to UDP for a host-side closed loop (README.md)."""
    conn = live_connection(sim.external_devices)
    bridge = None
    try:
        activate_live_output(sim, pops)
        bridge = LiveBridge(conn)
        bridge.register()
        sim.run(duration_ms)
    finally:
        if bridge is not None:
            if bridge.started.is_set():  # let the connection take in the pause / stop notification first
                bridge.paused.wait(2.0)
            bridge.stop()
            if bridge.malformed or bridge.counts["send_errors"]:
                print(f"live bridge: skipped malformed host datagrams {{dict(bridge.malformed)}}, "
                      f"{{bridge.counts['send_errors']}} refused injection(s)", file=sys.stderr)
        conn.close()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--input", help="events .npy (x, y, t in us, p) for the spike source(s)")
    ap.add_argument("--duration", type=float, default=1000.0, help="simulated time in ms (default 1000)")
    ap.add_argument("--out", default="spikes.npz", help="spikes npz to write (offline mode)")
    ap.add_argument("--live", action="store_true", help="live injection and output (closed loop)")
    ap.add_argument("--virtual", action="store_true", help="map on a virtual SpiNN-5 board; nothing executes")
    args = ap.parse_args(argv)
    if args.virtual:  # a config of our own, before sPyNNaker reads any
        import os

        cfg = HERE / ".virtual_board"
        cfg.mkdir(exist_ok=True)
        (cfg / ".spynnaker.cfg").write_text(
            "[Machine]\\nvirtual_board = True\\nversion = 5\\n\\n[Reports]\\n"
            f"default_report_file_path = {{cfg}}\\nmax_reports_kept = 2\\n")
        os.environ["XDG_CONFIG_HOME"] = str(cfg)
        # sPyNNaker refuses two .spynnaker.cfg files: the user's own, in ~, is set aside
        (cfg / "home").mkdir(exist_ok=True)
        os.environ["HOME"] = str(cfg / "home")
    import pyNN.spiNNaker as sim

    stand_in = sim.__name__ != "pyNN.spiNNaker"  # another PyNN simulator answers (snn-compile runs it on any target)
    if not args.virtual and not stand_in and not board_configured():
        sys.exit("no SpiNNaker board configured: copy spynnaker.cfg.template to ~/.spynnaker.cfg and set "
                 "machine_name (the board's IP address) or spalloc_server; or pass --virtual to only map the network")

    sim.setup(timestep=DT)
    spike_times = None
    if args.input and not args.live:
        ev = read_events(args.input)
        spike_times = {{name: spike_times_from_events(ev, name, args.duration) for name in SOURCES}}
    pops, projs = build(sim, spike_times, live=args.live)
    for name in RECORD:
        pops[name].record("spikes")
    if args.live:
        run_live(sim, pops, args.duration)
    else:
        sim.run(args.duration)
        if args.virtual and not stand_in:
            print("mapped on a virtual SpiNN-5 board (nothing executed); reports in", HERE / ".virtual_board")
        else:
            write_spikes(pops, args.duration, args.out)
            print("wrote", args.out)
    sim.end()


if __name__ == "__main__":
    main()
'''
