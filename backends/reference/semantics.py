"""The step rules of DESIGN.md in numpy float64, with nothing else of the project.

This module imports numpy only, so that a process in another interpreter (the Lava
runner, in its own Python 3.10 / numpy 1.26 environment) executes the very same
operations as the reference, in the same order: the same sums, the same products,
no ``exp`` (the constants come in computed). The reference simulator uses it; so
does ``backends/lava/models``.
"""

from __future__ import annotations

import numpy as np

#: One unit of sPyNNaker's S16.15 ``accum`` (= ``snn_graph.models.FLUSH_THRESHOLD``).
FLUSH_THRESHOLD = 2.0**-15
#: The board's 0.001k (= ``snn_graph.models.LATCH_THRESHOLD``).
LATCH_THRESHOLD = 33 * 2.0**-15


def route_input(indptr: np.ndarray, targets: np.ndarray, weights: np.ndarray, spiking: np.ndarray,
                n_post: int) -> np.ndarray:
    """Summed weight per post neuron from the spiking pre neurons of one route (CSR by pre
    neuron): rows in spike order, synapses in expansion order within a row."""
    starts = indptr[spiking]
    lengths = indptr[spiking + 1] - starts
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(n_post)
    # Positions of all synapses of the spiking rows, rows in spike order.
    offsets = np.repeat(starts - np.cumsum(lengths) + lengths, lengths) + np.arange(total)
    return np.bincount(targets[offsets], weights=weights[offsets], minlength=n_post)


def add_input(acc: dict, receptor: str, w: np.ndarray) -> None:
    """Routes onto one receptor are summed in route order."""
    acc[receptor] = acc[receptor] + w if receptor in acc else w


class Neurons:
    """State of one LIF, DeltaLIF or TDE population. ``c`` has the fields of
    ``snn_graph.models.Constants`` (``init`` and ``decay`` dicts by receptor)."""

    def __init__(self, name: str, n: int, c, tde: bool, receptors: tuple):
        self.name = name
        self.n = n
        self.c = c
        self.tde = tde
        self.receptors = tuple(receptors)
        self.reset()

    def reset(self):
        n = self.n
        self.v = np.full(n, self.c.v_init)
        self.refract = np.zeros(n, dtype=np.int64)
        self.I = {r: np.zeros(n) for r in self.receptors}
        self.m = np.zeros(n)
        self.trig_old = np.zeros(n)

    def update(self, inputs: dict) -> np.ndarray:
        c = self.c
        # 1. this step's arriving weights
        for r, w in inputs.items():
            self.I[r] += w * c.init[r]
        # 2. drive (the sEMD latch for TDE), membrane, threshold
        if self.tde:
            trig = self.I["trigger"]
            arm = (trig >= LATCH_THRESHOLD) & (self.m == 0.0) & (self.trig_old == 0.0)
            self.m = np.where(arm, self.I["facilitation"], self.m)
            self.m = np.where(trig < LATCH_THRESHOLD, 0.0, self.m)
            self.trig_old = trig.copy()
            drive = trig * self.m * c.scaling_factor
        else:
            drive = self.I["excitatory"]
        current = drive - self.I["inhibitory"] + c.i_offset
        alpha = current * c.R + c.v_rest
        active = self.refract <= 0
        self.v = np.where(active, alpha - c.exp_tc * (alpha - self.v), self.v)
        self.refract = np.where(active, self.refract, self.refract - 1)
        spiked = self.v >= c.v_thresh
        self.v[spiked] = c.v_reset
        self.refract[spiked] = c.T_refract
        # 3. decay, then flush to zero below one S16.15 unit
        for r in self.receptors:
            I = self.I[r] * c.decay[r]
            I[np.abs(I) < FLUSH_THRESHOLD] = 0.0
            self.I[r] = I
        return np.flatnonzero(spiked)
