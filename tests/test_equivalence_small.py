"""Every backend on a small graph that uses every connector, per-synapse delays, a
recurrent loop across two models (LIF <-> TDE) and a bias-driven population."""

import pytest

from backends.conformance import every_connector as small_graph  # the conformance suite's graph
from backends.reference import ReferenceProgram
from events.synthetic import noise_events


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
