"""NEST as an independent peer of snn-compile's PyNN front end: one PyNN script, two simulators.

Two cases, each written once as a PyNN script function taking the simulator module and run in a fresh
interpreter per simulator (``pyNN.nest`` with ``spike_precision="on_grid"``; ``snn_compile.pynn`` with
``target=reference|torch|brian2``, ``dialect="pynn"``), dt = 0.1 ms:

* ``network``: a balanced IF_curr_exp net (400 exc + 100 inh, homogeneous parameters and initial v),
  driven by 200 SpikeSourceArray trains of Poisson-like times pre-drawn with numpy from a fixed seed
  (the same arrays on both; NEST's SpikeSourcePoisson would draw its own), FixedProbabilityConnector
  with seeded NumpyRNGs (the same connections on both: checked), inhibitory weights negative.
  Per population: mean rate, mean CV of ISIs, and spike-time agreement with NEST (the fraction of
  NEST's spikes that our run matches with a spike of the same neuron within one step, and vice versa).
  The net is chaotic and the two discretisations differ (NEST integrates exactly, the IR steps
  sPyNNaker's closed form), so agreement decays over the run: it is statistical.
* ``probe``: 1 SpikeSourceArray neuron -> 3 IF_curr_exp cells (weights 1, 3, 6 nA: the last one
  suprathreshold) -> 1 relay cell: deterministic, spike times agree within one step; per-spike offsets.

Also: our three targets must be spike-identical to each other (checked and reported). Wall times
are build (setup to the last projection) and run (run() incl. our compile, and get_data), apart from
interpreter start-up and imports. Writes benchmarks/results/pynn_peer.{md,json}.

    .venv/bin/python benchmarks/pynn_peer.py [--duration MS] [--quick]

Like-for-like (why NEST is set up and read as it is, found in pyNN 0.13.0's source; see ALIGN).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
DT = 0.1
OURS = ("reference", "torch", "brian2")
CELL = dict(tau_m=20.0, cm=1.0, v_rest=-65.0, v_reset=-65.0, v_thresh=-50.0, tau_refrac=2.0,
            tau_syn_E=5.0, tau_syn_I=5.0, i_offset=0.0)
N_EXC, N_INH, N_EXT, RATE_EXT, P = 400, 100, 200, 20.0, 0.1
W_EXT, W_EXC, W_INH = 0.4, 0.3, -2.0  # nA; inhibitory negative (PyNN's rule; the front end takes either)
D_EXT, D_EXC, D_INH = 1.0, 1.5, 0.8  # ms, whole steps

# ALIGN: what makes pyNN.nest's run the same discrete system as ours (sPyNNaker's discretisation).
# 1. setup(min_delay=DT). pyNN.nest's SpikeSourceArray is a spike_generator feeding a parrot neuron;
#    pyNN/nest/standardmodels/cells.py:344 (adjust_spike_times_forward) subtracts the kernel's min_delay
#    *when the population is created*, and pyNN/nest/populations.py:256 (_connect_parrot_neurons, deferred
#    to the first run) connects generator -> parrot with the min_delay *of that moment*. With
#    min_delay="auto" (pyNN/common/control.py:17; simulator.py:186 then sets nothing) NEST raises its
#    kernel min_delay to the smallest delay connected meanwhile, so every source spike (and the source's
#    own recording, which is the parrot's) comes min(delays) - dt late: 0.9 ms when all delays are 1 ms.
#    An explicit min_delay fixes the kernel's value before the sources exist: both steps use the same.
# 2. NEST stamps a spike of a neuron at the end of the step whose update crossed threshold (t + dt);
#    the IR stamps it with that step's start (step s). The membranes agree: NEST's cell spike times are
#    ours + DT, so its cells' (not its sources') spike times are read back DT earlier.
# 3. Hence a NEST neuron-to-neuron delay d takes d + dt from the crossing step, one step more than the
#    IR's (a spike at step s with delay d arrives at step s + d); a source's spike arrives at t + d on
#    both. NEST's neuron-to-neuron projections get d - DT so that the two nets are the same system.
# pyNN.nest variants: (setup keywords, cell spike shift, neuron-to-neuron delay shift); "nest" is aligned
NEST = {"nest": (dict(spike_precision="on_grid", min_delay=DT), DT, -DT),
        "nest-same-delays": (dict(spike_precision="on_grid", min_delay=DT), DT, 0.0),  # ALIGN 1, 2 only
        "nest-naive": (dict(spike_precision="on_grid"), 0.0, 0.0)}  # pyNN.nest's defaults, as recorded


def input_trains(duration, seed=20240611):
    """Poisson-like spike times on the grid (one Bernoulli draw per step), from 1 ms on."""
    rng = np.random.default_rng(seed)
    steps = int(round(duration / DT))
    fired = rng.random((steps, N_EXT)) < RATE_EXT * DT / 1000.0
    fired[:10] = False  # NEST's generator needs times > min_delay
    return [np.round(np.nonzero(fired[:, i])[0] * DT, 1) for i in range(N_EXT)]


def network(sim, duration, rshift=0.0, **setup):
    """The balanced net; ``rshift`` is added to the neuron-to-neuron delays (ALIGN 3)."""
    sim.setup(timestep=DT, **setup)
    trains = input_trains(duration)
    ext = sim.Population(N_EXT, sim.SpikeSourceArray(spike_times=trains), label="ext")
    exc = sim.Population(N_EXC, sim.IF_curr_exp(**CELL), initial_values={"v": -60.0}, label="exc")
    inh = sim.Population(N_INH, sim.IF_curr_exp(**CELL), initial_values={"v": -60.0}, label="inh")
    prjs = []
    for k, (pre, w, d, rec) in enumerate([(ext, W_EXT, D_EXT, "excitatory"), (exc, W_EXC, D_EXC + rshift,
                                          "excitatory"), (inh, W_INH, D_INH + rshift, "inhibitory")]):
        for post in (exc, inh):
            conn = sim.FixedProbabilityConnector(P, rng=sim.NumpyRNG(seed=1000 + 10 * k + (post is inh)))
            prjs.append(sim.Projection(pre, post, conn, sim.StaticSynapse(weight=w, delay=round(d, 1)),
                                       receptor_type=rec))
    for p in (ext, exc, inh):
        p.record("spikes")
    pairs = b"".join(np.unique(np.asarray(p.get(["weight"], format="list"))[:, :2].astype(np.int64), axis=0).tobytes()
                     for p in prjs)  # sorted (pre, post): pyNN.nest lists them in another order
    return (ext, exc, inh), {"connections": hashlib.sha1(pairs).hexdigest()[:12],
                             "input": hashlib.sha1(np.concatenate(trains).tobytes()).hexdigest()[:12]}


def probe(sim, duration, rshift=0.0, **setup):
    """1 source -> 3 cells (1, 3, 6 nA; the last suprathreshold) -> 1 relay (from the 6 nA cell)."""
    sim.setup(timestep=DT, **setup)
    src = sim.Population(1, sim.SpikeSourceArray(spike_times=[5.0, 7.0, 9.0, 30.0, 60.0, 61.0, 62.0, 63.5, 100.0]),
                         label="src")
    cells = sim.Population(3, sim.IF_curr_exp(**CELL), initial_values={"v": -65.0}, label="cells")
    relay = sim.Population(1, sim.IF_curr_exp(**CELL), initial_values={"v": -65.0}, label="relay")
    sim.Projection(src, cells, sim.FromListConnector([(0, i, w, 1.0) for i, w in enumerate((1.0, 3.0, 6.0))]),
                   sim.StaticSynapse())
    sim.Projection(cells, relay, sim.FromListConnector([(2, 0, 6.0, round(1.0 + rshift, 1))]), sim.StaticSynapse())
    for p in (src, cells, relay):
        p.record("spikes")
    return (src, cells, relay), {}


def worker(sim_name, case, duration, out):
    t0 = time.perf_counter()
    if sim_name in NEST:
        import pyNN.nest as sim
        setup, cell_shift, rshift = NEST[sim_name]
    else:
        import snn_compile.pynn as sim
        setup, cell_shift, rshift = dict(target=sim_name, dialect="pynn"), 0.0, 0.0
    t1 = time.perf_counter()
    pops, info = (network if case == "network" else probe)(sim, duration, rshift, **setup)
    t2 = time.perf_counter()
    sim.run(duration)
    spikes = {}
    for p in pops:
        shift = 0.0 if "SpikeSource" in type(p.celltype).__name__ else cell_shift
        trains = p.get_data("spikes").segments[0].spiketrains
        spikes[p.label] = [[int(s.annotations["source_index"]), [round(float(t) - shift, 4) for t in s.magnitude]]
                           for s in trains]
    t3 = time.perf_counter()
    sim.end()
    Path(out).write_text(json.dumps(dict(info, spikes=spikes, sizes={p.label: p.size for p in pops},
                                         import_s=t1 - t0, build_s=t2 - t1, run_s=t3 - t2)))


def launch(sim_name, case, duration, tmp):
    out = Path(tmp) / f"{case}_{sim_name}.json"
    t = time.perf_counter()
    subprocess.run([sys.executable, __file__, "--worker", sim_name, "--case", case, "--duration", str(duration),
                    "--out", str(out)], check=True, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    res = json.loads(out.read_text())
    res["process_s"] = time.perf_counter() - t
    return res


def trains(res, pop, before=np.inf):
    return {i: np.asarray([x for x in t if x < before]) for i, t in res["spikes"][pop]}


def matched(a, b, tol=DT + 1e-6):
    """Fraction of a's spikes with a spike of the same neuron in b within tol, and the first unmatched time."""
    hit = total = 0
    first = np.inf
    for i, ta in a.items():
        tb = b.get(i, np.zeros(0))
        total += len(ta)
        ok = np.zeros(len(ta), bool)
        if len(ta) and len(tb):
            k = np.searchsorted(tb, ta)
            ok = np.minimum(np.abs(tb[np.maximum(k - 1, 0)] - ta), np.abs(tb[np.minimum(k, len(tb) - 1)] - ta)) <= tol
        hit += int(ok.sum())
        first = min(first, ta[~ok].min(initial=np.inf))
    return (hit / total if total else None), (None if first == np.inf else float(first))


