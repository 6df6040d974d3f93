"""The lava target: spike-identical to the reference (small graph, the sP network), streaming,
clear errors without its environment, and no Lava process outliving a run, a failure or a timeout."""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

import snn_graph
from backends import compile
from backends.lava import lava_python
from events.synthetic import moving_disc, noise_events
from snn_graph import GraphError

sys.path.insert(0, str(Path(__file__).parent))
from conftest import run_in_packages  # noqa: E402
from test_equivalence_small import small_graph  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
needs_lava = pytest.mark.skipif(lava_python() is None, reason="no .venv-lava (Python 3.10 + lava-nc 0.10.0): "
                                "run make lava-env where a Python 3.10 is installed")


def assert_same(a, b):
    for n in a.spikes:
        assert np.array_equal(a.spikes[n][0], b.spikes[n][0]), n
        assert np.array_equal(a.spikes[n][1], b.spikes[n][1]), n


def group_alive(pgid) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@needs_lava
def test_small_every_connector_graph_is_spike_identical():
    g = small_graph()
    ev = noise_events(150.0, 400.0, size=8, seed=2)
    ref = compile(g, "reference").run(ev, 400.0)
    p = compile(g, "lava")
    assert_same(ref, p.run(ev, 400.0))
    assert not group_alive(p.last_pgid)


@pytest.fixture(scope="module")
def pinball():
    return snn_graph.load(ROOT / "pinball_model" / "pinball.yaml")


@needs_lava
def test_the_sp_network_is_spike_identical_in_every_direction(pinball):
    """The ball crossing in each of the eight directions, one after another (500 ms each), in one Lava run
    (its start-up, 2.6 s, paid once): each direction's detector fires, and every window is the reference's."""
    angles = [0, 45, 90, 135, 180, 225, 270, 315]
    parts = []
    for k, angle in enumerate(angles):
        ev, _ = moving_disc(angle, 500)
        ev = ev[ev["t"] < 500_000].copy()
        ev["t"] += k * 500_000
        parts.append(ev)
    ev = np.concatenate(parts)
    duration = 500.0 * len(angles)
    ref = compile(pinball, "reference").run(ev, duration)
    got = compile(pinball, "lava").run(ev, duration)
    for k, angle in enumerate(angles):
        want, mine = ref.window(500 * k, 500 * (k + 1)), got.window(500 * k, 500 * (k + 1))
        assert want.counts()[f"ds_{angle}"] > 0, angle
        for n in want.spikes:
            assert np.array_equal(want.spikes[n][0], mine.spikes[n][0]), (angle, n)
            assert np.array_equal(want.spikes[n][1], mine.spikes[n][1]), (angle, n)
    assert_same(ref, got)


@needs_lava
def test_the_sp_network_is_spike_identical_on_a_second_of_noise(pinball):
    ev = noise_events(20.0, 1000.0, seed=4)
    ref = compile(pinball, "reference").run(ev, 1000.0)
    assert_same(ref, compile(pinball, "lava").run(ev, 1000.0))


@needs_lava
def test_step_streams_packages_with_lava_paused_between_them():
    g = small_graph()
    ev = noise_events(150.0, 200.0, size=8, seed=7)
    ref = compile(g, "reference").run(ev, 200.0)
    p = compile(g, "lava")
    try:
        assert_same(ref, run_in_packages(p, ev, 200, seed=3))
    finally:
        p.close()
    assert not group_alive(p.last_pgid)


@needs_lava
def test_a_timeout_ends_the_whole_process_group(pinball):
    p = compile(pinball, "lava", timeout_s=3.0)
    with pytest.raises(GraphError, match="within 3 s; its process group was ended"):
        p.run(noise_events(20.0, 20_000.0, seed=1), 20_000.0)
    assert p.last_pgid is not None and not group_alive(p.last_pgid)


@needs_lava
def test_a_failed_run_says_why_and_leaves_no_process(monkeypatch):
    p = compile(small_graph(), "lava")
    broken = dict(p.arrays)
    broken.pop(next(k for k in broken if k.endswith(".weights")))  # the runner cannot build the network
    p.arrays = broken
    with pytest.raises(GraphError, match="the Lava run failed"):
        p.run(noise_events(150.0, 50.0, size=8, seed=2), 50.0)
    assert not group_alive(p.last_pgid)


def test_without_the_lava_environment_the_error_says_how_to_get_it(monkeypatch, capsys):
    monkeypatch.setenv("SNN_COMPILE_LAVA_PYTHON", "/nonexistent/python3.10")
    with pytest.raises(GraphError, match="make lava-env"):
        compile(small_graph(), "lava")
    from snn_compile.cli import main

    code = main([str(ROOT / "pinball_model" / "pinball.yaml"), "--target", "lava", "--duration", "10"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and ".venv-lava" in err.splitlines()[0]


@needs_lava
def test_loihi_report_measures_what_changes_and_quantisation_cost():
    from backends.lava.loihi import format_report, loihi_report
    from snn_graph import (LIF, TDE, Conv2d, Graph, LateralInhibition, Neighbour, Population, Projection,
                           SpikeSource)

    lif = dict(cm=0.25, tau_m=10.0, v_rest=-60.0, v_thresh=-50.0, tau_syn_E=5.0, tau_syn_I=5.0)
    pops = {"input": Population("input", (16, 16), SpikeSource()),
            "exact": Population("exact", (8, 8), LIF(**lif, v_reset=-60.0, tau_refrac=0.0)),
            "board": Population("board", (8, 8), LIF(**lif, v_reset=-70.0, tau_refrac=2.0)),
            "tde": Population("tde", (8, 7), TDE(**lif, v_reset=-60.0, tau_refrac=0.0, tau_syn_E2=5.0,
                                                 scaling_factor=50.0))}
    k = ((0.2, 0.5, 0.2), (0.5, 1.0, 0.5), (0.2, 0.5, 0.2))
    projs = [Projection("input", "exact", Conv2d(k, (2, 2), (1, 1, 1, 1)), "excitatory", 1.0, 1.0),
             Projection("input", "board", Conv2d(k, (2, 2), (1, 1, 1, 1)), "excitatory", 1.0, 1.0),
             Projection("exact", "exact", LateralInhibition(), "inhibitory", 0.05, 1.0, recurrent=True),
             Projection("exact", "tde", Neighbour(0, 0), "facilitation", 0.3, 2.0),
             Projection("exact", "tde", Neighbour(1, 0), "trigger", 0.3, 1.0)]
    g = Graph(pops, projs, 1.0, "loihi")
    rep = loihi_report(g, noise_events(100.0, 300.0, size=16, seed=3), 300.0)
    rows = {r["population"]: r for r in rep["rows"]}
    assert rows["tde"]["process"].startswith("none")
    assert rows["exact"]["changes"] == [] and rows["exact"]["change_cost"] == pytest.approx((1.0, 1.0))
    assert rows["exact"]["spikes"] > 50
    assert rows["exact"]["quantisation_cost"][1] > 0.95  # 8-bit weights, 12-bit decays: close, not equal
    assert any("v_reset" in c for c in rows["board"]["changes"])
    assert any("tau_refrac" in c for c in rows["board"]["changes"])
    text = format_report(rep)
    assert "the sEMD latch has no Lava process" in text and "8-bit" in text
