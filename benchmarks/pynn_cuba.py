"""The Vogels-Abbott CUBA benchmark (Brette et al. 2007, benchmark 2) on NEST and on snn-compile's PyNN front end.

The network of PyNN 0.13.0's examples/VAbenchmarks.py with benchmark="CUBA", written once as a function
of the simulator module and run in a fresh interpreter per simulator: 4000 IF_curr_exp cells (3200 exc,
800 inh; cm 0.2 nF, tau_m 20 ms, v_rest -49 mV above v_thresh -50 mV, v_reset -60 mV, tau_refrac 5 ms,
tau_syn_E 5 ms, tau_syn_I 10 ms), four FixedProbabilityConnector(0.02) projections with one NumpyRNG
(seed 98765, parallel_safe) that first draws the uniform initial v in [-60, -50] mV, weights 0.0162 nA
(exc) and -0.09 nA (inh), delay 0.2 ms, dt 0.1 ms. CUBA has no external input (only COBA's 50 ms Poisson
kick exists in VAbenchmarks): the drive is v_rest above threshold, so nothing here is drawn per step and
no pre-drawn spike trains are needed. Left out of VAbenchmarks: the ProgressBar callback of the
connector, recording v of two cells, and writing the data to files.

Simulators: ``nest`` (pyNN.nest, spike_precision="on_grid", aligned as benchmarks/pynn_peer.py's ALIGN:
min_delay=dt, neuron delays 0.2 - dt, cell spike times read back dt earlier); ``nest-same-delays`` (ALIGN
1-2 only: NEST against itself perturbed by one step of delay, a yardstick for chaos); ``reference``,
``torch``, ``brian2`` (snn_compile.pynn, dialect="pynn"); ``pyNN.brian2`` (codegen.target="numpy",
VAbenchmarks' setup as written, times as recorded: not aligned). Per population: mean rate, mean CV of
ISIs (neurons with >= 3 spikes), fraction of neurons that spike, and the first-100-ms spike-time
agreement with ``nest`` (fraction of NEST's spikes matched within one step on the same neuron, and vice
versa), the same over the whole run, and the first unmatched spike's time. Wall times: start-up (interpreter, imports, JSON out), build (setup to recording), run (run()
incl. our compile, and get_data). Writes benchmarks/results/pynn_cuba.{md,json}.

    .venv/bin/python benchmarks/pynn_cuba.py [--duration MS] [--sims nest,reference,...]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pynn_peer import matched, trains  # same agreement measure as the peer benchmark

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results"
DT = 0.1
# VAbenchmarks' CUBA parameters, derived as it derives them
N, R_EI, PCONN, DELAY, RNGSEED = 4000, 4.0, 0.02, 0.2, 98765
AREA = 20000.0 * 1e-8  # cm2
CELL = dict(tau_m=20.0, tau_syn_E=5.0, tau_syn_I=10.0, v_rest=-49.0, v_reset=-60.0, v_thresh=-50.0,
            cm=1.0 * AREA * 1000, tau_refrac=5.0)  # cm 0.2 nF
V_MEAN, GEXC, GINH, EREV_E, EREV_I = -60.0, 0.27, 4.5, 0.0, -80.0
W_EXC, W_INH = 1e-3 * GEXC * (EREV_E - V_MEAN), 1e-3 * GINH * (EREV_I - V_MEAN)  # 0.0162, -0.09 nA
N_EXC = int(round(N * R_EI / (1 + R_EI)))
OURS = ("reference", "torch", "brian2")
# simulator -> (module, setup keywords, cell spike shift, neuron delay shift)  (pynn_peer.py's ALIGN 1-3)
SIMS = {"nest": ("pyNN.nest", dict(spike_precision="on_grid", min_delay=DT, max_delay=1.0, threads=1), DT, -DT),
        "nest-same-delays": ("pyNN.nest", dict(spike_precision="on_grid", min_delay=DT, max_delay=1.0, threads=1),
                             DT, 0.0),
        **{t: ("snn_compile.pynn", dict(target=t, dialect="pynn", seed=0, min_delay=DELAY, max_delay=1.0), 0.0, 0.0)
           for t in OURS},
        "pyNN.brian2": ("pyNN.brian2", dict(min_delay=DELAY, max_delay=1.0), 0.0, 0.0)}


def cuba(sim, rshift, setup):
    """VAbenchmarks' CUBA net (separate exc and inh populations, no views or assembly)."""
    sim.setup(timestep=DT, **setup)
    exc = sim.Population(N_EXC, sim.IF_curr_exp(**CELL), label="exc")
    inh = sim.Population(N - N_EXC, sim.IF_curr_exp(**CELL), label="inh")
    rng = sim.NumpyRNG(seed=RNGSEED, parallel_safe=True)
    uniform = sim.RandomDistribution("uniform", low=CELL["v_reset"], high=CELL["v_thresh"], rng=rng)
    exc.initialize(v=uniform)
    inh.initialize(v=uniform)
    connector = sim.FixedProbabilityConnector(PCONN, rng=rng)
    exc_syn = sim.StaticSynapse(weight=W_EXC, delay=round(DELAY + rshift, 1))
    inh_syn = sim.StaticSynapse(weight=W_INH, delay=round(DELAY + rshift, 1))
    prjs = [sim.Projection(pre, post, connector, syn, receptor_type=rec)
            for pre, syn, rec in ((exc, exc_syn, "excitatory"), (inh, inh_syn, "inhibitory")) for post in (exc, inh)]
    exc.record("spikes")
    inh.record("spikes")
    return (exc, inh), prjs


