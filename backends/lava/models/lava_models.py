"""Lava processes and float64 process models of the IR: one process per population.

Lava imports every .py file in this folder when it looks for process models: keep
only this file here. It runs inside ``.venv-lava`` (Python 3.10, numpy 1.26, lava-nc
0.10.0) and imports nothing of the project but ``backends/reference/semantics.py``,
loaded by path (``SEMANTICS`` below), so a population steps with exactly the
reference's operations.

Timing: in every step a process first sends the spikes of its previous step, then
receives its inputs' spikes of the previous step, then updates. A synapse of delay d
(>= 1) therefore delivers a spike of step s at step s + d, as in the reference, and a
recurrent loop cannot deadlock (sending never waits).
"""

import importlib.util
import os

import numpy as np
from lava.magma.core.decorator import implements, requires, tag
from lava.magma.core.model.py.model import PyLoihiProcessModel
from lava.magma.core.model.py.ports import PyInPort, PyOutPort
from lava.magma.core.model.py.type import LavaPyType
from lava.magma.core.process.ports.ports import InPort, OutPort
from lava.magma.core.process.process import AbstractProcess
from lava.magma.core.resources import CPU
from lava.magma.core.sync.protocols.loihi_protocol import LoihiProtocol

#: in-ports per population process: one per distinct pre population
MAX_INPUTS = 16
SEMANTICS = os.environ.get("SNN_COMPILE_SEMANTICS", "")


def _semantics():
    spec = importlib.util.spec_from_file_location("snn_compile_semantics", SEMANTICS)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class SpikeRaster(AbstractProcess):
    """A SpikeSource: replays the (step, neuron) spikes of each package, computed on the main side.
    ``lag`` 1 (a population's timing): step t sends the spikes of step t - 1; ``lag`` 0 sends
    those of step t (into Lava's own Dense, which adds the step)."""

    def __init__(self, n: int, lag: int = 1, **kwargs):
        super().__init__(n=n, lag=lag, **kwargs)
        self.s_out = OutPort(shape=(n,))


class SpikeWriter(AbstractProcess):
    """Records the spikes arriving on ``s_in`` (sent in the same step) and writes them, as the
    populations do, to ``<work>/<ident>_<t0>.npz`` at the end of each package."""

    def __init__(self, n: int, **kwargs):
        super().__init__(n=n, **kwargs)
        self.s_in = InPort(shape=(n,))


class Population(AbstractProcess):
    """A LIF, DeltaLIF or TDE population with its incoming projections folded in.

    ``inputs``: the sizes of the pre populations, one in-port each (``in0``...);
    ``routes``: dicts (port, receptor, delay, indptr, targets, weights) in the reference's
    route order; ``constants``: the fields of ``snn_graph.models.Constants``;
    ``work``: the folder of the package files (``pkg_<t0>.npz``, written by the runner before
    each run) and of the spikes written back (``<ident>_<t0>.npz``)."""

    def __init__(self, n: int, inputs: list, **kwargs):
        super().__init__(n=n, inputs=inputs, **kwargs)
        if len(inputs) > MAX_INPUTS:
            raise ValueError(f"{len(inputs)} pre populations; a Lava population process takes {MAX_INPUTS}")
        self.s_out = OutPort(shape=(n,))
        for k in range(MAX_INPUTS):
            setattr(self, f"in{k}", InPort(shape=(inputs[k] if k < len(inputs) else 1,)))


class _Packages:
    """Package bookkeeping shared by the models: at the first step of a package, its file says
    where it ends and (for a source) which neurons spike at which step. (Attribute names must
    not shadow the process model's own: ``start`` is the method that starts its ports.)"""

    def _packages(self, proc_params):
        """Start the bookkeeping: the folder, this process's file name, no package and no spikes yet."""
        self.work, self.ident = proc_params["work"], proc_params["ident"]
        self.pkg_end, self.pkg_start = 0, 0
        self.rec_t, self.rec_i = [], []

    def _package(self, t: int):
        if t == self.pkg_end:
            self.pkg_start = t
            with np.load(os.path.join(self.work, f"pkg_{t}.npz")) as z:
                self.pkg_end = t + int(z["n_steps"])
                if self.ident + ".steps" in z.files:
                    self.steps, self.idx = z[self.ident + ".steps"], z[self.ident + ".idx"]
                self.bias = z[self.ident + ".bias"] if self.ident + ".bias" in z.files else None  # injected currents

    def _flush(self, t: int):
        if t == self.pkg_end - 1:
            empty = np.zeros(0, dtype=np.int64)
            np.savez(os.path.join(self.work, f"{self.ident}_{self.pkg_start}.npz"),
                     times=np.concatenate(self.rec_t) if self.rec_t else empty,
                     indices=np.concatenate(self.rec_i) if self.rec_i else empty)
            self.rec_t, self.rec_i = [], []

    def _record(self, t: int, fired: np.ndarray):
        if len(fired):
            self.rec_t.append(np.full(len(fired), t, dtype=np.int64))
            self.rec_i.append(fired.astype(np.int64))


