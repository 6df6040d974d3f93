"""The front end's simulator state: what the script has declared, and the program that runs it.

The script's calls build populations and projections here; the first ``run()`` turns them into one IR
graph (:mod:`pynn_io.build`) and hands it to ``state.compiler`` — ``backends.compile``, set by the face
``snn_compile.pynn``, since this floor knows no backend. The network may change whenever the clock is
at 0 (before the first run, or after ``reset()``): the next run compiles it again. A change while the
simulation has advanced is refused, since a compiled program's parameters are fixed.
"""

from __future__ import annotations

import numpy as np
from pyNN import common

from .errors import PyNNError

name = "snn-compile"


class ID(int, common.IDMixin):
    def __init__(self, n):
        int.__init__(n)
        common.IDMixin.__init__(self)


class State(common.control.BaseState):
    """The declared network, the clock, the compiled program and what it has recorded so far."""

    def __init__(self):
        super().__init__()
        self.mpi_rank, self.num_processes = 0, 1
        self.compiler = None  # (graph, target, **options) -> Program; set by snn_compile.pynn
        self.builder = None  # state -> None: builds the graph and compiles it (pynn_io.build.compile_state)
        self.target_default = None  # (target, options) a command line imposes on the script's setup()
        self.target, self.options = "reference", {}
        self.min_delay = self.max_delay = "auto"
        self.seed = 0
        self.name = "pynn_network"
        #: whose meanings a script's calls have where PyNN's and sPyNNaker's differ (docs/pynn.md):
        #: "spynnaker" (the default; the studies to port) or "pynn" (a pyNN.nest / brian2 / neuron script)
        self.dialect = self.default_dialect = "spynnaker"
        self.segment_counter = -1
        self.t, self.dt = 0.0, 0.1
        self.clear()

    def clear(self) -> None:
        """Forget the network (``setup()`` and ``end()``)."""
        self.populations, self.projections, self.current_sources = [], [], []
        self.recorders = set()
        self.write_on_end = []
        self.id_counter = 0
        self.fed, self._longest = {}, (0, {})  # this segment's source events; the longest segment's (steps, events)
        self.horizon = 0  # the most steps any segment has run since the network was compiled
        self.program = self.graph = self.plan = None
        self.changed = True
        self.sources_changed = False  # a spike source's times changed: the plan reads them again
        self.reset()

    def reset(self) -> None:
        """Back to t = 0, a new segment; the network as declared (it compiles again if it changed)."""
        if self.fed and self.steps >= self._longest[0]:
            self._longest = (self.steps, self.fed)
        self.running = False
        self.t = 0.0
        self.t_start = 0
        self.segment_counter += 1
        self.spikes: dict = {}  # population -> list of (steps, indices) per run() call of this segment
        self.v: dict = {}  # population -> list of (steps x neurons) arrays
        self.v_start: dict = {}  # population -> v where its recorded trace starts (after get_data(clear=True))
        self.syn: dict = {}  # population -> list of (steps x 2 x neurons) arrays: excitatory, inhibitory
        self.syn_start: dict = {}  # population -> (2 x neurons) where its recorded traces start
        self.fed = {}  # source population -> the event arrays this segment's runs were given
        if self.program is not None:
            self.program.reset()
        if self.plan is not None:
            self.plan.rewind()

    def declare(self, what: str) -> None:
        """Note a change to the network; refused once the simulation has advanced."""
        if self.t > 0:
            raise PyNNError(f"{what} after run(): the network is compiled for its target and fixed while it "
                            f"runs (now at t = {self.t:g} ms)",
                            fix="make the change before the first run(), or call reset() first")
        self.changed = True

    def longest_fed(self) -> dict:
        """The events the longest segment's runs fed each source (what ``--check`` replays on every target)."""
        steps, fed = self._longest
        if self.fed and self.steps >= steps:
            fed = self.fed
        return {name: np.concatenate(parts) for name, parts in fed.items()}

    def unique_name(self, label: str) -> str:
        """The label, or the label with ``_2``, ``_3``, ... where an earlier population has it."""
        taken = {p._ir_name for p in self.populations}
        name, k = label, 1
        while name in taken:
            k += 1
            name = f"{label}_{k}"
        return name

    @property
    def steps(self) -> int:
        return int(round(self.t / self.dt))

    def run_until(self, tstop: float) -> None:
        n = (tstop - self.t) / self.dt
        n_steps = int(round(n))
        if abs(n - n_steps) > 1e-6:
            raise PyNNError(f"run until {tstop:g} ms is not a whole number of steps of dt = {self.dt:g} ms "
                            f"from t = {self.t:g} ms", fix=f"run for a multiple of {self.dt:g} ms")
        if self.changed or self.program is None:
            self.builder(self)
        elif self.sources_changed:
            self.plan.read_arrays(self.populations)
        self.sources_changed = False
        if n_steps > 0:
            if self.graph.currents:  # an AC or noisy source's steps, lowered as far as this run goes
                self.graph.currents[:] = self.plan.currents(self.steps + n_steps)
            events = self.plan.events(self.steps, self.steps + n_steps)
            for name, ev in events.items():
                self.fed.setdefault(name, []).append(ev)
            rec = self.program.step(events, n_steps * self.dt)
            for pop, (steps, idx) in rec.spikes.items():
                self.spikes.setdefault(pop, []).append((np.asarray(steps), np.asarray(idx)))
            for pop, v in rec.v.items():
                self.v.setdefault(pop, []).append(np.asarray(v, dtype=np.float64))
            for pop, g in rec.syn.items():
                self.syn.setdefault(pop, []).append(np.asarray(g, dtype=np.float64))
        self.t = (self.steps + n_steps) * self.dt
        self.horizon = max(self.horizon, self.steps)
        self.running = True

    def run(self, simtime: float) -> None:
        self.run_until(self.t + simtime)


state = State()
