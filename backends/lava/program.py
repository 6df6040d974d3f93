"""The lava target: the graph as Lava processes, run in ``.venv-lava`` beside this interpreter.

lava-nc 0.10.0 needs Python 3.10 and numpy < 2, so it cannot share ``.venv``. This side
lowers the graph (every constant, exp included, computed here in float64; the CSR
delivery lists in the reference's order), writes it as npz (no pickles), and drives
:mod:`backends.lava.runner` as a subprocess in its own process group: one Lava process per
population (:mod:`backends.lava.models`), which steps with the reference's own
operations (:mod:`backends.reference.semantics`), so the spikes are the reference's.

``step()`` streams: the runner keeps Lava paused between packages. The process group is
ended after every run, failure or timeout, so no Lava process outlives its program.
"""

from __future__ import annotations

import atexit
import dataclasses
import functools
import importlib.util
import json
import os
import select
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from snn_graph.errors import GraphError
from snn_graph.graph import Graph, csr_indptr, current_offsets
from snn_graph.program import Program, Recording

ROOT = Path(__file__).resolve().parents[2]
RUNNER = Path(__file__).with_name("runner.py")
MAX_INPUTS = 16  # = models/lava_models.py
SETUP = ("make lava-env (Python 3.10 and lava-nc 0.10.0 in .venv-lava), or: python3.10 -m venv .venv-lava && "
         ".venv-lava/bin/pip install lava-nc==0.10.0; SNN_COMPILE_LAVA_PYTHON may name another interpreter")


#: The reference's step rules, which the Lava processes run (read by path: a target imports no other's)
SEMANTICS = Path(__file__).resolve().parents[1] / "reference" / "semantics.py"


@functools.lru_cache(maxsize=None)
def models() -> tuple[str, ...]:
    """The Lava target's table of models: every kind with a rule in ``RULES`` of
    backends/reference/semantics.py runs in the floating-point ``Population`` process of
    models/lava_models.py, which steps that rule; a new model's rule is its Lava row. (The
    fixed-point, Loihi column is loihi.py's ``LOIHI``.)"""
    spec = importlib.util.spec_from_file_location("snn_compile_semantics", SEMANTICS)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return tuple(mod.RULES)


def lava_python() -> Path | None:
    """The interpreter of the Lava environment, or None where it is not set up."""
    env = os.environ.get("SNN_COMPILE_LAVA_PYTHON")
    path = Path(env) if env else ROOT / ".venv-lava" / "bin" / "python"
    return path if path.exists() else None


def lowered(graph: Graph) -> tuple[dict, dict]:
    """(JSON description, arrays) of the graph as the runner builds it."""
    names = list(graph.populations)
    ident = {n: f"p{k}" for k, n in enumerate(names)}
    routes_of = {n: [] for n in names}
    arrays = {}
    for proj in graph.projections:
        syn = graph.expand(proj)
        n_pre = graph.populations[proj.pre].size
        for d, pre, post, weight in syn.by_delay():
            key = f"r{len(arrays) // 3}"
            arrays[f"{key}.indptr"] = csr_indptr(pre, n_pre)
            arrays[f"{key}.targets"] = post.astype(np.int64)
            arrays[f"{key}.weights"] = weight.astype(np.float64)
            routes_of[proj.post].append((proj.pre, proj.receptor, int(d), key))
    pops = []
    kinds = models()
    for n in names:
        p = graph.populations[n]
        d = {"name": n, "ident": ident[n], "n": p.size, "source": p.is_source}
        if not p.is_source:
            pres = list(dict.fromkeys(pre for pre, *_ in routes_of[n]))
            if len(pres) > MAX_INPUTS:
                raise GraphError(f"population {n!r} has {len(pres)} pre populations; a Lava population process "
                                 f"takes {MAX_INPUTS}", fix="merge pre populations, or raise MAX_INPUTS in "
                                                            "backends/lava/models/lava_models.py and program.py")
            c = p.constants(graph.dt)
            if p.model.kind not in kinds:
                raise GraphError(f"population {n!r}: model {p.model.kind!r} has no Lava lowering",
                                 fix="add its step to RULES in backends/reference/semantics.py, which the Lava "
                                     f"processes run (known: {', '.join(kinds)})")
            d.update(kind=p.model.kind, receptors=list(p.model.receptors),
                     inputs=[{"ident": ident[q], "n": graph.populations[q].size} for q in pres],
                     routes=[{"port": pres.index(pre), "receptor": r, "delay": dl, "key": key}
                             for pre, r, dl, key in routes_of[n]],
                     constants=dataclasses.asdict(c), initial=sorted(p.initial))
            for var, values in p.initial.items():  # per-neuron initial state, beside the routes' arrays
                arrays[f"{ident[n]}.initial.{var}"] = values
        pops.append(d)
    import networkx as nx

    und = nx.Graph()
    und.add_nodes_from(names)
    und.add_edges_from((p.pre, p.post) for p in graph.projections)
    heads = [ident[min(c, key=names.index)] for c in nx.connected_components(und)]
    return {"populations": pops, "components": sorted(heads, key=lambda i: int(i[1:]))}, arrays


