"""NIR in and out: exact round trips, stock NIR without our metadata, snnTorch reading our exports
and writing graphs we import, the ecosystem's real files, and clear errors for bad ones."""

import dataclasses
import sys
from pathlib import Path

import h5py
import nir
import numpy as np
import pytest

import snn_graph
from backends import compile
from events.synthetic import moving_disc, noise_events
from nir_io import read_nir, write_nir
from nir_io.conventions import NIRError
from snn_compile.cli import main as cli
from snn_graph import (LIF, AllToAll, Conv2d, DeltaLIF, Graph, Population, Projection, SpikeSource,
                       SumPool2d, make_events)

sys.path.insert(0, str(Path(__file__).parent))
from test_equivalence_small import small_graph  # noqa: E402
from test_nir_import import lif  # noqa: E402  (NIR's LIF of n neurons)

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "nir"


def real(name: str) -> Path:
    path = DATA / name
    if not path.exists():
        pytest.skip(f"real NIR file {name} not found in {DATA} (the shared test-data folder is absent)")
    return path


def assert_same_spikes(a, b, names=None):
    for n in names or a.spikes:
        assert np.array_equal(a.spikes[n][0], b.spikes[n][0]), n
        assert np.array_equal(a.spikes[n][1], b.spikes[n][1]), n


def assert_same_network(g, h):
    assert list(g.populations) == list(h.populations)
    for n in g.populations:
        assert h.populations[n].model == g.populations[n].model, n
        assert h.populations[n].shape == g.populations[n].shape, n
    assert [(p.pre, p.post, p.receptor, p.label) for p in g.projections] == \
        [(p.pre, p.post, p.receptor, p.label) for p in h.projections]
    for p, q in zip(g.projections, h.projections):
        a, b = g.expand(p), h.expand(q)
        for f in ("pre", "post", "weight", "delay"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), (p.label, f)


# --------------------------------------------------------------------------- round trips

def test_round_trip_of_the_every_connector_graph_is_exact(tmp_path):
    g = small_graph()
    write_nir(g, tmp_path / "small.nir", extensions=True)
    h = read_nir(tmp_path / "small.nir")
    assert_same_network(g, h)
    ev = noise_events(150.0, 300.0, size=8, seed=2)
    assert_same_spikes(compile(g, "reference").run(ev, 300.0), compile(h, "reference").run(ev, 300.0))


def test_round_trip_of_the_pinball_network_is_exact(tmp_path):
    g = snn_graph.load(ROOT / "pinball_model" / "pinball.yaml")
    ng = write_nir(g, tmp_path / "pinball.nir", extensions=True)
    # square-kernel projections stay convolutions (filter, segments, the diagonal pairs), the TDEs
    # are extension subgraphs stock nir reads
    assert sum(isinstance(n, nir.Conv2d) for n in ng.nodes.values()) == 10
    assert sum(isinstance(n, nir.NIRGraph) for n in ng.nodes.values()) == 8
    h = read_nir(tmp_path / "pinball.nir")
    assert_same_network(g, h)
    ev, _ = moving_disc(45, 500)
    ev = ev[ev["t"] < 150_000]
    a, b = compile(g, "reference").run(ev, 150.0), compile(h, "reference").run(ev, 150.0)
    assert a.counts()["ds_45"] > 100
    assert_same_spikes(a, b)


