"""Every size limit refuses just over itself and accepts at itself (snn_graph/limits.py): neurons per
population, per YAML shape and per network, synapses per projection, events per file header."""

import numpy as np
import pytest

from events.files import read_events, write_events
from snn_graph import LIF, AllToAll, Graph, GraphError, Population, Projection, SpikeSource, loads, make_events


@pytest.fixture
def limit(monkeypatch):
    def set_to(kind: str, n: int):
        monkeypatch.setenv(f"SNN_COMPILE_MAX_{kind.upper()}", str(n))
    return set_to


def test_a_population_of_the_neuron_limit_is_taken_and_one_more_is_refused(limit):
    limit("neurons", 100)
    assert Population("a", (10, 10), LIF()).size == 100
    with pytest.raises(GraphError, match="101 neurons, more than the limit of 100"):
        Population("a", (101,), LIF())


def test_a_yaml_shape_of_the_neuron_limit_is_taken_and_one_more_is_refused(limit):
    limit("neurons", 100)
    text = "populations:\n  s: {shape: [%s], model: SpikeSource}\n  a: {shape: [1], model: LIF}\n" \
           "projections:\n  - {pre: s, post: a, connector: {type: AllToAll}}\n"
    assert loads(text % "9, 11", "net.yaml").populations["s"].size == 99  # with a: 100 in all
    with pytest.raises(GraphError, match="shape \\[101\\] is 101 neurons, more than the limit of 100") as e:
        loads(text % "101", "net.yaml")
    assert "net.yaml" in str(e.value) and "--max-neurons" in str(e.value)


def test_a_network_of_the_neuron_limit_is_taken_and_one_more_is_refused(limit):
    """Each population within the limit, the network at it or one over."""
    limit("neurons", 100)

    def network(n_post):
        pops = {"s": Population("s", (50,), SpikeSource()), "a": Population("a", (n_post,), LIF())}
        return Graph(pops, [Projection("s", "a", AllToAll(), "excitatory", 1.0, 1.0)], 1.0, "net")

    assert network(50).n_neurons == 100
    with pytest.raises(GraphError, match="the network has 101 neurons, more than the limit of 100"):
        network(51)


def test_a_projection_of_the_synapse_limit_is_taken_and_one_more_is_refused(limit):
    limit("synapses", 100)

    def network(n_post):
        pops = {"s": Population("s", (10,), SpikeSource()), "a": Population("a", (n_post,), LIF())}
        return Graph(pops, [Projection("s", "a", AllToAll(), "excitatory", 1.0, 1.0)], 1.0, "net")

    assert network(10).projections[0].connector.max_synapses((10,), (10,)) == 100
    with pytest.raises(GraphError, match="makes up to 110 synapses, more than the limit of 100"):
        network(11)


@pytest.mark.parametrize("suffix", [".npy", ".npz", ".h5"])
def test_an_event_file_of_the_event_limit_is_read_and_one_more_is_refused(limit, tmp_path, suffix):
    rng = np.random.default_rng(1)

    def file_of(n):
        ev = make_events(rng.integers(0, 128, n), rng.integers(0, 128, n), np.arange(n) * 10, rng.integers(0, 2, n))
        path = tmp_path / f"ev{n}{suffix}"
        write_events(path, ev)
        return path, ev

    limit("events", 100)
    path, ev = file_of(100)
    got = read_events(path)
    assert len(got) == 100 and np.array_equal(got["t"], ev["t"])
    path, _ = file_of(101)
    with pytest.raises(GraphError, match="101 events, more than the limit of 100|more than an event file within") as e:
        read_events(path)
    assert e.value.fix == "if this size is meant, raise the limit: --max-events N or SNN_COMPILE_MAX_EVENTS=N"


def test_a_limit_can_be_set_to_one_and_not_below(monkeypatch):
    """The command line's --max-neurons N (limits.set_limit): 1 is the smallest limit (a one-neuron
    population is then taken, two refused), 0 and below are refused with what was given."""
    from snn_graph import limits

    monkeypatch.setenv("SNN_COMPILE_MAX_NEURONS", "1000")  # so that the test's end restores what was there
    limits.set_limit("neurons", 1)
    assert Population("a", (1,), LIF()).size == 1
    with pytest.raises(GraphError):
        Population("b", (2,), LIF())
    for bad in (0, -3):
        with pytest.raises(ValueError, match=f"a neurons limit must be >= 1, got {bad}"):
            limits.set_limit("neurons", bad)


@pytest.mark.parametrize("text", ["abc", "0", "-5", ""])
def test_a_limit_variable_that_is_no_positive_number_leaves_the_default(monkeypatch, text):
    """``SNN_COMPILE_MAX_EVENTS=abc`` (or 0, or a negative number, or empty) is no limit a user meant:
    the default, 300,000,000 events, holds; a positive number, even one written as a float, is taken."""
    from snn_graph import limits

    monkeypatch.setenv("SNN_COMPILE_MAX_EVENTS", text)
    assert limits.limit("events") == 300_000_000
    monkeypatch.setenv("SNN_COMPILE_MAX_EVENTS", "2.5e3")
    assert limits.limit("events") == 2500
