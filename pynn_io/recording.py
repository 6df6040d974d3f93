"""PyNN's Recorder over what the compiled program returned: spikes at ``step * dt`` ms, and ``v`` and the
conductances ``gsyn_exc`` / ``gsyn_inh`` (IF_cond_exp's, µS: the receptors' state) sampled at t = 0 and after
every step (``sampling_interval`` a whole number of steps). PyNN's own Recorder makes the neo ``Block``
(units, annotations, segments per ``reset()``) from these."""

from __future__ import annotations

import numpy as np
from pyNN import recording

from . import simulator
from .errors import PyNNError, Refused

#: what the targets record: spikes of every population, the membrane and the synapses of those asked for
#: (PyNN's own check first: a cell type records what its ``recordable`` names)
RECORDABLE = ("spikes", "v", "gsyn_exc", "gsyn_inh")
#: the signals read from the synaptic traces: gsyn_exc the excitatory receptor's, gsyn_inh the inhibitory one's
SYN_ROW = {"gsyn_exc": 0, "gsyn_inh": 1}


class Recorder(recording.Recorder):
    _simulator = simulator

    def _record(self, variable, new_ids, sampling_interval=None):
        state = simulator.state
        if variable.name not in RECORDABLE:
            raise Refused(f"recording {variable.name!r} of {self.population.label!r}: the targets record spikes, "
                          "v and the conductances", fix="record 'spikes', 'v', 'gsyn_exc' or 'gsyn_inh'")
        if sampling_interval is not None:
            k = sampling_interval / state.dt
            if sampling_interval <= 0 or abs(k - round(k)) > 1e-9:
                raise PyNNError(f"sampling_interval {sampling_interval:g} ms is not a whole number of steps of "
                                f"dt = {state.dt:g} ms", fix=f"use a multiple of {state.dt:g}")
            self.sampling_interval = sampling_interval
        if variable.name != "spikes" and new_ids:  # the program records v and synapses of chosen populations
            state.declare(f"recording {variable.name} of {self.population.label!r}")

    def _name(self) -> str:
        return self.population._ir_name

    def _indices(self, ids) -> np.ndarray:
        return np.asarray(self.population.id_to_index(np.asarray(list(ids), dtype=int)), dtype=np.int64).reshape(-1)

    def _get_spiketimes(self, ids, clear=False):
        state = simulator.state
        parts = state.spikes.get(self._name(), [])
        steps = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, np.int64)
        idx = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0, np.int64)
        keep = np.isin(idx, self._indices(ids))
        if clear:
            state.spikes[self._name()] = []
        return self.population.all_cells[idx[keep]].astype(int), steps[keep] * state.dt

    def _get_all_signals(self, variable, ids, clear=False):
        state = simulator.state
        name = self._name()
        cols = self._indices(ids)
        signal = getattr(variable, "name", variable)
        if signal == "v":
            traces, starts, first = state.v, state.v_start, self.population._initial["v"]
        else:  # the synapses start at rest
            traces, starts, first = state.syn, state.syn_start, np.zeros((2, self.population.size))
        start = starts.get(name)
        if start is None:
            start = first
        parts = [start[None]] + traces.get(name, [])
        trace = np.concatenate(parts)
        if clear:
            starts[name] = parts[-1][-1]
            traces[name] = []
        if signal != "v":
            trace = trace[:, SYN_ROW[signal]]
        every = int(round(self.sampling_interval / state.dt))
        return trace[::every][:, cols], None

    def _local_count(self, variable, filter_ids=None):
        ids = sorted(self.filter_recorded(variable, filter_ids))
        cells, _ = self._get_spiketimes(ids)
        counts = {int(i): 0 for i in ids}
        for cell, n in zip(*np.unique(cells, return_counts=True)):
            counts[int(cell)] = int(n)
        return counts

    def _clear_simulator(self):
        simulator.state.spikes.pop(self._name(), None)
        simulator.state.v.pop(self._name(), None)
        simulator.state.syn.pop(self._name(), None)

    def _reset(self):
        pass