def lif_graph():
    """LIF and DeltaLIF layers, a symmetric convolution, pooling, a dense layer with per-synapse delays."""
    rng = np.random.default_rng(4)
    base = dict(cm=0.25, tau_m=10.0, tau_refrac=0.0, v_rest=-60.0, v_reset=-60.0, v_thresh=-50.0)
    pops = {"input": Population("input", (8, 8), SpikeSource()),
            "conv": Population("conv", (8, 8), LIF(**base, tau_syn_E=4.0, tau_syn_I=4.0)),
            "pool": Population("pool", (4, 4), DeltaLIF(**base)),
            "out": Population("out", (5,), LIF(**base, tau_syn_E=6.0, tau_syn_I=6.0))}
    kernel = tuple(tuple(r) for r in rng.random((3, 3)).round(3))
    rows = tuple((int(i), int(j), float(w), float(d)) for i, j, w, d in
                 zip(rng.integers(0, 16, 40), rng.integers(0, 5, 40), rng.random(40).round(3), rng.integers(1, 4, 40)))
    projs = [Projection("input", "conv", Conv2d(kernel, (1, 1), (1, 1, 1, 1)), "excitatory", 2.0, 1.0),
             Projection("conv", "pool", SumPool2d((2, 2)), "excitatory", 4.0, 2.0),
             Projection("pool", "out", snn_graph.FromList(rows), "excitatory", 1.5, 1.0),
             Projection("out", "out", AllToAll(allow_self=False), "inhibitory", 0.5, 1.0, recurrent=True)]
    return Graph(pops, projs, 1.0, "lifnet")


def strip_metadata(src: Path, dst: Path):
    g = nir.read(src)
    for node in g.nodes.values():
        node.metadata = {}
    g.metadata = {}
    nir.write(dst, g)


def test_stock_nir_without_our_metadata_imports_from_weights_and_parameters(tmp_path):
    g = lif_graph()
    write_nir(g, tmp_path / "net.nir")
    strip_metadata(tmp_path / "net.nir", tmp_path / "plain.nir")
    h = read_nir(tmp_path / "plain.nir")
    for n, p in g.populations.items():
        q = h.populations[n]
        assert q.model.kind == p.model.kind, n
        for k, v in p.model.to_dict().items():
            w = q.model.to_dict()[k]
            assert w == pytest.approx(v, rel=1e-12), (n, k)
    # the same synapses (a dense sum per (pre, post, delay)), recovered from the NIR weights
    def table(graph):
        t = {}
        for p in graph.projections:
            s = graph.expand(p)
            sign = -1 if p.receptor == "inhibitory" else 1
            for i, j, w, d in zip(s.pre, s.post, s.weight, s.delay):
                t[(p.pre, p.post, int(i), int(j), int(d))] = t.get((p.pre, p.post, int(i), int(j), int(d)), 0) + sign * w
        return t
    a, b = table(g), table(h)
    assert set(a) == set(b)
    assert np.allclose([a[k] for k in a], [b[k] for k in a], rtol=1e-12)
    ev = noise_events(300.0, 200.0, size=8, seed=5)
    ra, rb = compile(g, "reference").run(ev, 200.0), compile(h, "reference").run(ev, 200.0)
    assert ra.counts()["out"] > 10
    assert_same_spikes(ra, rb)


