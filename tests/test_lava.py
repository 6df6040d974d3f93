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
@pytest.mark.parametrize("angle", [0, 45, 90, 135, 180, 225, 270, 315])
def test_the_sp_network_is_spike_identical_in_every_direction(pinball, angle):
    ev, _ = moving_disc(angle, 500)
    ev = ev[ev["t"] < 500_000]
    ref = compile(pinball, "reference").run(ev, 500.0)
    assert ref.counts()[f"ds_{angle}"] > 0
    assert_same(ref, compile(pinball, "lava").run(ev, 500.0))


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
