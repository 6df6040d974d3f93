"""The Norse target: spike for spike the reference's on the pinball network, gradients that are the
derivatives of what it computes (finite differences), surrogate gradients through every model's spike,
weights written back into the graph, and clear refusals. (The conformance graphs, their membranes and
the threshold and float32 cases: tests/test_conformance.py, which runs every exact target.)"""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("norse")

from backends import compile  # noqa: E402
from backends.conformance import BASE, noise  # noqa: E402
from backends.norse import NorseNetwork, to_graph, to_module  # noqa: E402
from backends.norse.models import NeuronCell  # noqa: E402
from events.synthetic import moving_disc  # noqa: E402
from snn_graph import (LIF, TDE, AllToAll, AlphaLIF, CondLIF, DeltaLIF, Graph, Izhikevich, OneToOne,  # noqa: E402
                       Population, PopulationToOne, Projection, Sparse, SpikeSource)
from snn_graph.errors import GraphError  # noqa: E402
from snn_graph.program import source_spikes  # noqa: E402


def _same(a, b):
    return all(np.array_equal(a.spikes[p][0], b.spikes[p][0]) and np.array_equal(a.spikes[p][1], b.spikes[p][1])
               for p in a.spikes)


def test_a_pinball_crossing_spikes_as_the_reference_whole_and_in_two_packages(pinball_graph):
    """The sP network (24,620 neurons) on a disc crossing at 45 degrees, 1000 px/s: every population's spikes
    are the reference's, in one run and in two step() calls that keep the state between them."""
    events, duration = moving_disc(45.0, 1000.0)
    ref = compile(pinball_graph, "reference").run(events, duration)
    assert ref.counts()["ds_45"] > 1000 and ref.counts()["angle_readout"] > 100
    program = compile(pinball_graph, "norse")
    assert isinstance(program.module, NorseNetwork)
    assert all(isinstance(c, NeuronCell) for c in program.module.cells.values())
    assert _same(ref, program.run(events, duration))
    half = 113.0
    program.reset()
    parts = [program.step(events[events["t"] < half * 1000], half),
             program.step(events[events["t"] >= half * 1000], duration - half)]
    for pop, (t, i) in ref.spikes.items():
        assert np.array_equal(np.concatenate([p.spikes[pop][0] for p in parts]), t), pop
        assert np.array_equal(np.concatenate([p.spikes[pop][1] for p in parts]), i), pop


def _every_model() -> Graph:
    """A source into one population of every model (the TDE by both of its receptors), each into a LIF."""
    quick = dict(BASE, tau_refrac=1.0)
    models = {"lif": LIF(**quick, tau_syn_E=4.0), "tde": TDE(**quick, tau_syn_E=10.0, tau_syn_E2=4.0,
                                                             scaling_factor=40.0),
              "cond": CondLIF(**quick, tau_syn_E=3.0), "alpha": AlphaLIF(**quick, tau_syn_E=2.0),
              "izh": Izhikevich(tau_syn_E=3.0), "delta": DeltaLIF(**quick)}
    weight = {"lif": 0.9, "cond": 0.03, "alpha": 1.5, "izh": 5.0, "delta": 4.0}
    pops = {"input": Population("input", (4,), SpikeSource()),
            **{n: Population(n, (3,), m) for n, m in models.items()},
            "out": Population("out", (2,), LIF(**quick, tau_syn_E=5.0))}
    projs = [Projection("input", n, AllToAll(), "excitatory", w, 1.0, name=f"in->{n}") for n, w in weight.items()]
    projs += [Projection("input", "tde", AllToAll(), "facilitation", 0.4, 1.0, name="in->tde:fac"),
              Projection("input", "tde", AllToAll(), "trigger", 0.4, 3.0, name="in->tde:trig")]
    projs += [Projection(n, "out", AllToAll(), "excitatory", 0.1, 1.0, name=f"{n}->out") for n in models]  # below saturation
    return Graph(pops, projs, 1.0, "every_model")


INTO_MODELS = ["in->lif", "in->tde:fac", "in->tde:trig", "in->cond", "in->alpha", "in->izh", "in->delta"]


def _input(graph, duration=120.0, seed=4):
    events = noise(150.0, duration, 4, 1, seed)
    steps, idx = source_spikes(events, graph.populations["input"], graph.dt)
    x = torch.zeros(int(duration), 1, 4, dtype=torch.float64)
    x[steps, 0, idx] = 1.0
    return events, x


def _membranes(module, x, pops):
    """Every step's v of ``pops``, stacked (T, B, n) per population."""
    state, vs = None, {p: [] for p in pops}
    for t in range(len(x)):
        _, state = module.step({"input": x[t]}, state)
        for p in pops:
            vs[p].append(state.cells[p].v)
    return {p: torch.stack(v) for p, v in vs.items()}