def test_linear_chains_compose_like_pytorch_applies_them(tmp_path):
    """Conv2d (stride, dilation, padding), AvgPool2d, Scale and Delay between two neuron layers become
    one projection whose weights are what torch's own operators compute, delayed 1 + tau / dt steps."""
    torch = pytest.importorskip("torch")
    F = torch.nn.functional
    rng = np.random.default_rng(0)
    w = rng.normal(size=(3, 2, 3, 3))
    scale = rng.random(3 * 4 * 4) + 0.5
    lif = dict(tau=np.full(3 * 4 * 4, 0.01), r=np.full(3 * 4 * 4, 0.01), v_leak=np.zeros(48),
               v_threshold=np.ones(48), v_reset=np.zeros(48))
    g = nir.NIRGraph(nodes={
        "input": nir.Input(np.array([2, 9, 9])),
        "conv": nir.Conv2d((9, 9), w, stride=1, padding=(2, 1), dilation=(2, 1), groups=1, bias=np.zeros(3)),
        "pool": nir.AvgPool2d(kernel_size=np.array([2, 2]), stride=np.array([2, 2]), padding=np.array([0, 0])),
        "flat": nir.Flatten(input_type={"input": np.array([3, 4, 4])}, start_dim=0, end_dim=-1),
        "scale": nir.Scale(scale), "delay": nir.Delay(np.full(48, 0.003)),
        "lif": nir.LIF(**lif), "output": nir.Output(np.array([48]))},
        edges=[("input", "conv"), ("conv", "pool"), ("pool", "flat"), ("flat", "scale"), ("scale", "delay"),
               ("delay", "lif"), ("lif", "output")], type_check=False)
    nir.write(tmp_path / "chain.nir", g)
    h = read_nir(tmp_path / "chain.nir", dt=1e-3)
    eye = torch.eye(2 * 9 * 9, dtype=torch.float64).reshape(-1, 2, 9, 9)
    y = F.avg_pool2d(F.conv2d(eye, torch.from_numpy(w), stride=1, padding=(2, 1), dilation=(2, 1)), 2)
    expect = (y.reshape(len(eye), -1).numpy() * scale).T  # (post, pre)
    got = np.zeros_like(expect)
    for p in h.projections:
        s = h.expand(p)
        assert set(s.delay.tolist()) == {4}  # 1 + 3 ms / 1 ms
        np.add.at(got, (s.post, s.pre), (-1 if p.receptor == "inhibitory" else 1) * s.weight)
    assert np.allclose(got, expect, rtol=1e-12, atol=1e-14)
    assert {p.receptor for p in h.projections} == {"excitatory", "inhibitory"}


def test_tde_needs_the_extension_flag_and_names_the_populations(tmp_path):
    g = snn_graph.load(ROOT / "pinball_model" / "pinball.yaml")
    with pytest.raises(NIRError, match=r"(?s)ds_0, ds_45, .*ds_315.*--nir-extensions"):
        write_nir(g, tmp_path / "p.nir")


def test_the_snntorch_profile_says_what_snntorch_cannot_hold(tmp_path):
    g = small_graph()
    bad = Graph({n: p for n, p in g.populations.items() if n in ("input", "conv")},
                [g.projections[0]], 1.0, "x")
    with pytest.raises(NIRError, match=r"'conv' cannot be written for snnTorch: v_reset .*tau_refrac 2 ms is 2 step"):
        write_nir(bad, tmp_path / "x.nir", profile="snntorch")


PER_STEP_PROBLEMS = {  # what a per-step framework cannot hold -> the words its refusal must use
    "v_reset": (dict(v_reset=-70.0), "v_reset (-70) != v_rest (-60)"),
    "i_offset": (dict(i_offset=0.1), "i_offset 0.1 != 0"),
    "tau_refrac": (dict(tau_refrac=2.0), "tau_refrac 2 ms is 2 step(s)"),
    "tau_syn": (dict(tau_syn_I=7.0), "tau_syn_E != tau_syn_I"),
}


def _one_layer(model):
    pops = {"input": Population("input", (4,), SpikeSource()), "out": Population("out", (3,), model)}
    return Graph(pops, [Projection("input", "out", AllToAll(), "excitatory", 0.5, 1.0)], 1.0, "one")


@pytest.mark.parametrize("profile", ["snntorch", "norse"])
@pytest.mark.parametrize("kind, problem", [("LIF", p) for p in PER_STEP_PROBLEMS] +
                         [("DeltaLIF", p) for p in PER_STEP_PROBLEMS if p != "tau_syn"])  # no synapse time constant