def worker(name, duration, out):
    t0 = time.perf_counter()
    module, setup, cell_shift, rshift = SIMS[name]
    if name == "pyNN.brian2":
        import brian2
        brian2.prefs.codegen.target = "numpy"
    sim = __import__(module, fromlist=["setup"])
    t1 = time.perf_counter()
    pops, prjs = cuba(sim, rshift, dict(setup))
    t2 = time.perf_counter()
    sim.run(duration)
    spikes = {p.label: [[int(s.annotations["source_index"]), [round(float(t) - cell_shift, 4) for t in s.magnitude]]
                        for s in p.get_data("spikes").segments[0].spiketrains] for p in pops}
    t3 = time.perf_counter()
    conns = [np.asarray(p.get(["weight"], format="list")) for p in prjs]
    key = b"".join(np.unique(np.round(c, 6).astype(np.float64), axis=0).tobytes() for c in conns)  # sorted (i, j, w)
    sim.end()
    Path(out).write_text(json.dumps(dict(spikes=spikes, sizes={p.label: p.size for p in pops},
                                         synapses=[len(c) for c in conns], connections=hashlib.sha1(key).hexdigest()[:12],
                                         import_s=t1 - t0, build_s=t2 - t1, run_s=t3 - t2)))


def launch(name, duration, tmp):
    out = Path(tmp) / f"{name}.json"
    t = time.perf_counter()
    p = subprocess.run([sys.executable, __file__, "--worker", name, "--duration", str(duration), "--out", str(out)],
                       cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if p.returncode:
        return {"error": p.stderr.strip().splitlines()[-12:], "process_s": time.perf_counter() - t}
    res = json.loads(out.read_text())
    res["process_s"] = time.perf_counter() - t
    res["startup_s"] = res["process_s"] - res["build_s"] - res["run_s"]
    return res


def stats(res, pop, duration, peer):
    tr = trains(res, pop)
    isi = [np.diff(t) for t in tr.values() if len(t) >= 3]
    n = sum(len(t) for t in tr.values())
    st = dict(rate_hz=n / res["sizes"][pop] / (duration / 1000.0), spikes=n,
              cv=float(np.mean([d.std() / d.mean() for d in isi])) if isi else None,
              active=sum(len(t) > 0 for t in tr.values()) / res["sizes"][pop])
    if peer is not None and peer is not res:
        a, b = trains(peer, pop, 100.0), trains(res, pop, 100.0)
        st["nest_matched_100ms"], st["matched_by_nest_100ms"] = matched(a, b)[0], matched(b, a)[0]
        (st["nest_matched"], f1), (st["matched_by_nest"], f2) = matched(trains(peer, pop), tr), matched(tr, trains(
            peer, pop))
        st["first_mismatch_ms"] = min((f for f in (f1, f2) if f is not None), default=None)
    return st


def identical(a, b):
    return all({i: t for i, t in a["spikes"][p]} == {i: t for i, t in b["spikes"][p]} for p in a["spikes"])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=1000.0)
    ap.add_argument("--sims", default=",".join(SIMS), help="comma-separated, from: " + ", ".join(SIMS))
    ap.add_argument("--worker"), ap.add_argument("--out")
    args = ap.parse_args()
    if args.worker:
        return worker(args.worker, args.duration, args.out)
    duration, names = args.duration, args.sims.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        runs = {s: launch(s, duration, tmp) for s in names}
    ok = {s: r for s, r in runs.items() if "error" not in r}
    peer = ok.get("nest")
    ours = [s for s in OURS if s in ok]
    ident = {s: identical(ok[ours[0]], ok[s]) for s in ours[1:]}
    conn = {s: r["connections"] for s, r in ok.items()}
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "cpu")
    out = {"duration_ms": duration, "dt_ms": DT, "machine": f"{platform.node()} ({platform.machine()}, {cpu}, "
           f"{os.cpu_count()} cores, CPU only)", "python": platform.python_version(),
           "command": " ".join(["python", "benchmarks/pynn_cuba.py", *sys.argv[1:]]),
           "targets_identical_to_" + (ours[0] if ours else "none"): ident, "connections": conn,
           "synapses": {s: r["synapses"] for s, r in ok.items()}, "errors": {s: r["error"] for s, r in runs.items()
                                                                             if "error" in r}, "runs": {}}
    fmt = (lambda x, f=".3f": "—" if x is None else format(x, f))
    md = [f"`{out['command']}` on {out['machine']}, Python {out['python']}; {duration:g} ms at dt = {DT} ms. "
          f"VAbenchmarks CUBA: {N_EXC} exc + {N - N_EXC} inh IF_curr_exp, p = {PCONN}, w = {W_EXC:.4g} / {W_INH:.4g} "
          f"nA, delay {DELAY} ms, uniform initial v; no external input in CUBA (none to pre-draw). `nest`: pyNN.nest "
          "aligned to our discretisation (pynn_peer.py's ALIGN 1-3); `nest-same-delays`: ALIGN 1-2 only, i.e. NEST "
          "with every delay one step longer (chaos yardstick); `pyNN.brian2`: numpy codegen, not aligned. Matched: "
          "fraction of `nest`'s spikes with a spike of the same neuron within one step in the run, and vice versa "
          "(first 100 ms; whole run); first mismatch: the first spike either way without a match.", "",
          "| simulator | population | rate (Hz) | mean CV ISI | active | spikes | NEST's matched, 100 ms | "
          "matched by NEST, 100 ms | NEST's matched, whole run | first mismatch (ms) |", "|---|---|" + "---:|" * 8]
    for s, r in ok.items():
        o = out["runs"][s] = {k: r[k] for k in ("import_s", "startup_s", "build_s", "run_s", "process_s")}
        o["populations"] = {}
        for pop in ("exc", "inh"):
            st = o["populations"][pop] = stats(r, pop, duration, peer)
            md.append(f"| {s} | {pop} | {st['rate_hz']:.2f} | {fmt(st['cv'])} | {st['active']:.3f} | {st['spikes']} | "
                      f"{fmt(st.get('nest_matched_100ms'))} | {fmt(st.get('matched_by_nest_100ms'))} | "
                      f"{fmt(st.get('nest_matched'))} | {fmt(st.get('first_mismatch_ms'), '.1f')} |")
    md += ["", "Wall times (s) and ratios to `nest`'s (same machine, same invocation; > 1: slower than NEST). "
           "Start-up: interpreter, imports and writing the worker's JSON; total: the whole subprocess.", "",
           "| simulator | start-up | build | run | total | build / NEST | run / NEST | total / NEST |",
           "|---|" + "---:|" * 7]
    for s, o in out["runs"].items():
        ratio = {k: o[k] / out["runs"]["nest"][k] if "nest" in out["runs"] else None
                 for k in ("build_s", "run_s", "process_s")}
        o["vs_nest"] = ratio
        md.append(f"| {s} | {o['startup_s']:.2f} | {o['build_s']:.2f} | {o['run_s']:.2f} | {o['process_s']:.2f} | "
                  f"{fmt(ratio['build_s'], '.2f')} | {fmt(ratio['run_s'], '.2f')} | {fmt(ratio['process_s'], '.2f')} |")
    same = len(set(conn.values())) == 1
    md += ["", f"Connections (sorted pre, post, weight) the same on every simulator: {same} "
           f"({', '.join(f'{s} {h}' for s, h in conn.items())}); synapses e→e, e→i, i→e, i→i: "
           f"{next(iter(out['synapses'].values()), None)}. Our targets spike-identical to {ours[0] if ours else '—'}: "
           + (", ".join(f"{k}: {v}" for k, v in ident.items()) or "not run") + "."]
    if "pyNN.brian2" in conn and conn["pyNN.brian2"] != conn.get("nest"):
        md += ["", "pyNN.brian2 builds another network from the same script: its initialize(v=RandomDistribution) "
               "does not advance the script's NumpyRNG (its next draw is a fresh NumpyRNG(98765)'s first: checked "
               "by hand), so exc and inh start from the same v draws and the connectors draw other connections. "
               "Its column is a statistical comparison only."]
    for s, e in out["errors"].items():
        md += ["", f"**{s} failed**:", "", "```", *e, "```"]
    text = "\n".join(md) + "\n"
    print(text)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "pynn_cuba.md").write_text("# Vogels-Abbott CUBA: PyNN front end vs NEST (pynn_cuba)\n\n" + text)
    (OUT / "pynn_cuba.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