def test_gradients_are_the_finite_differences_with_the_surrogate_off():
    """With Norse's heaviside (no surrogate), autograd's gradient of a sum of every model's membrane over 120
    steps with respect to each projection's weights, along a random direction, is the central finite
    difference of the same loss (which no spike flip disturbs at this step size), projection by projection:
    the arithmetic of every model, the TDE's latched product included, differentiates as written."""
    graph = _every_model()
    events, x = _input(graph)
    ref = compile(graph, "reference").run(events, 120.0)
    assert all(ref.counts()[p] > 0 for p in ("lif", "tde", "cond", "alpha", "izh", "delta"))
    pops = ["lif", "tde", "cond", "alpha", "izh", "delta"]
    rng = np.random.default_rng(0)
    coef = {p: torch.tensor(rng.normal(size=(1, 3)), dtype=torch.float64) for p in pops}
    module = to_module(graph, surrogate="heaviside", trainable=INTO_MODELS)

    def loss():
        v = _membranes(module, x, pops)
        return sum((v[p] * coef[p]).sum() for p in pops)

    module.zero_grad()
    loss().backward()
    for name in INTO_MODELS:
        theta = module.weights[name]
        u = torch.tensor(rng.normal(size=theta.shape), dtype=torch.float64)
        analytic = float((theta.grad * u).sum())
        eps = 1e-6 * float(theta.detach().abs().max())
        with torch.no_grad():
            theta += eps * u
            up = float(loss())
            theta -= 2 * eps * u
            down = float(loss())
            theta += eps * u
        numeric = (up - down) / (2 * eps)
        assert abs(analytic) > 1e-3, name  # the loss depends on these weights
        assert analytic == pytest.approx(numeric, rel=1e-5), name


def test_the_surrogate_carries_the_error_through_every_models_spikes():
    """The out population hears the six models only through their spikes: with heaviside no gradient reaches
    the weights into them, with Norse's SuperSpike (its default; its support is the whole line) every one of
    them gets one, through the TDE's facilitation and its trigger alike."""
    graph = _every_model()
    _, x = _input(graph)
    for surrogate, flows in (("heaviside", False), ("super", True)):
        module = to_module(graph, surrogate=surrogate, trainable=INTO_MODELS)
        loss = _membranes(module, x, ["out"])["out"].sum()
        assert loss.requires_grad is flows, surrogate  # heaviside: no path from the weights to out at all
        if not flows:
            continue
        loss.backward()
        for name in INTO_MODELS:
            g = module.weights[name].grad
            assert g is not None and torch.isfinite(g).all(), (surrogate, name)
            assert bool((g != 0).any()), (surrogate, name)


def test_to_graph_of_to_module_is_the_graph(pinball_graph):
    readout = [p.label for p in pinball_graph.projections if p.post == "angle_readout" and p.pre != p.post]
    assert len(readout) == 8
    for trainable in (None, {k: "post" for k in readout}, {readout[0]: "gain", readout[1]: "synapse"}):
        for dtype in ("float64", "float32"):  # float32 parameters hold rounded weights: still untouched
            assert to_graph(to_module(pinball_graph, trainable=trainable, dtype=dtype)) == pinball_graph
    module = to_module(pinball_graph, trainable={k: "post" for k in readout})
    assert sum(p.numel() for p in module.parameters() if p.requires_grad) == 8 * 36


@pytest.mark.parametrize("how", ["gain", "post", "synapse"])
def test_changed_weights_written_back_run_on_the_reference_as_the_module_ran(how, tmp_path):
    """Weights changed in the module and written back by to_graph: the reference, running the written graph
    (and the same graph read back from its YAML), spikes as the module does; the other projections are
    untouched."""
    from snn_graph.yaml_io import dump, load

    graph = _every_model()
    events, x = _input(graph)
    module = to_module(graph, trainable={"in->lif": how, "in->tde:trig": how, "lif->out": how})
    rng = np.random.default_rng(1)
    with torch.no_grad():
        for theta in module.weights.values():
            theta.mul_(torch.tensor(rng.uniform(0.6, 1.6, theta.shape), dtype=torch.float64))
        z, _ = module(x)
    written = to_graph(module)
    changed = [p.label for p, q in zip(written.projections, graph.projections) if p != q]
    assert changed == ["in->lif", "in->tde:trig", "lif->out"]
    if how == "gain":
        assert all(not isinstance(p.connector, Sparse) for p in written.projections)
    for k, p in enumerate(written.projections):  # each trained synapse's weight is the one the module used, to the bit
        if p.label in changed:
            assert np.array_equal(written.expand(p).weight, module.projection_weights(k).detach().numpy()), p.label
    dump(written, tmp_path / "trained.yaml")
    for g in (written, load(tmp_path / "trained.yaml")):
        ref = compile(g, "reference").run(events, 120.0)
        for pop, (t, i) in ref.spikes.items():
            nz = torch.nonzero(z[pop][:, 0]).numpy()
            assert np.array_equal(nz[:, 0], t) and np.array_equal(nz[:, 1], i), (how, pop)
    assert compile(written, "reference").run(events, 120.0).counts() != \
        compile(graph, "reference").run(events, 120.0).counts()


