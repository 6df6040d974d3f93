"""Lowering to Brian2: runtime (numpy or cython code generation) and C++ standalone.

Mapping of the sPyNNaker update order onto Brian2's schedule. Brian2 runs,
each step: ``before_thresholds`` -> ``thresholds`` -> ``synapses`` -> ... We
put the whole neuron update of DESIGN.md (arrival, TDE latch, membrane,
threshold test, reset, refractory, decay and flush) in one ``run_regularly``
at ``before_thresholds``; it sets the boolean ``spiked`` that is the group's
threshold condition, so the spike of step t is registered at step t. Spike
delivery (``synapses`` slot) comes after, so a spike of step t with a Brian2
delay of d - 1 steps lands in the accumulators during step t + d - 1 and is
used by the update at step t + d: the IR's delay d.

Exactness. Arriving weights are summed into one accumulator per route
(projection and delay) by ``on_pre: acc_k_post += w``; Brian2 applies the
spiking synapses in order of spiking neuron, then synapse, which we create in
the reference's CSR order, and the update sums the accumulators in
declaration order, as the reference does. All variables are dimensionless
numbers in PyNN units (ms, nF, mV, nA), so no unit conversion rounds them;
every statement is one binary operation, so Brian2's symbolic rewriting
cannot reassociate sums or products; branches are written as exact selects
(``x * s + y * (1 - s)`` with s in {0, 1}); compiled code is built without
fast-math or FMA contraction. The result is spike-identical to the reference.

Batches: B streams are B copies of every population inside the same groups
(neuron b * n + i), with block-diagonal synapses.
"""

from __future__ import annotations

import re

from pathlib import Path

import numpy as np

from snn_graph.cache import build_cache_dir
from snn_graph.errors import GraphError
from snn_graph.graph import Graph, current_offsets
from snn_graph.models import FLUSH_THRESHOLD
from snn_graph.program import Program, Recording, check_record_syn, check_record_v

from .models import RECEPTOR_VARIABLE, model_of

DEVICES = ("runtime", "cpp_standalone")
CODEGEN = ("numpy", "cython")
#: no fast-math, no FMA contraction: the same IEEE operations as numpy
EXACT_FLAGS = ["-w", "-O2", "-ffp-contract=off", "-fno-fast-math"]


def make_jobs() -> list[str]:
    """``make``'s jobs for a standalone build: SNN_COMPILE_MAKE_JOBS if set (0: make's unlimited ``-j``,
    Brian2's own default), else one per CPU this process may use. Unlimited, the pinball project starts
    its 206 compilers (one per code object) at once: on 2 cores its cold build took 80-93 s, against 57-62 s
    two at a time (benchmarks/brian2_make_jobs.py)."""
    import os

    env = os.environ.get("SNN_COMPILE_MAKE_JOBS", "").strip()
    if env:
        if not env.isdigit():
            raise GraphError(f"SNN_COMPILE_MAKE_JOBS must be a whole number of jobs, got {env!r}",
                             fix="set it to 1 or more (0: as many as make starts)")
        return ["-j"] if int(env) == 0 else ["-j", env]
    return ["-j", str(len(os.sched_getaffinity(0)))]


def cache_root() -> Path:
    """Compiled Brian2 code is kept inside the project (``.cache/brian2``) unless SNN_COMPILE_BUILD_CACHE says where."""
    return build_cache_dir("brian2")


def project_dir(graph: Graph, batch: int) -> Path:
    """The cpp_standalone project of a network and batch, kept between runs."""
    return cache_root() / "standalone" / f"{graph.name}_b{batch}"


def project_lock(directory: Path) -> Path:
    """The lock file a process holds while it builds or runs the project in ``directory``."""
    return directory.with_name(directory.name + ".lock")


def _routes(graph: Graph):
    """(route id, projection, delay, synapses) in declaration order, delays ascending."""
    out = []
    for proj in graph.projections:
        for d, pre, post, weight in graph.expand(proj).by_delay():
            out.append((f"r{len(out)}", proj, d, pre, post, weight))
    return out


