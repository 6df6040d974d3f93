"""The PyNN front end's cost on the pinball network: the YAML path against the same network as a PyNN script.

(a) YAML: ``snn_compile.load("pinball_model/pinball.yaml")``, ``compile(graph, "reference").run(events, D)``.
(b) PyNN: the SpiNNaker deployment of the same graph (``backends.compile(graph, "spinnaker").write(DIR)``:
    ``DIR/run_pinball.py`` reading ``connections/*.npz``) run by
    ``snn_compile.pynn_command.run_script(script, "reference", {}, ["--input", EV, "--duration", D, "--out", NPZ])``.

Input: ``events.synthetic.crossings`` at eight angles one after the other, cut to each duration D (``--durations``,
default 300, 2000 and 8000 ms: one crossing, a speed profile, a stretch of a game). One process; per D, after one
first call of each
(reported apart; pyNN and neo are imported already, by the hooks below), a and b alternate, --repeat times each,
medians. Split:
(a) build = load + compile, run = ``Program.run``; (b) script = everything the script does before its first
``run()`` (reading events, populations, FromListConnector projections), compile = ``pynn_io.build.compile_state``
(the IR from the PyNN state + ``backends.compile``), run = the compiled program's ``step`` (the same simulation
as (a)'s), read-out = the rest (``get_data`` into neo, the npz). The two outputs must be spike-identical
(``Recording.from_npz`` against the YAML run, every population in the npz). Then one cProfile run of (b) with
the profiler paused inside ``step``: the top functions by cumulative time are (b)'s extra cost.

    .venv/bin/python benchmarks/pynn_overhead.py [--repeat 3] [--durations 300,2000,8000]

Writes benchmarks/results/pynn_overhead.md. Not a test: shared, noisy machine (2 cores here).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import platform
import pstats
import shutil
import statistics
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import importlib  # noqa: E402

import backends  # noqa: E402
import snn_compile  # noqa: E402
from events.synthetic import crossings  # noqa: E402
from snn_compile.pynn_command import run_script  # noqa: E402
from snn_graph.program import Recording  # noqa: E402

YAML = ROOT / "pinball_model" / "pinball.yaml"
BUILD = importlib.import_module("pynn_io.build")  # the module (the package's ``build`` is its function)
STATE = importlib.import_module("pynn_io.simulator").state
POPULATION = importlib.import_module("pynn_io.populations").Population
#: parts of (b) timed on their own (unprofiled): (class, method, name)
PARTS = [(importlib.import_module("pynn_io.projections").Projection, "__init__", "Projection.__init__"),
         (POPULATION, "_create_cells", "Population._create_cells"), (POPULATION, "get_data", "Population.get_data")]


def run_yaml(events, duration):
    t0 = time.perf_counter()
    program = snn_compile.compile(snn_compile.load(str(YAML)), "reference")
    t1 = time.perf_counter()
    rec = program.run(events, duration)
    t2 = time.perf_counter()
    return rec, {"build": t1 - t0, "run": t2 - t1, "total": t2 - t0}


@contextmanager
def timed_front_end(times, profiler=None):
    """Times compile_state and the compiled program's step (pausing ``profiler`` inside step)."""
    original = BUILD.compile_state

    def compile_state(state):
        t = time.perf_counter()
        times.setdefault("script_until_compile", t - times["start"])
        original(state)
        times["compile"] = times.get("compile", 0.0) + time.perf_counter() - t
        step = state.program.step

        def timed_step(*args, **kwargs):
            if profiler:
                profiler.disable()
            t = time.perf_counter()
            try:
                return step(*args, **kwargs)
            finally:
                times["run"] = times.get("run", 0.0) + time.perf_counter() - t
                if profiler:
                    profiler.enable()
        state.program.step = timed_step

    def part(method, key):
        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                times[key] = times.get(key, 0.0) + time.perf_counter() - t
        return timed

    # the state's builder where the state has one (pynn_io/__init__.py sets it), else the module's function
    holder, name = (STATE, "builder") if getattr(STATE, "builder", None) is original else (BUILD, "compile_state")
    setattr(holder, name, compile_state)
    saved = [(cls, attr, cls.__dict__.get(attr)) for cls, attr, _ in PARTS] if profiler is None else []
    for cls, attr, key in PARTS if profiler is None else []:
        setattr(cls, attr, part(getattr(cls, attr), key))
    try:
        yield
    finally:
        setattr(holder, name, original)
        for cls, attr, method in saved:
            setattr(cls, attr, method) if method is not None else delattr(cls, attr)