def test_each_per_step_profile_refuses_each_thing_its_framework_cannot_hold(tmp_path, profile, problem, kind):
    """snnTorch and Norse reset to their zero, have no constant current, no refractory period and one synaptic
    time constant: a population with any one of these is refused by name; without it the same layer writes
    (and the exact profile writes them all)."""
    base = dict(cm=0.25, tau_m=10.0, tau_refrac=0.0, v_rest=-60.0, v_reset=-60.0, v_thresh=-50.0)
    change, words = PER_STEP_PROBLEMS[problem]
    make = (lambda **k: LIF(**{"tau_syn_E": 4.0, "tau_syn_I": 4.0, **k})) if kind == "LIF" else DeltaLIF
    clean = _one_layer(make(**base))
    write_nir(clean, tmp_path / "clean.nir", profile=profile)
    bad = _one_layer(make(**{**base, **change}))
    who = {"snntorch": "snnTorch", "norse": "Norse"}[profile]
    with pytest.raises(NIRError) as e:
        write_nir(bad, tmp_path / "bad.nir", profile=profile)
    assert f"'out' cannot be written for {who}" in str(e.value) and words in str(e.value), str(e.value)
    assert not (tmp_path / "bad.nir").exists()  # refused before anything is written
    write_nir(bad, tmp_path / "exact.nir", profile="exact")


def test_an_unknown_profile_and_tde_in_a_per_step_profile_are_refused(tmp_path):
    with pytest.raises(NIRError, match="unknown NIR profile 'lava'"):
        write_nir(lif_graph(), tmp_path / "x.nir", profile="lava")
    for profile in ("snntorch", "norse"):
        with pytest.raises(NIRError, match=f"{profile} has no TDE: population.s. tde"):
            write_nir(small_graph(), tmp_path / "x.nir", profile=profile, extensions=True)
    assert not (tmp_path / "x.nir").exists()


def test_stock_nir_reads_our_extension_file(tmp_path):
    write_nir(small_graph(), tmp_path / "small.nir", extensions=True)
    g = nir.read(tmp_path / "small.nir")  # with nir's own type check
    assert isinstance(g.nodes["tde"], nir.NIRGraph)
    assert isinstance(g.nodes["tde"].nodes["placeholder"], nir.CubaLIF)


# --------------------------------------------------------------------------- snnTorch, both ways

def _maps_graph():
    """The sP network's filter and segment maps, with the refractory period snnTorch does not have."""
    g0 = snn_graph.load(ROOT / "pinball_model" / "pinball.yaml")
    keep = ("input", "filter_map", "segment_map")
    pops = {}
    for n in keep:
        p = g0.populations[n]
        m = p.model if p.is_source else dataclasses.replace(p.model, tau_refrac=0.0, v_reset=p.model.v_rest,
                                                             tau_syn_I=p.model.tau_syn_E)
        pops[n] = Population(n, p.shape, m)
    return Graph(pops, [p for p in g0.projections if p.pre in keep and p.post in keep], 1.0, "maps")


def _record(modules):
    """Hooks that keep the spikes of the named snnTorch modules, one flat tensor per step."""
    out = {n: [] for n in modules}
    for name, mod in modules.items():
        mod.register_forward_hook(lambda m, i, o, name=name: out[name].append(
            (o[0] if isinstance(o, tuple) else o).detach().reshape(-1).clone()))
    return out


def _float64(net, torch):
    """snnTorch's spikes are float32: cast them where they meet the float64 weights."""
    for m in net.modules():
        if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear)):
            m.register_forward_pre_hook(lambda mod, args: tuple(a.double() for a in args))
    return net


def _events_of(rec, depth):
    t, i = rec
    return {(int(a) - depth, int(b)) for a, b in zip(t, i)}