def _update_code(row, receptors: tuple, acc: dict, injected: str | None = None) -> str:
    """The discrete-time update of DESIGN.md as Brian2 abstract code, one binary operation per statement:
    the arrival (step 1), the model's row (step 2: backends/brian2/models.py), the decay and flush (step 3).
    ``injected``: the name of the TimedArray of the group's injected currents (its bias is i_offset plus
    them, as the reference's), looked up in the namespace of each run."""
    lines = []
    alpha = row.synapse == "alpha"
    for r in receptors:
        var = RECEPTOR_VARIABLE[r]
        names = acc.get(r, [])
        if not names:
            if alpha:
                lines.append(f"{var} = lin_{var} * exp_{var}")
            continue
        lines.append(f"w_{var} = {names[0]}")
        for a in names[1:]:
            lines.append(f"w_{var} = w_{var} + {a}")
        for a in names:
            lines.append(f"{a} = 0")
        lines += _alpha_arrival(var) if alpha else [f"tw_{var} = w_{var} * init_{var}", f"{var} = {var} + tw_{var}"]
    code = list(row.code)
    if injected:
        at = code.index("current = t_in + i_offset")
        code[at:at + 1] = [f"t_cs = t - {injected}_t0", f"i_cs = {injected}(t_cs, i)", "b_cs = i_offset + i_cs",
                           "current = t_in + b_cs"]
    lines += code
    for r in receptors:
        var = RECEPTOR_VARIABLE[r]
        if alpha:  # sPyNNaker's alpha_shaping: lin grows by the last input, exp decays and flushes
            lines += [f"lq_{var} = q_{var} * init_{var}", f"lin_{var} = lin_{var} + lq_{var}",
                      f"exp_{var} = exp_{var} * decay_{var}",
                      f"exp_{var} = exp_{var} * int(abs(exp_{var}) >= {FLUSH_THRESHOLD!r})"]
            continue
        lines += [f"{var} = {var} * decay_{var}", f"{var} = {var} * int(abs({var}) >= {FLUSH_THRESHOLD!r})"]
    return "\n".join(lines)


def _alpha_arrival(var: str) -> list[str]:
    """sPyNNaker's add_input_alpha where this step's summed input is positive (exact selects): q = w,
    exp <- exp decay + 1, lin <- (lin + w dt/tau^2) (1 - 1/exp); then the receptor's current lin * exp."""
    return [f"pos_{var} = int(w_{var} > 0)",
            f"qk_{var} = q_{var} * (1 - pos_{var})", f"qn_{var} = w_{var} * pos_{var}", f"q_{var} = qk_{var} + qn_{var}",
            f"ed_{var} = exp_{var} * decay_{var}", f"e1_{var} = ed_{var} + 1.0", f"ea_{var} = e1_{var} * pos_{var}",
            f"eb_{var} = exp_{var} * (1 - pos_{var})", f"exp_{var} = ea_{var} + eb_{var}",
            # (lin + w dt/tau^2) (1 - 1/exp), where exp is the new one (1 where no input came: no division by 0)
            f"no_{var} = 1 - pos_{var}", f"es_{var} = ea_{var} + no_{var}", f"ei_{var} = 1.0 / es_{var}",
            f"ef_{var} = 1.0 - ei_{var}",
            f"lw_{var} = w_{var} * init_{var}", f"l1_{var} = lin_{var} + lw_{var}", f"lf_{var} = l1_{var} * ef_{var}",
            f"la_{var} = lf_{var} * pos_{var}",
            f"lb_{var} = lin_{var} * (1 - pos_{var})", f"lin_{var} = la_{var} + lb_{var}",
            f"{var} = lin_{var} * exp_{var}"]


#: steps per Brian2 run where currents are injected (each run's TimedArray holds them: no dense array of a long run)
CURRENT_PIECE = 4096