def stats(res, pop, duration, peer):
    tr = trains(res, pop)
    cvs = [np.std(np.diff(t)) / np.mean(np.diff(t)) for t in tr.values() if len(t) >= 3]
    n = sum(len(t) for t in tr.values())
    st = dict(rate_hz=n / res["sizes"][pop] / (duration / 1000.0), cv=float(np.mean(cvs)) if cvs else None, spikes=n)
    if peer is not res:
        (st["nest_matched"], f1), (st["matched_by_nest"], f2) = matched(trains(peer, pop), tr), matched(tr, trains(
            peer, pop))
        st["nest_matched_100ms"] = matched(trains(peer, pop, 100.0), trains(res, pop, 100.0))[0]
        st["first_mismatch_ms"] = min((f for f in (f1, f2) if f is not None), default=None)
    return st


def identical(a, b):
    return all(trains(a, p).keys() == trains(b, p).keys() and all(np.array_equal(t, trains(b, p)[i])
               for i, t in trains(a, p).items()) for p in a["spikes"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=1000.0)
    ap.add_argument("--quick", action="store_true", help="200 ms, reference and nest only")
    ap.add_argument("--worker"), ap.add_argument("--case"), ap.add_argument("--out")
    args = ap.parse_args()
    if args.worker:
        return worker(args.worker, args.case, args.duration, args.out)
    import tempfile
    duration = 200.0 if args.quick else args.duration
    ours = OURS[:1] if args.quick else OURS
    with tempfile.TemporaryDirectory() as tmp:
        runs = {s: launch(s, "network", duration, tmp) for s in ("nest", "nest-same-delays", *ours)}
        probes = {s: launch(s, "probe", 150.0, tmp) for s in (*NEST, *ours)}
    ref, peer = runs["reference"], runs["nest"]
    same = all((r["connections"], r["input"]) == (ref["connections"], ref["input"]) for r in runs.values())
    ident = {f"{case} {s}": identical(r["reference"], r[s]) for case, r in (("network", runs), ("probe", probes))
             for s in ours[1:]}
    out = {"duration_ms": duration, "dt_ms": DT, "same_connections_and_input": same, "targets_identical": ident,
           "network": {}, "probe": {}}
    md = [f"`{' '.join(['python', 'benchmarks/pynn_peer.py', *sys.argv[1:]])}` on {platform.node()} "
          f"({platform.machine()}, 2 cores, CPU only), {duration:g} ms at dt = {DT} ms. Balanced net "
          f"({N_EXC} exc + {N_INH} inh IF_curr_exp, {N_EXT} SpikeSourceArray trains at {RATE_EXT:g} Hz, p = {P}); "
          "matched: the fraction of NEST's (`nest`, aligned) spikes our run has within one step on the same "
          "neuron, and vice versa; times in s (start-up: interpreter and imports).", "",
          "| simulator | population | rate (Hz) | mean CV ISI | spikes | NEST's matched | NEST's matched, "
          "first 100 ms | ours matched by NEST | first mismatch (ms) | build | run | start-up |",
          "|---|---|" + "---:|" * 10]
    fmt = (lambda x: "—" if x is None else f"{x:.3f}")
    for s, r in runs.items():
        o = out["network"][s] = {"build_s": r["build_s"], "run_s": r["run_s"],
                                 "startup_s": r["process_s"] - r["build_s"] - r["run_s"], "populations": {}}
        for pop in ("ext", "exc", "inh"):
            st = o["populations"][pop] = stats(r, pop, duration, peer)
            md.append(f"| {s} | {pop} | {st['rate_hz']:.2f} | {fmt(st['cv'])} | {st['spikes']} | "
                      f"{fmt(st.get('nest_matched'))} | {fmt(st.get('nest_matched_100ms'))} | "
                      f"{fmt(st.get('matched_by_nest'))} | {st.get('first_mismatch_ms') or '—'} | "
                      f"{o['build_s']:.2f} | {o['run_s']:.2f} | {o['startup_s']:.2f} |")
    md += ["", f"Same connections (sorted pre, post) and input trains on every simulator: {same} "
           f"(hashes {ref['connections']}, {ref['input']}). Our targets spike-identical to the reference: "
           + (", ".join(f"{k}: {v}" for k, v in ident.items()) or "not run (--quick)") + ". Until the first "
           "mismatch the runs agree spike for spike; the membranes differ by ~1e-4 mV (NEST's exact propagator vs "
           "the IR's per-step closed form), so a crossing that close to threshold eventually flips and the chaotic "
           "net decorrelates: compare `nest-same-delays`, NEST against itself with neuron delays one step longer.", "",
           "Probe (1 source -> 3 cells at 1, 3, 6 nA -> relay from the 6 nA cell, all delays 1 ms): our spike "
           "times (every target) and NEST's minus ours, per spike (ms). `nest`: aligned (ALIGN 1-3 in the "
           "source); `nest-same-delays`: ALIGN 1-2 only; `nest-naive`: pyNN.nest's defaults, times as recorded.", "",
           "| population[neuron] | ours (ms) | nest − ours | nest-same-delays − ours | nest-naive − ours |",
           "|---|---|---|---|---|"]
    for pop in ("src", "cells", "relay"):
        for i, t in trains(probes["reference"], pop).items():
            row = {s: trains(probes[s], pop)[i] for s in probes}
            off = {s: [round(float(b - a), 4) for a, b in zip(t, row[s])] if len(row[s]) == len(t) else
                   f"{len(row[s])} spikes, ours {len(t)}" for s in NEST}
            out["probe"][f"{pop}[{i}]"] = dict(times={s: v.tolist() for s, v in row.items()}, offsets=off)
            md.append(f"| {pop}[{i}] | {t.tolist()} | " + " | ".join(str(off[s]) for s in NEST) + " |")
    text = "\n".join(md) + "\n"
    print(text)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "pynn_peer.md").write_text("# PyNN front end vs NEST (pynn_peer)\n\n" + text)
    (OUT / "pynn_peer.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