def _maps_case(torch, T=150):
    """The maps graph, our reference run on 150 ms of the 45 deg ball, and its input as (T, 1, 1, 128, 128)."""
    g = _maps_graph()
    ev, _ = moving_disc(45, 500)
    ref = compile(g, "reference").run(ev[ev["t"] < T * 1000], float(T))
    steps, idx = ref.spikes["input"]
    x = torch.zeros(T, 1, 1, 128, 128, dtype=torch.float64)
    x[steps, 0, 0, idx // 128, idx % 128] = 1.0
    return g, ref, x


def _assert_shifted(ref, spikes, depths, T, at_least):
    """Our layer k at step t + k is the other framework's layer k at step t."""
    for name, depth in depths.items():
        theirs = {(int(a), int(b)) for a, b in zip(*np.nonzero(spikes[name])) if a < T - depth}
        ours = {(a, b) for a, b in _events_of(ref.spikes[name], depth) if a < T - depth}
        assert len(ours) > at_least, name
        assert ours == theirs, name


def test_snntorch_reads_our_export_and_spikes_like_our_reference(tmp_path):
    torch = pytest.importorskip("torch")
    pytest.importorskip("snntorch")
    from snntorch.import_nir import import_from_nir

    g, ref, x = _maps_case(torch)
    write_nir(g, tmp_path / "maps.nir", profile="snntorch")
    net = _float64(import_from_nir(nir.read(tmp_path / "maps.nir")).double(), torch)
    spikes = _record({"filter_map": net.filter_map, "segment_map": net.segment_map})
    state = None
    with torch.no_grad():
        for t in range(len(x)):
            _, state = net(x[t], state)
    _assert_shifted(ref, {n: torch.stack(v).numpy() for n, v in spikes.items()},
                    {"filter_map": 1, "segment_map": 2}, len(x), 100)


def test_a_network_snntorch_built_imports_and_spikes_like_snntorch(tmp_path):
    torch = pytest.importorskip("torch")
    snn = pytest.importorskip("snntorch")
    pytest.importorskip("nirtorch")  # snnTorch's exporter traces the module with nirtorch.extract_nir_graph
    from snntorch.export_nir import export_to_nir

    torch.manual_seed(0)
    H, T = 16, 200
    conv = torch.nn.Conv2d(2, 4, 3, stride=2, padding=1)
    lin = torch.nn.Linear(4 * 8 * 8, 10)
    with torch.no_grad():
        conv.weight.mul_(3.0)
        lin.weight.mul_(2.0)
    l1 = snn.Leaky(beta=torch.full((4, 8, 8), 0.9), threshold=torch.full((4, 8, 8), 1.0), init_hidden=True,
                   reset_mechanism="zero", reset_delay=False)
    l2 = snn.Leaky(beta=torch.full((10,), 0.8), threshold=torch.full((10,), 1.0), init_hidden=True,
                   reset_mechanism="zero", reset_delay=False, output=True)
    net = torch.nn.Sequential(conv, l1, torch.nn.Flatten(), lin, l2)
    nir.write(tmp_path / "snntorch.nir", export_to_nir(net, torch.zeros(1, 2, H, H), ignore_dims=[0]))
    g = read_nir(tmp_path / "snntorch.nir", dt=1e-4, spike="per-step")
    assert g.populations["input"].model.polarity == "channels"
    assert "bias" in g.populations  # the conv and linear biases
    frames = np.random.default_rng(0).random((T, 2, H, H)) < 0.05
    t, c, y, x = np.nonzero(frames)
    ref = compile(g, "reference").run(make_events(x, y, t * 100, c), T * 0.1)
    spikes = _record({"1": l1, "4": l2})
    l1.reset_hidden()
    l2.reset_hidden()
    with torch.no_grad():
        for k in range(T):
            net(torch.from_numpy(frames[k][None].astype(np.float32)))  # snnTorch's own float32 run
    _assert_shifted(ref, {n: torch.stack(v).numpy() for n, v in spikes.items()}, {"1": 1, "4": 2}, T, 20)


def _norse_spikes(net, modules, x):
    torch = pytest.importorskip("torch")
    out = _record({n: getattr(net, n) for n in modules})
    state = None
    with torch.no_grad():
        for t in range(len(x)):
            _, state = net(x[t], state)
    return {n: torch.stack(v).numpy() for n, v in out.items()}


def test_norse_reads_our_export_and_spikes_like_our_reference(tmp_path):
    torch = pytest.importorskip("torch")
    norse = pytest.importorskip("norse.torch")
    g, ref, x = _maps_case(torch)
    write_nir(g, tmp_path / "maps.nir", profile="norse")
    net = norse.from_nir(nir.read(tmp_path / "maps.nir"), dt=g.dt * 1e-3).double()
    spikes = _norse_spikes(net, ("filter_map", "segment_map"), x)
    _assert_shifted(ref, spikes, {"filter_map": 1, "segment_map": 2}, len(x), 100)


def test_a_file_norse_wrote_imports_and_spikes_like_norse_runs_it():
    torch = pytest.importorskip("torch")
    norse = pytest.importorskip("norse.torch")
    path = real("lif_norse.nir")
    g = read_nir(path, dt=1e-3, spike="per-step")
    net = norse.from_nir(nir.read(path), dt=1e-3).double()
    T = 300
    hits = np.random.default_rng(2).random(T) < 0.1
    t = np.flatnonzero(hits)
    ref = compile(g, "reference").run(make_events(np.zeros_like(t), np.zeros_like(t), t * 1000, np.ones_like(t)),
                                      float(T))
    x = torch.from_numpy(hits.astype(np.float64)).reshape(T, 1, 1)
    _assert_shifted(ref, _norse_spikes(net, ("1",), x), {"1": 1}, T, 10)


# --------------------------------------------------------------------------- the ecosystem's files

def _check_backends(g, ev, duration):
    ref = compile(g, "reference").run(ev, duration)
    assert sum(n for p, n in ref.counts().items() if not g.populations[p].is_source) > 0
    for target in ("torch", "brian2"):
        assert_same_spikes(ref, compile(g, target).run(ev, duration))
    return ref


def test_the_nir_papers_cnn_imports_and_runs_identically_on_every_backend(tmp_path):
    g = read_nir(real("cnn_sinabs.nir"))
    assert g.populations["input"].shape == (2, 34, 34)
    assert g.populations["1"].shape == (16, 16, 16) and g.populations["12"].shape == (10,)
    assert all(p.model.kind == "DeltaLIF" for p in g.populations.values() if not p.is_source)
    ref = _check_backends(g, noise_events(200.0, 60.0, size=34, seed=1), 60.0)
    assert ref.counts()["12"] > 0
    out = compile(g, "spinnaker").write(tmp_path / "cnn")
    assert "IF_curr_delta" in out.read_text()


def _sinabs_layers(path, frames, torch):
    """Sinabs's own from_nir of the file, run in float64 with NIR's IF (one spike per step, reset to v_reset,
    no floor under the membrane): each IF layer's spikes, (T, n)."""
    sinabs = pytest.importorskip("sinabs")
    import sinabs.layers as sl
    from sinabs.activation import MembraneReset, SingleSpike

    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)  # the layers' state buffers
    try:
        net = sinabs.from_nir(nir.read(path), batch_size=1).double()
        out = {}
        for name, mod in net.named_children():
            if isinstance(mod, sl.IAFSqueeze):
                mod.spike_fn, mod.reset_fn, mod.min_v_mem = SingleSpike, MembraneReset(), None
                # its spikes come out float32: cast them where they meet the next float64 layer
                mod.register_forward_hook(lambda m, i, o, name=name: out.setdefault(name, o.double()))
        with torch.no_grad():
            net(torch.from_numpy(frames.astype(np.float64)))
    finally:
        torch.set_default_dtype(default)
    return {n: s.reshape(len(frames), -1).numpy() for n, s in out.items()}