class Brian2Program(Program):
    """The graph as Brian2 NeuronGroups and Synapses."""

    target = "brian2"

    def __init__(self, graph: Graph, device: str = "runtime", codegen: str = "numpy", batch: int = 1,
                 progress: bool | None = None, record_v=(), record_syn=()):
        super().__init__(graph)
        self.record_v = check_record_v(graph, record_v)
        self.record_syn = check_record_syn(graph, record_syn)
        if (self.record_v or self.record_syn) and device != "runtime":
            raise GraphError("recording v or the synapses runs on Brian2's runtime device", fix="use device runtime")
        if graph.currents and device != "runtime":
            raise GraphError(f"current {graph.currents[0].label!r}: injected currents run on Brian2's runtime device",
                             fix="use device runtime")
        if device not in DEVICES:
            raise GraphError(f"unknown Brian2 device {device!r}", fix=f"use one of {', '.join(DEVICES)}")
        if codegen not in CODEGEN:
            raise GraphError(f"unknown Brian2 code generation target {codegen!r}",
                             fix=f"use one of {', '.join(CODEGEN)}")
        if not (isinstance(batch, int) and batch >= 1):
            raise GraphError(f"batch must be a positive integer, got {batch!r}", fix="use batch=1 or more")
        self.device = device
        self.codegen = codegen
        self.progress = progress
        self.batch = batch
        self.routes = _routes(graph)
        self.net = None
        if device == "runtime":
            self._build_runtime()
        self.reset()

    # ------------------------------------------------------------------ building
    def _configure(self):
        import brian2 as b2

        b2.prefs.codegen.target = self.codegen
        b2.prefs.codegen.cpp.extra_compile_args_gcc = EXACT_FLAGS
        b2.prefs.codegen.cpp.extra_compile_args_msvc = []
        b2.prefs.codegen.runtime.cython.cache_dir = str(cache_root() / "cython")
        b2.prefs.logging.console_log_level = "WARNING"
        b2.defaultclock.dt = self.dt * b2.ms

    def _objects(self, source_spikes=None):
        """Brian2 groups, synapses and monitors of the graph (in the current device)."""
        import brian2 as b2

        B, g = self.batch, self.graph
        groups, monitors, objects = {}, {}, []
        acc = {}  # population -> receptor -> accumulator names, in declaration order
        for rid, proj, d, pre, post, w in self.routes:
            acc.setdefault(proj.post, {}).setdefault(proj.receptor, []).append(f"acc_{rid}")
        for k, (name, pop) in enumerate(g.populations.items()):
            n = pop.size * B
            ident = f"p{k}_{re.sub(r'[^A-Za-z0-9_]', '_', name)}"  # Brian2 names are identifiers
            if pop.is_source:
                idx, times = source_spikes(name) if source_spikes else (np.zeros(0, int), np.zeros(0))
                grp = b2.SpikeGeneratorGroup(n, idx, times * b2.ms, name=ident)
            else:
                c = pop.constants(self.dt)
                row = model_of(pop)
                model = ["v : 1", "refract : integer", "spiked : boolean"]
                model += [f"{RECEPTOR_VARIABLE[r]} : 1" for r in pop.model.receptors]
                model += [f"init_{RECEPTOR_VARIABLE[r]} : 1 (constant)" for r in pop.model.receptors]
                model += [f"decay_{RECEPTOR_VARIABLE[r]} : 1 (constant)" for r in pop.model.receptors]
                model += [f"{k} : {'integer' if k in row.integers else '1'} (constant)" for k in row.constants]
                model += [f"{k} : 1" for k in row.state]
                model += [f"{a} : 1" for names in acc.get(name, {}).values() for a in names]
                grp = b2.NeuronGroup(n, "\n".join(model), threshold="spiked", reset="", name=ident)
                for r in pop.model.receptors:
                    setattr(grp, f"init_{RECEPTOR_VARIABLE[r]}", c.init[r])
                    setattr(grp, f"decay_{RECEPTOR_VARIABLE[r]}", c.decay[r])
                for k, (_, get) in row.constants.items():
                    setattr(grp, k, get(c))
                for k, get in row.state.items():  # every stream's copy of a neuron starts where it starts
                    setattr(grp, k, np.tile(pop.initial_array(k, get(c)), B) if k in pop.initial else get(c))
                grp.v = np.tile(pop.initial_array("v", c.v_init), B)
                injected = f"cs_{ident}" if any(cs.population == name for cs in g.currents) else None
                objects.append(grp.run_regularly(_update_code(row, pop.model.receptors, acc.get(name, {}), injected),
                                                 when="before_thresholds", name=f"{ident}_update"))
            groups[name] = grp
            monitors[name] = b2.SpikeMonitor(grp, record=True, name=f"{ident}_spikes")
        for rid, proj, d, pre, post, w in self.routes:
            n_pre, n_post = g.populations[proj.pre].size, g.populations[proj.post].size
            S = b2.Synapses(groups[proj.pre], groups[proj.post], "w : 1 (constant)",
                            on_pre=f"acc_{rid}_post += w", delay=(d - 1) * self.dt * b2.ms, name=f"syn_{rid}")
            offs = np.arange(B)
            S.connect(i=(offs[:, None] * n_pre + pre[None, :]).ravel(),
                      j=(offs[:, None] * n_post + post[None, :]).ravel())
            S.w = np.tile(w, B)
            objects.append(S)
        return groups, monitors, objects

    def _build_runtime(self):
        import brian2 as b2

        b2.set_device("runtime")
        self._configure()
        self.groups, self.monitors, objects = self._objects()
        #: v after each step's update (when="end": the update runs before the thresholds, nothing later moves v)
        self.v_monitors = {n: b2.StateMonitor(self.groups[n], "v", record=True, when="end", name=f"p{k}_v")
                           for k, n in enumerate(self.graph.populations) if n in self.record_v}
        self.syn_monitors = {n: b2.StateMonitor(self.groups[n], ["I_exc", "I_inh"], record=True, when="end",
                                                name=f"p{k}_syn")
                             for k, n in enumerate(self.graph.populations) if n in self.record_syn}
        self.net = b2.Network(*self.groups.values(), *self.monitors.values(), *objects, *self.v_monitors.values(),
                              *self.syn_monitors.values())
        self.net.store("initial")

    # ------------------------------------------------------------------ running
    def reset(self):
        self.t = 0
        if self.net is not None:
            self.net.restore("initial")
            self._seen = {n: 0 for n in self.monitors}
            self._state_seen = 0  # samples of the state monitors (v, synapses) already returned

    def _source_arrays(self, spikes, name):
        n = self.graph.populations[name].size
        idx = np.concatenate([sp[name][1] + b * n for b, sp in enumerate(spikes)]).astype(np.int64)
        steps = np.concatenate([sp[name][0] for sp in spikes]).astype(np.float64)
        return idx, steps * self.dt

    def _advance(self, spikes, n_steps):
        import brian2 as b2

        if self.device == "cpp_standalone":
            return self._standalone(spikes, n_steps)
        for name in self.groups:
            if self.graph.populations[name].is_source:
                idx, times = self._source_arrays(spikes, name)
                self.groups[name].set_spikes(idx, times * b2.ms)
        piece = CURRENT_PIECE if self.graph.currents else max(n_steps, 1)  # currents: a TimedArray per piece
        for k in range(0, n_steps, piece):
            steps = min(piece, n_steps - k)
            self.net.run(steps * self.dt * b2.ms, report=self._report(steps), report_period=1 * b2.second,
                         namespace=self._injected(self.t + k, steps))
        recs = self._collect(lambda name: (np.asarray(self.monitors[name].i[self._seen[name]:]),
                                           np.asarray(self.monitors[name].t[self._seen[name]:] / b2.ms)),
                             self.t, n_steps)
        for name, mon in self.monitors.items():
            self._seen[name] = mon.num_spikes
        for name, mon in self.v_monitors.items():  # (B * n, samples) -> per stream (steps, n)
            v = np.asarray(mon.v[:, self._state_seen:]).T
            n = self.graph.populations[name].size
            for b, rec in enumerate(recs):
                rec.v[name] = v[:, b * n:(b + 1) * n].astype(np.float64)
        for name, mon in self.syn_monitors.items():  # (B * n, samples) twice -> per stream (steps, 2, n)
            g = np.stack([np.asarray(mon.I_exc[:, self._state_seen:]).T, np.asarray(mon.I_inh[:, self._state_seen:]).T],
                         1)
            n = self.graph.populations[name].size
            for b, rec in enumerate(recs):
                rec.syn[name] = g[:, :, b * n:(b + 1) * n].astype(np.float64)
        self._state_seen += n_steps
        return recs

    def _injected(self, t0: int, n_steps: int):
        """The namespace of a run of steps t0 ..: per group with injected currents, a TimedArray of them over
        these steps (every stream the same) and the time it starts at; None (Brian2's own lookup) without any."""
        import brian2 as b2

        ns = {}
        for k, name in enumerate(self.graph.populations):
            off = current_offsets(self.graph, name, t0, n_steps)
            if off is not None:
                ident = f"cs_p{k}_{re.sub(r'[^A-Za-z0-9_]', '_', name)}"
                ns[ident] = b2.TimedArray(np.tile(off, (1, self.batch)), dt=self.dt * b2.ms)
                ns[f"{ident}_t0"] = t0 * self.dt * b2.ms
        return ns or None

    def _report(self, n_steps):
        """A tqdm progress bar for long runtime runs (on a terminal), as Brian2's report callback."""
        if self.progress is False or (self.progress is None and n_steps < 2000):
            return None
        from tqdm import tqdm

        bar = tqdm(total=n_steps, desc="brian2", unit="step", leave=False, disable=None if self.progress is None else False)

        def report(elapsed, completed, start, duration):
            bar.n = int(round(float(completed) * n_steps))
            bar.refresh()
            if completed >= 1.0:
                bar.close()

        return report

    def _collect(self, get, start, n_steps):
        per_stream = [{} for _ in range(self.batch)]
        for name, pop in self.graph.populations.items():
            i, t = get(name)
            steps = np.round(t / self.dt).astype(np.int64)
            for b in range(self.batch):
                sel = (i >= b * pop.size) & (i < (b + 1) * pop.size)
                s, k = steps[sel], i[sel] - b * pop.size
                order = np.lexsort((k, s))
                per_stream[b][name] = (s[order], k[order].astype(np.int64))
        return [Recording(self.dt, start, n_steps, sp) for sp in per_stream]

    def _standalone(self, spikes, n_steps):
        """Run a C++ standalone project over the whole input, in a fresh Python process.

        A fresh process per build keeps Brian2's generated names (hence file names) stable, so
        the compiled project in the cache is reused and only main.cpp (the duration) is rebuilt;
        it also keeps Brian2's global device state out of this process."""
        import subprocess
        import sys
        import tempfile

        from snn_graph.yaml_io import dumps

        if self.t != 0:
            raise GraphError("the Brian2 cpp_standalone device runs a whole recording at once; it cannot "
                             "continue from an earlier package", fix="use run(), or device='runtime' for step()")
        make_jobs()  # a bad SNN_COMPILE_MAKE_JOBS is refused here, in one line, not in the worker's traceback
        with tempfile.TemporaryDirectory() as tmp:
            job = Path(tmp) / "job.npz"
            arrays = {"graph": np.array(dumps(self.graph)), "batch": np.int64(self.batch),
                      "n_steps": np.int64(n_steps)}
            for p in self.graph.sources():
                idx, times = self._source_arrays(spikes, p.name)
                arrays[f"{p.name}.idx"], arrays[f"{p.name}.times"] = idx, times
            np.savez(job, **arrays)
            out = Path(tmp) / "out.npz"
            r = subprocess.run([sys.executable, "-m", "backends.brian2.standalone", str(job), str(out)],
                               capture_output=True, text=True)
            if r.returncode != 0 or not out.exists():
                tail = "\n".join((r.stderr or r.stdout).strip().splitlines()[-15:])
                raise GraphError(f"the Brian2 cpp_standalone build or run failed:\n{tail}",
                                 fix="check that g++ and make are installed; the project is in "
                                     f"{cache_root() / 'standalone'}")
            with np.load(out) as z:
                self.last_run_seconds = float(z["run_seconds"])
                data = {n: (z[f"{n}.i"], z[f"{n}.t"]) for n in self.graph.populations}
        return self._collect(lambda name: data[name], 0, n_steps)

    def _standalone_build(self, source_arrays, n_steps):
        """Inside the worker process: build, compile (cached by content) and run, holding the project's lock."""
        from brian2.utils.filelock import FileLock

        directory = project_dir(self.graph, self.batch)
        directory.parent.mkdir(parents=True, exist_ok=True)
        # one process at a time builds and runs a project: two (test workers, parallel sweeps, two terminals)
        # writing one folder's sources, objects and results at once break each other's build or read the
        # other's spikes; the second waits, then finds the code compiled
        with FileLock(str(project_lock(directory))):
            return self._standalone_locked(source_arrays, n_steps, directory)

    def _standalone_locked(self, source_arrays, n_steps, directory):
        import brian2 as b2

        b2.set_device("cpp_standalone", directory=str(directory), build_on_run=False)
        self._configure()
        b2.prefs.devices.cpp_standalone.openmp_threads = 0
        b2.prefs.devices.cpp_standalone.extra_make_args_unix = make_jobs()
        groups, monitors, objects = self._objects(lambda name: _padded(*source_arrays[name], n_steps * self.dt))
        net = b2.Network(*groups.values(), *monitors.values(), *objects)
        net.run(n_steps * self.dt * b2.ms, report=None)
        b2.device.build(directory=str(directory), compile=True, run=True, debug=False, clean=False)
        result = {"run_seconds": np.float64(getattr(b2.device, "_last_run_time", np.nan))}
        for name, mon in monitors.items():
            result[f"{name}.i"] = np.asarray(mon.i[:])
            result[f"{name}.t"] = np.asarray(mon.t[:] / b2.ms)
        return result


def _padded(idx, times, end_ms):
    """Input spikes padded to a power-of-two count with spikes after the end of the run (never
    emitted): the generated C++ declares array sizes, so equal sizes let a new input reuse the
    compiled project (only main.cpp, which holds the duration, is rebuilt)."""
    capacity = max(1024, 1 << int(np.ceil(np.log2(max(len(idx), 1)))))
    pad = capacity - len(idx)
    return (np.concatenate([idx, np.zeros(pad, np.int64)]),
            np.concatenate([times, end_ms + 10.0 + np.arange(pad, dtype=np.float64)]))


def compile_brian2(graph: Graph, **options) -> Brian2Program:
    return Brian2Program(graph, **options)
