"""Every backend on a small graph that uses every connector, per-synapse delays, a
recurrent loop across two models (LIF <-> TDE) and a bias-driven population."""

import numpy as np
import pytest

from backends.reference import ReferenceProgram
from events.synthetic import noise_events
from snn_graph import (LIF, TDE, AllToAll, Conv2d, FromList, GaussianAngular, Graph, LateralInhibition, Neighbour,
                       OneToOne, Population, PopulationToOne, Projection, SpikeSource, SumPool2d)

BASE = dict(cm=0.25, tau_m=10.0, tau_refrac=2.0, v_rest=-60.0, v_reset=-70.0, v_thresh=-50.0)


def small_graph():
    rng = np.random.default_rng(5)
    pops = {
        "input": Population("input", (8, 8), SpikeSource(polarity="both")),
        "conv": Population("conv", (4, 4), LIF(**BASE, tau_syn_E=5.0, tau_syn_I=10.0)),
        "pool": Population("pool", (2, 2), LIF(**BASE, tau_syn_E=8.0, tau_syn_I=10.0)),
        "mix": Population("mix", (4, 4), LIF(**BASE, tau_syn_E=4.0, tau_syn_I=6.0)),
        "tde": Population("tde", (4, 3), TDE(**BASE, tau_syn_E=15.0, tau_syn_E2=5.0, tau_syn_I=10.0,
                                             scaling_factor=50.0)),
        "wta": Population("wta", (4,), LIF(**{**BASE, "v_reset": -60.0}, tau_syn_E=20.0, tau_syn_I=20.0)),
        "readout": Population("readout", (12,), LIF(**BASE, tau_syn_E=20.0, tau_syn_I=20.0)),
        "bias": Population("bias", (3,), LIF(**BASE, i_offset=0.3)),
    }
    kernel = tuple(tuple(r) for r in rng.random((3, 3)).round(3))
    from_list = tuple((int(i), int(j), float(w), float(d)) for i, j, w, d in
                      zip(rng.integers(0, 64, 60), rng.integers(0, 16, 60), rng.random(60).round(3), rng.integers(1, 5, 60)))
    projs = [
        Projection("input", "conv", Conv2d(kernel, (2, 2), (1, 0, 1, 0)), "excitatory", 1.2, 1.0),
        Projection("conv", "pool", SumPool2d((2, 2)), "excitatory", 0.5, 2.0),
        Projection("input", "mix", FromList(from_list), "excitatory", 0.8, 1.0),
        Projection("conv", "mix", AllToAll(), "excitatory", 0.05, 3.0),
        Projection("mix", "tde", Neighbour(0, 0), "facilitation", 0.3, 2.0),
        Projection("mix", "tde", Neighbour(1, 0), "trigger", 0.3, 1.0),
        Projection("tde", "mix", AllToAll(), "inhibitory", 0.02, 1.0, recurrent=True),  # a LIF <-> TDE loop
        Projection("mix", "mix", LateralInhibition(), "inhibitory", 0.05, 1.0, recurrent=True),
        Projection("tde", "wta", PopulationToOne(1), "excitatory", 0.2, 1.0),
        Projection("pool", "wta", OneToOne(), "excitatory", 0.6, 1.0),
        Projection("wta", "wta", LateralInhibition(), "inhibitory", 0.4, 1.0, recurrent=True),
        Projection("wta", "readout", GaussianAngular(40.0, 90.0, 4), "excitatory", 6.0, 1.0),
        Projection("bias", "readout", AllToAll(), "excitatory", 0.1, 4.0),
    ]
    return Graph(pops, projs, 1.0, "small")


@pytest.fixture(scope="module")
def case():
    g = small_graph()
    ev = noise_events(150.0, 400.0, size=8, seed=2)
    ref = ReferenceProgram(g).run(ev, 400.0)
    counts = ref.counts()
    assert all(counts[p] > 0 for p in counts), counts  # every population active: a real comparison
    return g, ev, ref


@pytest.mark.parametrize("options", [dict(kernel="cpu"), dict(kernel="torch"),
                                     dict(kernel="torch", connectivity="structured"), dict(dtype="float64", batch=2)])
def test_torch_matches_on_every_connector(case, options):
    pytest.importorskip("torch")
    from backends.torch import TorchProgram

    g, ev, ref = case
    prog = TorchProgram(g, **options)
    got = prog.run([ev, ev], 400.0) if options.get("batch") == 2 else [prog.run(ev, 400.0)]
    for rec in got:
        assert rec.same_spikes(ref), {p: (rec.counts()[p], ref.counts()[p]) for p in ref.spikes}


def test_brian2_matches_on_every_connector(case):
    pytest.importorskip("brian2")
    from backends.brian2 import Brian2Program

    g, ev, ref = case
    got = Brian2Program(g).run(ev, 400.0)
    assert got.same_spikes(ref), {p: (got.counts()[p], ref.counts()[p]) for p in ref.spikes}


def test_brian2_standalone_matches_on_every_connector(case):
    pytest.importorskip("brian2")
    from backends.brian2 import Brian2Program

    g, ev, ref = case
    got = Brian2Program(g, device="cpp_standalone").run(ev, 400.0)
    assert got.same_spikes(ref), {p: (got.counts()[p], ref.counts()[p]) for p in ref.spikes}


def test_a_graph_built_in_python_round_trips_through_yaml():
    from snn_graph import dumps, loads

    g = small_graph()  # holds numpy scalars in its kernel
    again = loads(dumps(g))
    assert again == g and dumps(again) == dumps(g)