def test_the_file_sinabs_wrote_imports_and_spikes_like_sinabs_runs_it():
    """The NIR paper's CSNN, run by Sinabs 3.1.3 and by our reference from our import, spike for spike in all
    five IF layers. Sinabs's own defaults (several spikes per step, reset by subtraction, a floor at -threshold)
    are not NIR's IF and not the IR's, so its layers run with NIR's; and the import is given a leak of 1e-8 per
    step (the default 10 s time constant, SpiNNaker's limit, leaks 1e-4 per step and moves spikes already in
    the first layer)."""
    torch = pytest.importorskip("torch")
    path = real("cnn_sinabs.nir")
    T = 60
    frames = np.random.default_rng(1).random((T, 2, 34, 34)) < 0.05
    theirs = _sinabs_layers(path, frames, torch)
    t, c, y, x = np.nonzero(frames)
    ev = make_events(x, y, t * 1000, c)
    g = read_nir(path, if_tau_ms=1e8)
    ref = compile(g, "reference").run(ev, float(T))
    assert set(theirs) == {"1", "3", "6", "10", "12"}
    _assert_shifted(ref, theirs, {"1": 1, "3": 2, "6": 3, "10": 4, "12": 5}, T, 0)
    assert [int(theirs[n].sum()) > 100 for n in ("1", "3", "6", "10")] == [True] * 4 and theirs["12"].sum() > 0
    leaky = compile(read_nir(path), "reference").run(ev, float(T))
    first = _events_of(leaky.spikes["1"], 1) ^ _events_of(ref.spikes["1"], 1)
    assert len(first) > 0  # the default leak is not NIR's IF: a user comparing with Sinabs needs --nir-if-tau