def test_dense_sums_are_the_ordered_sums_up_to_rounding():
    graph = _every_model()
    _, x = _input(graph)
    exact, dense = to_module(graph), to_module(graph, exact=False)
    assert all(r.dense for r in dense.routes) and not any(r.dense for r in exact.routes)
    spikes = torch.tensor(np.random.default_rng(2).integers(0, 2, (5, 4)), dtype=torch.float64)
    for a, b in zip(exact.routes, dense.routes):
        if a.pre_pop == "input":
            w = exact.projection_weights(a.projection)[a.index]
            assert torch.allclose(a(spikes, a.prepare(w)), b(spikes, b.prepare(w)), rtol=1e-12, atol=0)


def test_refusals_say_what_and_how():
    graph = _every_model()
    with pytest.raises(GraphError, match="unknown surrogate 'sigmoid'") as e:
        to_module(graph, surrogate="sigmoid")
    assert "super" in e.value.fix
    with pytest.raises(GraphError, match="no projection 'in->lfi'") as e:
        to_module(graph, trainable=["in->lfi"])
    assert "in->lif" in e.value.fix
    with pytest.raises(GraphError, match="unknown granularity 'row'"):
        to_module(graph, trainable={"in->lif": "row"})
    with pytest.raises(GraphError, match="index 99"):
        to_module(graph, trainable=[99])
    twice = Graph({"a": Population("a", (2,), SpikeSource()), "b": Population("b", (2,), LIF())},
                  [Projection("a", "b", OneToOne(), "excitatory", 1.0), Projection("a", "b", AllToAll(), "inhibitory", 1.0)])
    with pytest.raises(GraphError, match="2 projections are labelled 'a->b'"):
        to_module(twice, trainable=["a->b"])
    assert list(to_module(twice, trainable=[1]).weights) == ["projection_1"]
    module = to_module(graph, trainable=["in->lif"])
    with torch.no_grad():
        module.weights["in->lif"][0] = -0.5
    with pytest.raises(GraphError, match="'in->lif' has 1 negative"):
        to_graph(module)
    assert to_graph(module.clamp_()).projections[0].connector.factor.min() == 0.0
    with pytest.raises(GraphError, match="not the one the module was built from"):
        to_graph(module, twice)
    import dataclasses

    other = dataclasses.replace(graph, projections=[dataclasses.replace(graph.projections[0], connector=PopulationToOne(0))]
                                + graph.projections[1:])  # the same labels and sizes, other synapses
    with pytest.raises(GraphError, match="not the one the module was built from"):
        to_graph(module, other)
    with pytest.raises(GraphError, match="a mapping"):
        to_module(graph, trainable="in->lif")
    x = torch.zeros(2, 4, dtype=torch.float64)
    with pytest.raises(GraphError, match="'inptu', which is not a source") as e:
        module.step({"inptu": x})
    assert "input" in e.value.fix
    _, state = module.step({"input": x})
    with pytest.raises(GraphError, match=r"has shape \(3, 4\), the network steps \(2, 4\)"):
        module.step({"input": torch.zeros(3, 4, dtype=torch.float64)}, state)
    with pytest.raises(GraphError, match="stays on the device and dtype"):
        module.to(torch.float32)
    with pytest.raises(GraphError, match="target 'norse' has no option 'record_syn'"):
        compile(graph, "norse", record_syn=["lif"])
    with pytest.raises(GraphError, match="unknown dtype 'float16'"):
        compile(graph, "norse", dtype="float16")
    if not torch.cuda.is_available():
        with pytest.raises(GraphError, match="no CUDA GPU"):
            compile(graph, "norse", device="cuda")


def test_forward_takes_a_mapping_or_the_one_sources_tensor():
    graph = _every_model()
    _, x = _input(graph)
    module = to_module(graph)
    with torch.no_grad():
        a, _ = module(x)
        b, state = module({"input": x})
    assert state.t == len(x) and all(torch.equal(a[n], b[n]) for n in graph.populations)
    assert int(a["lif"].sum()) == compile(graph, "reference").run(_input(graph)[0], 120.0).counts()["lif"]


def test_batched_streams_are_independent_runs():
    graph = _every_model()
    inputs = [noise(150.0, 80.0, 4, 1, s) for s in (1, 2, 3)]
    both = compile(graph, "norse", batch=3).run(inputs, 80.0)
    for ev, rec in zip(inputs, both):
        assert _same(compile(graph, "reference").run(ev, 80.0), rec)


def test_the_face_takes_a_network_file(tmp_path):
    """snn_compile.norse.to_module of a YAML path is the module of the graph that file holds."""
    from snn_compile.norse import to_module as face
    from snn_graph.yaml_io import dump

    graph = _every_model()
    dump(graph, tmp_path / "net.yaml")
    module = face(str(tmp_path / "net.yaml"), trainable=["in->lif"])
    assert module.graph == graph and list(module.weights) == ["in->lif"]