def run_pynn(script, ev_path, out, duration, profiler=None):
    times = {"start": time.perf_counter()}
    with timed_front_end(times, profiler):
        if profiler:
            profiler.enable()
        run_script(script, "reference", {}, ["--input", str(ev_path), "--duration", str(duration), "--out", str(out)])
        if profiler:
            profiler.disable()
    total = time.perf_counter() - times.pop("start")
    times["script"] = times.pop("script_until_compile")
    times["read-out"] = total - times["script"] - times["compile"] - times["run"]
    times["total"] = total
    return Recording.from_npz(out), times


def same_spikes(npz_rec, yaml_rec):
    """Every population of the npz against the YAML run: (population, spikes, identical)."""
    return [(k, len(npz_rec.spikes[k][0]), bool(np.array_equal(npz_rec.spikes[k][0], yaml_rec.spikes[k][0])
             and np.array_equal(npz_rec.spikes[k][1], yaml_rec.spikes[k][1]))) for k in sorted(npz_rec.spikes)]


def stacked_crossings(duration_ms: float) -> np.ndarray:
    """``events.synthetic.crossings`` at 45, 135, 225, 315, 0, 90, 180 and 270 degrees one after the other
    (each four passes, about 2.2 s), cut to ``duration_ms``."""
    parts, t0 = [], 0
    for angle in (45, 135, 225, 315, 0, 90, 180, 270):
        ev, dur = crossings(angle)
        ev = ev.copy()
        ev["t"] += t0
        parts.append(ev)
        t0 += int(dur * 1000)
        if t0 >= duration_ms * 1000:
            break
    events = np.concatenate(parts)
    return events[events["t"] < duration_ms * 1000]