def test_a_braille_recurrent_cubalif_graph_imports_runs_and_maps(tmp_path):
    g = read_nir(real("braille_noDelay_bias_zero.nir"), dt=1e-4, spike="per-step")
    assert any(p.recurrent and p.pre == p.post == "lif1.lif" for p in g.projections)
    ref = _check_backends(g, noise_events(200.0, 60.0, size=12, height=1, seed=1), 60.0)
    assert ref.counts()["lif2"] > 0
    report = compile(g, "spinnaker").map()
    assert report["fits"]


def test_rockpool_file_needs_no_type_check_and_says_so():
    notes = []
    g = read_nir(real("lif_rockpool.nir"), dt=1e-4, spike="per-step", notes=notes)
    assert any("type check" in n for n in notes)
    assert g.populations["1_LIFNeuronTorch"].model.kind == "DeltaLIF"


# --------------------------------------------------------------------------- bad files

def _write_simple(path, **mutations):
    g = nir.NIRGraph(nodes={"input": nir.Input(np.array([4])), "fc": nir.Linear(np.ones((3, 4))),
                            "lif": lif(3),
                            "output": nir.Output(np.array([3]))},
                     edges=[("input", "fc"), ("fc", "lif"), ("lif", "output")])
    nir.write(path, g)
    with h5py.File(path, "r+") as f:
        for key, value in mutations.items():
            node, field = key.split("__")
            grp = f["node"]["nodes"][node]
            if field in grp:
                del grp[field]
            grp[field] = value
    return path


def bad_files(tmp_path):
    conv = nir.NIRGraph(nodes={"input": nir.Input(np.array([2, 6, 6])),
                               "conv": nir.Conv2d((6, 6), np.ones((4, 1, 3, 3)), 1, 1, 1, 2, np.zeros(4)),
                               "lif": nir.IF(np.ones((4, 6, 6)), np.ones((4, 6, 6)), np.zeros((4, 6, 6))),
                               "output": nir.Output(np.array([4, 6, 6]))},
                        edges=[("input", "conv"), ("conv", "lif"), ("lif", "output")], type_check=False)
    nir.write(tmp_path / "grouped.nir", conv)
    sub = nir.NIRGraph(nodes={"input": nir.Input(np.array([3])), "fc": nir.Linear(np.ones((3, 3))),
                              "lif": nir.LIF(tau=np.full(3, 0.01), r=np.ones(3), v_leak=np.zeros(3),
                                             v_threshold=np.ones(3), v_reset=np.zeros(3),
                                             metadata={"reset_mechanism": "subtract"}),
                              "output": nir.Output(np.array([3]))},
                       edges=[("input", "fc"), ("fc", "lif"), ("lif", "output")])
    nir.write(tmp_path / "subtract.nir", sub)
    (tmp_path / "garbage.nir").write_bytes(b"not hdf5 at all")
    return {
        "missing_node": (lambda: real("braille_subgraph_malformed.nir"), "'lif'"),
        "unknown_type": (_write_simple(tmp_path / "unknown.nir", fc__type=np.bytes_("Quantiser")), "'fc'"),
        "grouped_conv": (tmp_path / "grouped.nir", "'conv'"),
        "subtract_reset": (tmp_path / "subtract.nir", "'lif'"),
        "no_chain": (_write_simple(tmp_path / "chain.nir", fc__weight=np.ones((3, 5))), "'fc'"),
        "not_hdf5": (tmp_path / "garbage.nir", None),
    }


