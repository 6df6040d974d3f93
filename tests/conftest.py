import numpy as np
import pytest

from snn_graph import LIF, TDE, Graph, OneToOne, Population, Projection, SpikeSource, make_events


def events_at(steps_and_pixels, width=1):
    """Events at the start of the given (step, x) pairs, dt = 1 ms."""
    steps = np.array([s for s, _ in steps_and_pixels], dtype=np.int64)
    xs = np.array([x for _, x in steps_and_pixels], dtype=np.int64)
    return make_events(xs, np.zeros_like(xs), steps * 1000, np.ones_like(xs))


@pytest.fixture
def sources_to_tde():
    """Two one-neuron sources: 'fac' -> facilitation, 'trig' -> trigger of one TDE."""

    def make(weight=0.2, tau_trig=20.0, fac_delay=1.0, trig_delay=1.0):
        tde = TDE(cm=0.25, tau_m=10.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-85.0, v_thresh=-50.0,
                  tau_syn_E=20.0, tau_syn_E2=tau_trig, tau_syn_I=20.0, scaling_factor=100.0)
        pops = {"fac": Population("fac", (1,), SpikeSource()), "trig": Population("trig", (1,), SpikeSource()),
                "tde": Population("tde", (1,), tde)}
        projs = [Projection("fac", "tde", OneToOne(), "facilitation", weight, fac_delay),
                 Projection("trig", "tde", OneToOne(), "trigger", weight, trig_delay)]
        return Graph(pops, projs)

    return make