def measure(script, tmp, duration, repeat):
    """First calls, then ``repeat`` alternating runs of (a) and (b): (first_a, first_b, a, b, identical, check)."""
    events = stacked_crossings(duration)
    ev_path, out = tmp / f"events_{duration:g}.npy", tmp / "out.npz"
    np.save(ev_path, events)
    first_a = run_yaml(events, duration)[1]["total"]
    first_b = run_pynn(script, ev_path, out, duration)[1]["total"]
    a_runs, b_runs, checks = [], [], []
    for _ in range(repeat):
        yaml_rec, ta = run_yaml(events, duration)
        npz_rec, tb = run_pynn(script, ev_path, out, duration)
        a_runs.append(ta), b_runs.append(tb), checks.append(same_spikes(npz_rec, yaml_rec))
    med = (lambda runs, k: statistics.median(r[k] for r in runs))
    a = {k: med(a_runs, k) for k in a_runs[0]}
    b = {k: med(b_runs, k) for k in b_runs[0]}
    b["build+run"] = med([{"x": r["script"] + r["compile"] + r["run"]} for r in b_runs], "x")
    return {"events": len(events), "first_a": first_a, "first_b": first_b, "a": a, "b": b,
            "identical": all(ok for c in checks for _, _, ok in c), "check": checks[-1], "ev_path": ev_path}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--durations", default="300,2000,8000", help="ms, comma-separated (default 300,2000,8000)")
    ap.add_argument("--top", type=int, default=10)
    args = ap.parse_args()
    durations = [float(d) for d in args.durations.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="pynn_overhead_"))
    t = time.perf_counter()
    script = backends.compile(snn_compile.load(str(YAML)), "spinnaker").write(tmp / "deploy")
    write_s = time.perf_counter() - t
    results = {d: measure(script, tmp, d, args.repeat) for d in durations}
    D = durations[0]
    profiler = cProfile.Profile()
    _, tp = run_pynn(script, results[D]["ev_path"], tmp / "out.npz", D, profiler)
    buf = io.StringIO()
    stats = pstats.Stats(profiler, stream=buf)
    rows = sorted(((ct, nc, tt, f) for f, (cc, nc, tt, ct, _) in stats.stats.items()), reverse=True)
    skip = ("run_script", "run_path", "_run_module_code", "_run_code", "<module>", "main", "timed_step",
            "compile_state", "disable", "enable", "<built-in method builtins.exec>")
    top = [r for r in rows if r[3][2] not in skip][:args.top]

    md = ["# PyNN front end overhead on the pinball network (pynn_overhead)", "",
          f"`python benchmarks/pynn_overhead.py {' '.join(sys.argv[1:])}`".replace(" `", "`") +
          f" on {platform.node()} ({platform.machine()}, 2 cores, CPU only), Python {platform.python_version()}. "
          "Input: `events.synthetic.crossings` at eight angles one after the other, cut to each duration; target "
          f"reference. Medians of {args.repeat} alternating runs per path in one process (s). (a) is the YAML "
          "path: load + compile, then Program.run. (b) is the SpiNNaker deployment's `run_pinball.py` run by "
          "`run_script`: the script up to its first run() (reading its events and 36 connection files, "
          "populations, projections, recording), the front end's compile (IR + backends.compile), the simulation, "
          "and the read-out (get_data into neo, the script's npz).", "",
          "| duration (ms) | events | (a) build | (a) run | (a) total | (b) script | (b) compile | (b) run "
          "| (b) build + run | **(b)/(a), build + run** | (b) read-out | (b)/(a) with read-out | spikes identical |",
          "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for d, r in results.items():
        a, b = r["a"], r["b"]
        md.append(f"| {d:g} | {r['events']} | {a['build']:.3f} | {a['run']:.3f} | {a['total']:.3f} | {b['script']:.3f} "
                  f"| {b['compile']:.3f} | {b['run']:.3f} | {b['build+run']:.3f} "
                  f"| **{b['build+run'] / a['total']:.2f}x** | {b['read-out']:.3f} | {b['total'] / a['total']:.2f}x "
                  f"| {r['identical']} |")
    r = results[D]
    md += ["", f"First calls in the process (pyNN, neo imported already), at {D:g} ms: (a) {r['first_a']:.3f} s, "
           f"(b) {r['first_b']:.3f} s. Inside (b) at {D:g} ms, unprofiled medians (s): "
           + ", ".join(f"{k} {r['b'][k]:.3f}" for _, _, k in PARTS if k in r["b"])
           + " (the first two within the script's part, get_data within the read-out). Writing the deployment "
           f"(once, not counted): {write_s:.3f} s.", "",
           f"Spikes identical, YAML run vs the script's npz, every repeat at every duration: "
           f"**{all(x['identical'] for x in results.values())}** — at {D:g} ms: "
           + ", ".join(f"{k} {n}{'' if ok else ' DIFFERS'}" for k, n, ok in r["check"]) + ".", "",
           f"## (b)'s extra cost at {D:g} ms: top {args.top} by cumulative time", "",
           f"cProfile of one (b) run, paused inside the program's step (so the simulation is left out): "
           f"{tp['total']:.3f} s in all under the profiler, {tp['run']:.3f} s of it unprofiled simulation. "
           "Wrappers (run_script, runpy, the script's main) left out.", "",
           "| cumulative (s) | own (s) | calls | function |", "|---:|---:|---:|---|"]
    for ct, nc, tt, (file, line, name) in top:
        where = file.split("site-packages/")[-1].replace(str(ROOT) + "/", "").replace(str(tmp) + "/", "DIR/")
        md.append(f"| {ct:.3f} | {tt:.3f} | {nc} | `{name}` ({where}:{line}) |")
    text = "\n".join(md) + "\n"
    print(text)
    (ROOT / "benchmarks" / "results").mkdir(parents=True, exist_ok=True)
    (ROOT / "benchmarks" / "results" / "pynn_overhead.md").write_text(text)
    shutil.rmtree(tmp, ignore_errors=True)
    return text


if __name__ == "__main__":
    main()
