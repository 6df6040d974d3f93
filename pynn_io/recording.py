"""PyNN's Recorder over what the compiled program returned: spikes at ``step * dt`` ms, and ``v`` sampled at
t = 0 and after every step (``sampling_interval`` a whole number of steps). PyNN's own Recorder makes the
neo ``Block`` (units, annotations, segments per ``reset()``) from these."""

from __future__ import annotations

import numpy as np
from pyNN import recording

from . import simulator
from .errors import PyNNError, Refused

#: what the targets record: spikes of every population, the membrane of those asked for
RECORDABLE = ("spikes", "v")


class Recorder(recording.Recorder):
    _simulator = simulator

    def _record(self, variable, new_ids, sampling_interval=None):
        state = simulator.state
        if variable.name not in RECORDABLE:
            raise Refused(f"recording {variable.name!r} of {self.population.label!r}: the targets record spikes "
                          "and v only", fix="record 'spikes' or 'v'")
        if sampling_interval is not None:
            k = sampling_interval / state.dt
            if sampling_interval <= 0 or abs(k - round(k)) > 1e-9:
                raise PyNNError(f"sampling_interval {sampling_interval:g} ms is not a whole number of steps of "
                                f"dt = {state.dt:g} ms", fix=f"use a multiple of {state.dt:g}")
            self.sampling_interval = sampling_interval
        if variable.name == "v" and new_ids:
            state.declare(f"recording v of {self.population.label!r}")  # the program records v of chosen populations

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
        start = state.v_start.get(name)
        if start is None:
            start = self.population._initial["v"]
        parts = [start[None, :]] + state.v.get(name, [])
        trace = np.concatenate(parts)[:, cols]
        if clear:
            state.v_start[name] = parts[-1][-1]
            state.v[name] = []
        every = int(round(self.sampling_interval / state.dt))
        return trace[::every], None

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

    def _reset(self):
        pass