@implements(proc=SpikeRaster, protocol=LoihiProtocol)
@requires(CPU)
@tag("floating_pt", "fixed_pt")
class PySpikeRasterModel(PyLoihiProcessModel, _Packages):
    s_out: PyOutPort = LavaPyType(PyOutPort.VEC_DENSE, float)

    def __init__(self, proc_params):
        super().__init__(proc_params)
        self._packages(proc_params)
        self.n = proc_params["n"]
        self.steps = self.idx = np.zeros(0, dtype=np.int64)
        self.last = np.zeros(self.n)

    def run_spk(self):
        t = self.time_step - 1
        lag = self.proc_params["lag"]
        if lag:
            self.s_out.send(self.last)  # the spikes of step t - 1
        self._package(t)
        lo, hi = np.searchsorted(self.steps, [t, t + 1])
        fired = self.idx[lo:hi]
        self.last = np.zeros(self.n)
        self.last[fired] = 1.0
        if not lag:
            self.s_out.send(self.last)
        self._record(t, fired)
        self._flush(t)


@implements(proc=SpikeWriter, protocol=LoihiProtocol)
@requires(CPU)
@tag("floating_pt", "fixed_pt")
class PySpikeWriterModel(PyLoihiProcessModel, _Packages):
    s_in: PyInPort = LavaPyType(PyInPort.VEC_DENSE, int)

    def __init__(self, proc_params):
        super().__init__(proc_params)
        self._packages(proc_params)

    def run_spk(self):
        t = self.time_step - 1
        self._package(t)
        self._record(t, np.flatnonzero(self.s_in.recv()))
        self._flush(t)


_PORTS = {f"in{k}": LavaPyType(PyInPort.VEC_DENSE, float) for k in range(MAX_INPUTS)}


class _PopulationModelBase(PyLoihiProcessModel, _Packages):
    s_out: PyOutPort = LavaPyType(PyOutPort.VEC_DENSE, float)

    def __init__(self, proc_params):
        super().__init__(proc_params)
        sem = _semantics()
        self.route_input, self.add_input = sem.route_input, sem.add_input
        p = proc_params
        self.n, self.n_in, self.routes = p["n"], len(p["inputs"]), p["routes"]
        self._packages(p)
        self.neurons = sem.Neurons(p["n"], p["constants"], p["kind"], p["receptors"], p.get("initial"))
        self.L = max([r["delay"] for r in self.routes], default=1) + 1
        empty = np.zeros(0, dtype=np.int64)
        self.history = [[empty] * self.L for _ in range(self.n_in)]
        self.last = np.zeros(self.n)

    def run_spk(self):
        t = self.time_step - 1
        self.s_out.send(self.last)  # the spikes of step t - 1
        self._package(t)
        for k in range(self.n_in):
            got = getattr(self, f"in{k}").recv()  # the pre population's spikes of step t - 1
            self.history[k][(t - 1) % self.L] = np.flatnonzero(got)
        inputs = {}
        for r in self.routes:  # the reference's route order
            if t - r["delay"] < 0:
                continue
            fired = self.history[r["port"]][(t - r["delay"]) % self.L]
            if len(fired) == 0:
                continue
            self.add_input(inputs, r["receptor"],
                           self.route_input(r["indptr"], r["targets"], r["weights"], fired, self.n))
        if self.bias is not None:
            self.neurons.bias = self.bias[t - self.pkg_start]
        fired = self.neurons.update(inputs)
        self.last = np.zeros(self.n)
        self.last[fired] = 1.0
        self._record(t, fired)
        self._flush(t)


PyPopulationModel = type("PyPopulationModel", (_PopulationModelBase,), {
    **_PORTS, "__annotations__": {k: PyInPort for k in _PORTS}, "__module__": __name__})
PyPopulationModel = tag("floating_pt")(requires(CPU)(implements(proc=Population, protocol=LoihiProtocol)(
    PyPopulationModel)))