class _Runner:
    """The runner subprocess, in its own session (process group), spoken to line by line."""

    def __init__(self, python: Path, work: Path, timeout_s: float):
        self.work, self.timeout_s = work, timeout_s
        self.proc = subprocess.Popen([str(python), str(RUNNER), str(work)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=open(work / "runner.log", "w"), text=True,
                                     start_new_session=True, cwd=str(work))
        self.pgid = self.proc.pid
        atexit.register(self.close)

    def wait_ready(self):
        self._expect("ready")

    def _expect(self, word: str) -> str:
        deadline = time.monotonic() + self.timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                self.kill()
                raise GraphError(f"the Lava runner gave no {word!r} within {self.timeout_s:g} s; its process "
                                 f"group was ended", fix="pass timeout_s=... for longer runs")
            ready, _, _ = select.select([self.proc.stdout], [], [], min(left, 1.0))
            if ready:
                line = self.proc.stdout.readline()
                if line.startswith(word):
                    return line
                if line == "":
                    self.kill()
                    log = (self.work / "runner.log").read_text().strip().splitlines()
                    raise GraphError("the Lava run failed:\n" + "\n".join(log[-12:]),
                                     fix="see the runner's messages above")

    def advance(self, t0: int, n: int):
        self.proc.stdin.write(f"advance {t0} {n}\n")
        self.proc.stdin.flush()
        self._expect("done")

    def kill(self):
        """End every process of the runner's group and wait (up to 10 s) until none is left."""
        deadline = time.monotonic() + 10.0
        while True:
            try:
                os.killpg(self.pgid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                break
            if self.proc.poll() is None:
                try:
                    self.proc.wait(timeout=0.5)
                except subprocess.TimeoutExpired:
                    pass
            if time.monotonic() > deadline:
                break
            time.sleep(0.05)

    def close(self):
        atexit.unregister(self.close)
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=20)
            except (BrokenPipeError, OSError, subprocess.TimeoutExpired):
                pass
        self.kill()  # whatever Lava left in the group


class LavaProgram(Program):
    """The graph as Lava processes (one per population), spike-identical to the reference."""

    target = "lava"

    def __init__(self, graph: Graph, progress: bool | None = None, timeout_s: float = 600.0):
        super().__init__(graph)
        self.python = lava_python()
        if self.python is None:
            raise GraphError("the lava target needs the Lava environment .venv-lava, which is not set up",
                             fix=SETUP)
        self.timeout_s = float(timeout_s)
        self.meta, self.arrays = lowered(graph)
        self.runner = None
        self.work = None
        self.last_pgid = None
        self.reset()

    def reset(self):
        self.close()
        self.t = 0

    def close(self):
        if self.runner is not None:
            self.runner.close()
            self.runner = None
        if self.work is not None:
            shutil.rmtree(self.work, ignore_errors=True)
            self.work = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def _start(self):
        self.work = Path(tempfile.mkdtemp(prefix="snn_lava_"))
        np.savez(self.work / "network.npz", meta=np.array(json.dumps(self.meta)), **self.arrays)
        self.runner = _Runner(self.python, self.work, self.timeout_s)
        self.last_pgid = self.runner.pgid  # for checks that nothing of it outlives the program
        self.runner.wait_ready()

    def _advance(self, spikes, n_steps):
        (spikes,) = spikes
        if n_steps == 0:
            return [Recording.empty(self.dt, self.t, self.graph.populations)]
        if self.runner is None:
            self._start()
        ident = {p["name"]: p["ident"] for p in self.meta["populations"]}
        pkg = {"n_steps": np.int64(n_steps)}
        for name, (steps, idx) in spikes.items():
            pkg[f"{ident[name]}.steps"] = steps.astype(np.int64)
            pkg[f"{ident[name]}.idx"] = idx.astype(np.int64)
        for name in ident:  # each step's bias where currents are injected: i_offset plus them, as the reference adds
            off = current_offsets(self.graph, name, self.t, n_steps)
            if off is not None:
                pkg[f"{ident[name]}.bias"] = self.graph.populations[name].constants(self.dt).i_offset + off
        np.savez(self.work / f"pkg_{self.t}.npz", **pkg)
        self.runner.advance(self.t, n_steps)
        rec = {}
        for name, i in ident.items():
            f = self.work / f"{i}_{self.t}.npz"
            with np.load(f) as z:
                rec[name] = (z["times"].copy(), z["indices"].copy())
            f.unlink()
        (self.work / f"pkg_{self.t}.npz").unlink()
        return [Recording(self.dt, self.t, n_steps, rec)]

    def run(self, events, duration_ms: float):
        try:
            return super().run(events, duration_ms)
        finally:
            self.close()


def compile_lava(graph: Graph, progress: bool | None = None, timeout_s: float = 600.0) -> LavaProgram:
    return LavaProgram(graph, progress=progress, timeout_s=timeout_s)
