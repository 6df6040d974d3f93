"""The Norse target as a ``Program``: the graph's :class:`~.network.NorseNetwork`, stepped without gradients.

Source spikes become dense 0/1 tensors a window of steps at a time; each step is one
``NorseNetwork.step``; the state stays between ``step()`` calls, as on every target.
"""

from __future__ import annotations

import numpy as np
import torch

from snn_graph.errors import GraphError
from snn_graph.graph import Graph
from snn_graph.program import Program, Recording, check_record_v

from .network import NorseNetwork

#: steps per window: the dense inputs and the recorded spikes of one window are held at once
WINDOW = 256


class NorseProgram(Program):
    """A graph run on Norse modules. float64 is the reference's arithmetic (spike-identical); float32 and
    CUDA are close. ``batch`` independent streams run side by side."""

    target = "norse"

    def __init__(self, graph: Graph, dtype: str = "float64", device: str = "cpu", batch: int = 1,
                 progress: bool | None = None, record_v=()):
        super().__init__(graph)
        if not (isinstance(batch, int) and batch >= 1):
            raise GraphError(f"batch must be a positive integer, got {batch!r}", fix="use batch=1 or more")
        self.module = NorseNetwork(graph, dtype, device, surrogate="heaviside")
        self.dtype, self.device = self.module.dtype, self.module.device
        self.batch, self.progress = batch, progress
        self.record_v = check_record_v(graph, record_v)
        self.reset()

    def reset(self):
        self.t = 0
        self.state = self.module.initial_state(self.batch)

    def _advance(self, spikes, n_steps):
        from tqdm import tqdm

        m = self.module
        quiet = self.progress is False or (self.progress is None and n_steps < 2000)
        bar = tqdm(total=n_steps, desc="norse", unit="step", leave=False, disable=True if quiet else None)
        parts = [[] for _ in range(self.batch)]
        with torch.no_grad():
            for start in range(self.t, self.t + n_steps, WINDOW):
                T = min(WINDOW, self.t + n_steps - start)
                x = {name: self._dense(spikes, name, start, T) for name in m.sources}
                fired = {n: [] for n in m.cells}  # the sources' spikes are the input's own lists
                v = {n: [] for n in self.record_v}
                weights = m.route_weights()
                for k in range(T):
                    z, self.state = m.step({n: x[n][k] for n in m.sources}, self.state, weights)
                    for n, s in fired.items():
                        s.append(z[n] > 0)
                    for n in self.record_v:
                        v[n].append(self.state.cells[n].v)
                fired = {n: torch.stack(s, dim=1).cpu() for n, s in fired.items()}  # (B, T, n)
                v = {n: torch.stack(s, dim=1).cpu().numpy().astype(np.float64) for n, s in v.items()}
                for b in range(self.batch):
                    rec = {}
                    for n in self.graph.populations:
                        if n not in fired:
                            rec[n] = _between(spikes[b][n], start, T)
                            continue
                        nz = torch.nonzero(fired[n][b]).numpy()  # row-major: by step, then neuron
                        rec[n] = (nz[:, 0].astype(np.int64) + start, nz[:, 1].astype(np.int64))
                    parts[b].append(Recording(self.dt, start, T, rec, {n: a[b] for n, a in v.items()}))
                bar.update(T)
        bar.close()
        if not parts[0]:
            return [Recording.empty(self.dt, self.t, self.graph.populations) for _ in range(self.batch)]
        return [Recording.concatenate(p) for p in parts]


    def _dense(self, spikes, name, start, T):
        """Source ``name``'s spikes of steps start .. start + T - 1 as a (T, B, n) 0/1 tensor."""
        m = self.module
        x = torch.zeros(T, self.batch, self.graph.populations[name].size, dtype=m.dtype)
        for b, sp in enumerate(spikes):
            steps, idx = sp[name]
            lo, hi = np.searchsorted(steps, [start, start + T])
            x[torch.as_tensor(steps[lo:hi] - start), b, torch.as_tensor(idx[lo:hi])] = 1.0
        return x.to(m.device)


def _between(spikes, start: int, T: int):
    """(steps, neurons) of steps start .. start + T - 1 from a source's spike lists (sorted by step, then neuron)."""
    steps, idx = spikes
    lo, hi = np.searchsorted(steps, [start, start + T])
    return steps[lo:hi], idx[lo:hi]


def compile_norse(graph: Graph, **options) -> NorseProgram:
    return NorseProgram(graph, **options)
