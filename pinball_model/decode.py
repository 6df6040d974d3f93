"""Reading the ball's direction out of the sP network's spikes."""

from __future__ import annotations

import numpy as np

from snn_graph import Recording
from snn_graph.connectors import wrap_deg

from .builder import DIRECTIONS, ds_name

N_READOUT = 36


def ds_counts(rec: Recording) -> dict[int, int]:
    """Spike count of each DS population, keyed by preferred direction (deg)."""
    return {a: int(len(rec.times(ds_name(a)))) for a in DIRECTIONS}


def winning_direction(rec: Recording) -> int | None:
    """Preferred direction of the most active DS population (None if all silent)."""
    counts = ds_counts(rec)
    best = max(counts, key=counts.get)
    return best if counts[best] > 0 else None


def readout_counts(rec: Recording) -> np.ndarray:
    return rec.per_neuron("angle_readout", N_READOUT)


def readout_peaks(rec: Recording) -> list[float]:
    """Preferred angles (deg) of the most active readout neuron(s); ties all listed."""
    c = readout_counts(rec)
    if c.max() == 0:
        return []
    return [10.0 * j for j in np.flatnonzero(c == c.max())]


def readout_angle(rec: Recording) -> float | None:
    """Population-vector estimate of the direction from the readout (deg, 0..360)."""
    c = readout_counts(rec).astype(np.float64)
    if c.sum() == 0:
        return None
    phi = np.deg2rad(np.arange(N_READOUT) * 360.0 / N_READOUT)
    return float(np.rad2deg(np.arctan2((c * np.sin(phi)).sum(), (c * np.cos(phi)).sum())) % 360.0)


def angle_error(a: float, b: float) -> float:
    """Unsigned angular distance in degrees."""
    return float(abs(wrap_deg(a - b)))