@pytest.mark.parametrize("case", ["missing_node", "unknown_type", "grouped_conv", "subtract_reset", "no_chain",
                                  "not_hdf5"])
def test_bad_nir_files_get_a_one_line_error_naming_file_and_node(tmp_path, capsys, case):
    path, node = bad_files(tmp_path)[case]
    path = path() if callable(path) else path
    code = cli([str(path), "--summary"])
    err = capsys.readouterr().err
    first = err.strip().splitlines()[0]
    assert code == 2, err
    assert first.startswith("snn-compile: error: ") and str(path) in first, err
    if node:
        assert node in first, err
    assert "Traceback" not in err


def test_subtractive_reset_the_file_does_not_state_is_refused_when_declared():
    path = real("braille_noDelay_noBias_subtract.nir")
    with pytest.raises(NIRError, match="reset by subtraction"):
        read_nir(path, dt=1e-4, spike="per-step", reset="subtract")
    notes = []
    read_nir(path, dt=1e-4, spike="per-step", notes=notes)  # without the declaration: assumed, and said
    assert any("does not say how the neurons reset" in n for n in notes)


def test_cli_imports_exports_and_dumps(tmp_path, capsys):
    assert cli([str(ROOT / "pinball_model" / "pinball.yaml"), "--to-nir", str(tmp_path / "p.nir"),
                "--nir-extensions"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert cli([str(tmp_path / "p.nir"), "--dump", str(tmp_path / "p.yaml")]) == 0
    assert_same_network(snn_graph.load(ROOT / "pinball_model" / "pinball.yaml"), snn_graph.load(tmp_path / "p.yaml"))
    assert cli([str(ROOT / "pinball_model" / "pinball.yaml"), "--to-nir", str(tmp_path / "q.nir")]) == 2
    assert "--nir-extensions" in capsys.readouterr().err


@pytest.mark.parametrize("stripped", [False, True], ids=["with-metadata", "stripped"])
def test_the_norse_profile_reads_back_per_step_to_the_same_spikes(tmp_path, stripped):
    """Our norse export and our per-step import invert each other: the re-imported network, run by the
    reference, spikes exactly as the original (a wrong tau, r, reset or threshold on either side breaks it).
    Stripped of our metadata, the import recovers the populations and convolutions from NIR's fields alone
    (NIR does not say which polarity feeds a one-channel input, so that run sees ON events only)."""
    g = _maps_graph()
    ev, _ = moving_disc(45, 500)
    ev = ev[(ev["t"] < 150_000) & ((ev["p"] == 1) | (not stripped))]
    ref = compile(g, "reference").run(ev, 150.0)
    write_nir(g, tmp_path / "norse.nir", profile="norse")
    if stripped:
        strip_metadata(tmp_path / "norse.nir", tmp_path / "plain.nir")
    back = read_nir(tmp_path / ("plain.nir" if stripped else "norse.nir"), dt=g.dt * 1e-3, spike="per-step")
    got = compile(back, "reference").run(ev, 150.0)
    for name in ("input", "filter_map", "segment_map"):
        assert len(ref.spikes[name][0]) > 100, name
        assert np.array_equal(ref.spikes[name][0], got.spikes[name][0]), name
        assert np.array_equal(ref.spikes[name][1], got.spikes[name][1]), name
