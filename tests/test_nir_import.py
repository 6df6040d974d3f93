"""The NIR importer's rules on small graphs built here with nir's own classes, each expectation worked out
by hand from NIR's semantics (nodes are instantaneous and the edges into a node are summed, nir_io/reader.py's
docstring) and DESIGN.md's (a path is one step plus its Delay nodes; a weight is a current jump)."""

import json
import math

import h5py
import nir
import numpy as np
import pytest

from backends import compile
from backends.conformance import every_connector
from nir_io import read_nir, write_nir
from nir_io.conventions import NIRError
from snn_graph import LIF, AllToAll, Graph, OneToOne, Population, Projection, SpikeSource, make_events


def lif(n, tau=0.01, r=1.0, v_threshold=1.0, **meta):
    return nir.LIF(tau=np.full(n, tau), r=np.full(n, r), v_leak=np.zeros(n), v_threshold=np.full(n, v_threshold),
                   v_reset=np.zeros(n), metadata=meta)


#: an IR cell that NIR's CubaLIF holds whole (no refractory period, one tau_syn, reset to rest)
CELL = LIF(cm=0.25, tau_m=10.0, tau_refrac=0.0, v_rest=-60.0, v_reset=-60.0, v_thresh=-50.0)


def written(tmp_path, nodes, edges, name="net.nir", **kw):
    path = tmp_path / name
    nir.write(path, nir.NIRGraph(nodes=nodes, edges=edges, type_check=False, **kw))
    return path


def table(graph, post, receptors=False):
    """{(pre population, pre index, post index, delay in steps): signed weight} of every synapse onto ``post``;
    with ``receptors``, the receptor follows the pre population in each key."""
    out = {}
    for p in graph.projections:
        if p.post != post:
            continue
        s = graph.expand(p)
        sign = -1.0 if p.receptor == "inhibitory" else 1.0
        for i, j, w, d in zip(s.pre, s.post, s.weight, s.delay):
            key = (p.pre, *((p.receptor,) if receptors else ()), int(i), int(j), int(d))
            out[key] = out.get(key, 0.0) + sign * float(w)
    return out


def refusal(path, **kw):
    with pytest.raises(NIRError) as e:
        read_nir(path, **kw)
    assert e.value.where.file == str(path)
    return e.value


# --------------------------------------------------------------------------- sources

@pytest.mark.parametrize("shape, polarity", [((2, 3, 4), "channels"), ((1, 3, 4), "both"), ((12,), "both"),
                                             ((3, 4), "both")])
def test_an_input_becomes_a_source_of_its_shape_with_two_channels_read_as_off_and_on(tmp_path, shape, polarity):
    n = int(np.prod(shape))
    path = written(tmp_path, {"input": nir.Input(np.array(shape)), "fc": nir.Linear(np.ones((2, n))),
                              "lif": lif(2)}, [("input", "fc"), ("fc", "lif")])
    g = read_nir(path)
    src = g.populations["input"]
    assert (src.shape, src.model.kind, src.model.polarity) == (shape, "SpikeSource", polarity)


def test_inputs_that_are_not_a_cameras_are_refused_with_their_shape(tmp_path):
    for shape, what, fix in [
            ((3, 2, 2), "input 'input' has 3 channels; an event camera gives 2 polarities",
             "use 1 (both polarities) or 2 (OFF, ON) input channels"),
            ((1, 2, 2, 2), "input 'input' has shape [1, 2, 2, 2]; the IR takes up to channels x height x width",
             "export the input without a batch or time axis")]:
        n = int(np.prod(shape))
        path = written(tmp_path, {"input": nir.Input(np.array(shape)), "fc": nir.Linear(np.ones((2, n))),
                                  "lif": lif(2)}, [("input", "fc"), ("fc", "lif")], name=f"{len(shape)}.nir")
        e = refusal(path)
        assert (e.what, e.fix) == (what, fix)


def test_a_graph_without_inputs_or_without_neurons_and_a_readout_layer_are_refused(tmp_path):
    # a loop (nir adds an Input before a node without incoming edges)
    e = refusal(written(tmp_path, {"a": lif(2), "fc": nir.Linear(np.ones((2, 2))), "b": lif(2),
                                   "back": nir.Linear(np.eye(2))},
                        [("a", "fc"), ("fc", "b"), ("b", "back"), ("back", "a")], name="no_input.nir"))
    assert (e.what, e.fix) == ("the graph has no Input node", "give it an Input node feeding its first layer")
    e = refusal(written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.ones((2, 2))),
                                   "output": nir.Output(np.array([2]))}, [("input", "fc"), ("fc", "output")],
                        name="no_neurons.nir"))
    assert (e.what, e.fix) == ("the graph has no neuron node (CubaLIF, LIF, IF)",
                               "NIR graphs without spiking neurons have nothing to run here")
    e = refusal(written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.ones((2, 2))),
                                   "lif": lif(2), "fc2": nir.Linear(np.ones((1, 2))),
                                   "readout": nir.LI(np.full(1, 0.01), np.ones(1), np.zeros(1))},
                        [("input", "fc"), ("fc", "lif"), ("lif", "fc2"), ("fc2", "readout")], name="li.nir"))
    assert e.what == ("node 'readout': LI is a leaky integrator that never spikes (a readout layer); the IR has "
                      "spiking neurons only")
    assert e.fix == "replace it by a spiking layer (LIF, CubaLIF, IF) before exporting"


# --------------------------------------------------------------------------- the step

def test_the_step_is_the_one_given_in_seconds_else_a_millisecond_and_never_zero(tmp_path):
    path = written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.eye(2)), "lif": lif(2)},
                   [("input", "fc"), ("fc", "lif")])
    assert read_nir(path).dt == 1.0
    assert read_nir(path).source_file == str(path)  # as a YAML file's graph names its file
    assert read_nir(path, dt=5e-4).dt == pytest.approx(0.5, rel=1e-15)
    for bad in (0.0, -1e-3):
        e = refusal(path, dt=bad)
        assert (e.what, e.fix) == (f"--nir-dt must be > 0, got {bad:g} s", "e.g. --nir-dt 1e-3")


# --------------------------------------------------------------------------- paths

def test_parallel_paths_into_one_layer_are_summed_and_split_by_sign(tmp_path):
    """NIR sums the edges into a node: two Linear paths from one input become one weight per synapse, A + B,
    positive ones excitatory and negative ones inhibitory, one step late."""
    a = np.array([[1.0, -2.0, 0.0], [0.5, 0.0, 3.0]])
    b = np.array([[1.0, 1.0, 0.0], [-0.5, 0.0, -4.0]])
    path = written(tmp_path, {"input": nir.Input(np.array([3])), "a": nir.Linear(a), "b": nir.Linear(b),
                              "lif": lif(2, tau=0.02, r=2.0)},
                   [("input", "a"), ("input", "b"), ("a", "lif"), ("b", "lif")])
    g = read_nir(path)
    w = 2.0 / 0.02  # dirac: a spike of weight W moves v by W r / tau
    assert table(g, "lif") == pytest.approx({("input", 0, 0, 1): 2.0 * w, ("input", 1, 0, 1): -1.0 * w,
                                             ("input", 2, 1, 1): -1.0 * w}, rel=1e-12)
    # (1, 0): 0.5 - 0.5 = 0 is no synapse at all
    # one projection per receptor, each named by it (the summary and the backends' objects tell them apart)
    assert sorted((p.label, p.receptor) for p in g.projections) == [("input->lif:excitatory", "excitatory"),
                                                                     ("input->lif:inhibitory", "inhibitory")]


def test_a_delay_node_adds_its_steps_per_neuron_and_must_be_whole_steps(tmp_path):
    nodes = {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.array([[1.0, 0.0], [0.0, 2.0]])),
             "delay": nir.Delay(np.array([0.002, 0.005])), "lif": lif(2, tau=0.01, r=0.01)}
    edges = [("input", "fc"), ("fc", "delay"), ("delay", "lif")]
    g = read_nir(written(tmp_path, nodes, edges))
    # 1 + 2 ms and 1 + 5 ms at 1 ms steps; weights W r / tau = W
    assert table(g, "lif") == pytest.approx({("input", 0, 0, 3): 1.0, ("input", 1, 1, 6): 2.0}, rel=1e-12)
    g = read_nir(written(tmp_path, nodes, edges), dt=5e-4)
    # 1 + 4 and 1 + 10 steps of 0.5 ms; a dirac jump does not depend on the step
    assert table(g, "lif") == pytest.approx({("input", 0, 0, 5): 1.0, ("input", 1, 1, 11): 2.0}, rel=1e-12)
    nodes["delay"] = nir.Delay(np.array([0.002, 0.0025]))
    e = refusal(written(tmp_path, nodes, edges, name="half.nir"))
    assert (e.what, e.fix) == ("node 'delay': delay 0.0025 s is not a whole number of steps of 0.001 s",
                               "pass --nir-dt that divides every delay")
    nodes["delay"] = nir.Delay(np.array([0.002, -0.001]))
    e = refusal(written(tmp_path, nodes, edges, name="negative.nir"))
    assert e.what.startswith("node 'delay': delay ")


def test_a_loop_of_linear_nodes_without_neurons_is_refused_by_its_nodes(tmp_path):
    path = written(tmp_path, {"input": nir.Input(np.array([2])), "a": nir.Linear(np.eye(2)),
                              "b": nir.Linear(np.eye(2)), "lif": lif(2)},
                   [("input", "a"), ("a", "b"), ("b", "a"), ("a", "lif")])
    e = refusal(path)
    assert (e.what, e.fix) == ("nodes a -> b -> a form a loop without neurons",
                               "every loop must pass through a neuron node")


def test_a_path_that_delivers_the_wrong_number_of_values_names_it(tmp_path):
    path = written(tmp_path, {"input": nir.Input(np.array([4])), "fc": nir.Linear(np.ones((3, 4))),
                              "lif": lif(2)}, [("input", "fc"), ("fc", "lif")])
    e = refusal(path)
    assert e.what == "node 'lif' has 2 neurons (shape [2]), but the path input -> fc -> lif delivers 3 values (shape [3])"
    assert e.fix == "the shapes of the layers do not chain: check the node before it"


def test_a_subgraph_is_inlined_through_its_input_and_output(tmp_path):
    """A layer wrapped in a subgraph (how frameworks export modules) gives the weights of the flat graph."""
    w = np.array([[1.0, -1.0], [2.0, 0.5]])
    inner = nir.NIRGraph(nodes={"in": nir.Input(np.array([2])), "fc": nir.Linear(w), "out": nir.Output(np.array([2]))},
                         edges=[("in", "fc"), ("fc", "out")], type_check=False)
    nested = read_nir(written(tmp_path, {"input": nir.Input(np.array([2])), "block": inner, "lif": lif(2)},
                              [("input", "block"), ("block", "lif")], name="nested.nir"))
    flat = read_nir(written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(w), "lif": lif(2)},
                            [("input", "fc"), ("fc", "lif")], name="flat.nir"))
    expect = {("input", 0, 0, 1): 100.0, ("input", 1, 0, 1): -100.0, ("input", 0, 1, 1): 200.0,
              ("input", 1, 1, 1): 50.0}  # W r / tau with r = 1, tau = 0.01 s
    assert table(nested, "lif") == pytest.approx(expect, rel=1e-12)
    assert table(flat, "lif") == pytest.approx(expect, rel=1e-12)


# --------------------------------------------------------------------------- biases

def test_a_bias_comes_from_a_neuron_that_fires_every_step_and_reaches_each_layer_with_its_input(tmp_path):
    """Affine's bias b into a LIF is NIR's constant input r b: a jump (1 - exp(-dt / tau)) r b per step holds v at
    v_leak + r b. The bias neuron fires every step; its synapse onto a layer k projections deep is k steps long,
    so the bias arrives when the layer's first input does. A population already named ``bias`` keeps its name."""
    tau, r = 0.01, 2.0
    nodes = {"input": nir.Input(np.array([2])),
             "fc": nir.Affine(np.eye(3, 2), np.array([0.5, -0.25, 0.0])), "bias": lif(3, tau=tau, r=r),
             "fc2": nir.Affine(np.ones((1, 3)), np.array([0.75])), "deep": lif(1, tau=tau, r=r)}
    g = read_nir(written(tmp_path, nodes, [("input", "fc"), ("fc", "bias"), ("bias", "fc2"), ("fc2", "deep")]))
    assert "bias" in g.populations and g.populations["bias"].size == 3  # the file's own layer
    jump = (1 - math.exp(-1e-3 / tau)) * r
    assert {k: v for k, v in table(g, "bias").items() if k[0] == "bias_"} == pytest.approx(
        {("bias_", 0, 0, 1): 0.5 * jump, ("bias_", 0, 1, 1): -0.25 * jump}, rel=1e-12)
    assert {k: v for k, v in table(g, "deep").items() if k[0] == "bias_"} == pytest.approx(
        {("bias_", 0, 0, 2): 0.75 * jump}, rel=1e-12)
    rec = compile(g, "reference").run(make_events([], [], [], []), 20.0)
    assert rec.spikes["bias_"][0].tolist() == list(range(20))  # every step, from the first
    h = read_nir(written(tmp_path, nodes, [("input", "fc"), ("fc", "bias"), ("bias", "fc2"), ("fc2", "deep")],
                         name="half.nir"), dt=5e-4)  # the same steps, of 0.5 ms
    assert {k[3] for k in table(h, "deep") if k[0] == "bias_"} == {2}


# --------------------------------------------------------------------------- loops

def test_a_projection_back_to_an_earlier_layer_to_itself_or_across_one_depth_is_marked_recurrent(tmp_path):
    """A projection that does not lead deeper (from the input) closes a loop: it is marked recurrent, so the
    graph's loops are all declared. ``a`` and ``c`` are both one layer deep and feed each other."""
    path = written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.eye(2)), "a": lif(2),
                              "ab": nir.Linear(np.eye(2)), "b": lif(2), "ba": nir.Linear(-np.eye(2)),
                              "aa": nir.Linear(np.array([[0.0, -1.0], [-1.0, 0.0]])),
                              "fc_c": nir.Linear(np.eye(2)), "c": lif(2), "ac": nir.Linear(np.eye(2)),
                              "ca": nir.Linear(np.eye(2))},
                   [("input", "fc"), ("fc", "a"), ("a", "ab"), ("ab", "b"), ("b", "ba"), ("ba", "a"), ("a", "aa"),
                    ("aa", "a"), ("input", "fc_c"), ("fc_c", "c"), ("a", "ac"), ("ac", "c"), ("c", "ca"),
                    ("ca", "a")])
    g = read_nir(path)
    recurrent = {(p.pre, p.post): p.recurrent for p in g.projections}
    assert recurrent == {("input", "a"): False, ("a", "b"): False, ("b", "a"): True, ("a", "a"): True,
                         ("input", "c"): False, ("a", "c"): True, ("c", "a"): True}


# --------------------------------------------------------------------------- TDE receptors from weights

def test_a_tdes_facilitation_trigger_and_inhibition_come_back_from_the_weights_alone(tmp_path):
    """Our TDE extension keeps the TDE's parameters in its subgraph; with every other node's metadata gone
    (the projections' connectors), the weights must still reach the right receptor: the file's rows are
    facilitation, trigger and inhibition stacked. Each synapse comes back with its receptor, weight and
    delay. (The LIF layers lose what NIR's CubaLIF cannot hold, a refractory period and a second tau_syn, so
    the network does not spike as the one written.)"""
    g = every_connector()
    write_nir(g, tmp_path / "tde.nir", extensions=True)
    f = nir.read(tmp_path / "tde.nir")
    for node in f.nodes.values():
        if not isinstance(node, nir.NIRGraph):
            node.metadata = {}
    f.metadata = {}
    nir.write(tmp_path / "plain.nir", f)
    h = read_nir(tmp_path / "plain.nir")

    a, b = table(g, "tde", receptors=True), table(h, "tde", receptors=True)
    assert {k[1] for k in a} == {"facilitation", "trigger", "inhibitory"}
    assert set(a) == set(b)
    assert [b[k] for k in a] == pytest.approx([a[k] for k in a], rel=1e-12)


def test_biases_of_two_paths_into_a_layer_add_and_one_bias_reaches_every_layer_it_feeds(tmp_path):
    """NIR sums the edges into a node, so two biased Affine paths into one layer give it b1 + b2; one biased
    node feeding two layers (through their own Scale nodes) gives each its own scaled share."""
    tau, r = 0.01, 2.0
    jump = (1 - math.exp(-1e-3 / tau)) * r  # per step, per unit of NIR's constant input (the test above)
    nodes = {"input": nir.Input(np.array([2])),
             "a": nir.Affine(np.eye(2), np.array([0.5, 0.25])), "b": nir.Affine(np.eye(2), np.array([0.25, -1.0])),
             "sum": lif(2, tau=tau, r=r),
             "shared": nir.Affine(np.eye(2), np.array([1.0, 2.0])), "s1": nir.Scale(np.array([1.0, 3.0])),
             "s2": nir.Scale(np.array([-1.0, 0.5])), "one": lif(2, tau=tau, r=r), "two": lif(2, tau=tau, r=r)}
    edges = [("input", "a"), ("input", "b"), ("a", "sum"), ("b", "sum"), ("input", "shared"), ("shared", "s1"),
             ("shared", "s2"), ("s1", "one"), ("s2", "two")]
    g = read_nir(written(tmp_path, nodes, edges))

    def bias_of(post):
        return {k[2]: v for k, v in table(g, post).items() if k[0] == "bias"}

    assert bias_of("sum") == pytest.approx({0: 0.75 * jump, 1: -0.75 * jump}, rel=1e-12)
    assert bias_of("one") == pytest.approx({0: 1.0 * jump, 1: 6.0 * jump}, rel=1e-12)
    assert bias_of("two") == pytest.approx({0: -1.0 * jump, 1: 1.0 * jump}, rel=1e-12)


def test_a_layer_of_scalar_parameters_is_one_neuron(tmp_path):
    """A file whose neuron parameters are scalars (nir then gives the layer no input shape) is one neuron."""
    path = written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.ones((1, 2))), "lif": lif(1)},
                   [("input", "fc"), ("fc", "lif")])
    with h5py.File(path, "r+") as f:
        grp = f["node"]["nodes"]["lif"]
        for field in ("tau", "r", "v_leak", "v_threshold", "v_reset"):
            value = float(grp[field][0])
            del grp[field]
            grp[field] = value
    g = read_nir(path)
    assert g.populations["lif"].shape == (1,)
    assert table(g, "lif") == pytest.approx({("input", 0, 0, 1): 100.0, ("input", 1, 0, 1): 100.0}, rel=1e-12)


def test_a_round_trip_keeps_a_recurrent_declaration_that_is_not_a_back_edge(tmp_path):
    """A network that loops to its end writes (NIR needs an Output node; the writer used to give it none and
    NIR refused the graph), and ``recurrent: true`` on a forward projection (allowed; it orders the SpiNNaker script's populations and
    Lava's processes) comes back as declared, beside one that is a back edge and one that is not declared."""
    pops = {"input": Population("input", (3,), SpikeSource()), "a": Population("a", (3,), CELL),
            "b": Population("b", (3,), CELL)}
    projs = [Projection("input", "a", OneToOne(), "excitatory", 1.0, 1.0),
             Projection("a", "b", AllToAll(), "excitatory", 0.5, 1.0, recurrent=True),
             Projection("b", "a", AllToAll(), "inhibitory", 0.5, 1.0, recurrent=True)]
    g = Graph(pops, projs, 1.0, "declared", metadata={"study": "pinball", "trial": 3})
    write_nir(g, tmp_path / "declared.nir")
    # every population feeds another, and NIR needs an exit: the last layer in feed-forward order gets it
    assert ("b", "output") in nir.read(tmp_path / "declared.nir").edges
    h = read_nir(tmp_path / "declared.nir")
    assert [(p.pre, p.post, p.recurrent) for p in h.projections] == [("input", "a", False), ("a", "b", True),
                                                                      ("b", "a", True)]
    assert (h.name, h.metadata) == ("declared", {"study": "pinball", "trial": 3})  # the graph's own metadata too


def _island(bias):
    """input -> a, and a loop b <-> c that no input reaches (so nir adds no Input before it); ``bias`` on b -> c."""
    return {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.eye(2)), "a": lif(2),
            "bc": nir.Affine(np.eye(2), np.array(bias)), "b": lif(2), "c": lif(2), "cb": nir.Linear(np.eye(2))}, \
        [("input", "fc"), ("fc", "a"), ("b", "bc"), ("bc", "c"), ("c", "cb"), ("cb", "b")]


def test_a_loop_no_input_reaches_runs_from_its_bias_one_step_late(tmp_path):
    g = read_nir(written(tmp_path, *_island([2.0, 0.0])))
    jump = (1 - math.exp(-0.1)) * 1.0  # r = 1, tau = 10 ms: 0.095 a step towards v_leak + r b = 2 > 1
    assert {k: v for k, v in table(g, "c").items() if k[0] == "bias"} == pytest.approx({("bias", 0, 0, 1): 2 * jump})
    rec = compile(g, "reference").run({"input": make_events([], [], [], [])}, 50.0)
    assert len(rec.spikes["c"][0]) > 0 and set(rec.spikes["c"][1].tolist()) == {0}


def test_an_imported_network_the_ir_refuses_names_the_file(tmp_path):
    path = written(tmp_path, *_island([0.0, 0.0]))  # nothing drives the loop
    e = refusal(path)
    assert e.what.startswith("the imported network is not valid: ") and "'b'" in e.what, e.what


def test_a_node_fed_two_shapes_is_refused(tmp_path):
    path = written(tmp_path, {"i1": nir.Input(np.array([1, 2, 4])), "i2": nir.Input(np.array([1, 4, 2])),
                              "pool": nir.SumPool2d(kernel_size=np.array([1, 1]), stride=np.array([1, 1]),
                                                    padding=np.array([0, 0])),
                              "flat": nir.Flatten(input_type={"input": np.array([1, 2, 4])}, start_dim=0, end_dim=-1),
                              "lif": lif(8)}, [("i1", "pool"), ("i2", "pool"), ("pool", "flat"), ("flat", "lif")])
    e = refusal(path)
    assert (e.what, e.fix) == ("node 'pool' receives inputs of different shapes",
                               "every edge into a node must carry the same shape")


@pytest.mark.parametrize("meta", [{"reset_mechanism": "subtract"}, {"reset": "subtract"}, {"reset": b"subtract"},
                                  {"reset": "Subtraction"}])
def test_a_reset_by_subtraction_is_refused_under_each_name_frameworks_give_it(tmp_path, meta):
    path = written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.eye(2)),
                              "lif": lif(2, **meta)}, [("input", "fc"), ("fc", "lif")])
    e = refusal(path)
    assert e.what == ("node 'lif': reset by subtraction (v -= v_threshold) has no IR model; the IR's neurons reset to "
                      "v_reset")
    assert e.fix == "retrain or re-export the layer with reset to zero (snnTorch reset_mechanism='zero')"
    # a reset to zero, said or not, imports
    read_nir(written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.eye(2)),
                                "lif": lif(2, reset="zero")}, [("input", "fc"), ("fc", "lif")], name="zero.nir"))


def test_two_subgraphs_in_a_row_are_both_inlined(tmp_path):
    """Each subgraph's Input and Output are pass-throughs, however many subgraphs there are: the network has
    the file's input and neuron layers only, and the weights are the product of the blocks' matrices."""
    def block(w):
        return nir.NIRGraph(nodes={"in": nir.Input(np.array([2])), "fc": nir.Linear(np.array(w)),
                                   "out": nir.Output(np.array([2]))}, edges=[("in", "fc"), ("fc", "out")],
                            type_check=False)

    g = read_nir(written(tmp_path, {"input": nir.Input(np.array([2])), "one": block([[1.0, 2.0], [0.0, 1.0]]),
                                    "two": block([[3.0, 0.0], [1.0, -1.0]]), "lif": lif(2, r=0.01)},
                         [("input", "one"), ("one", "two"), ("two", "lif")]))
    assert list(g.populations) == ["input", "lif"]
    # [[3, 0], [1, -1]] @ [[1, 2], [0, 1]] = [[3, 6], [1, 1]]; W r / tau = W
    assert table(g, "lif") == pytest.approx({("input", 0, 0, 1): 3.0, ("input", 1, 0, 1): 6.0,
                                             ("input", 0, 1, 1): 1.0, ("input", 1, 1, 1): 1.0}, rel=1e-12)


def test_our_metadata_without_parameters_is_read_from_the_nodes_fields(tmp_path):
    """Metadata that names no model (or a source without its params) is not ours to restore: the layer comes
    from NIR's fields, the source takes SpikeSource's defaults."""
    meta = {"snn_compile": json.dumps({"params": {"tau_m": 99.0}})}
    src = {"snn_compile": json.dumps({"model": "SpikeSource", "shape": [2], "population": "events"})}
    g = read_nir(written(tmp_path, {"input": nir.Input(np.array([2]), metadata=src), "fc": nir.Linear(np.eye(2)),
                                    "lif": lif(2, tau=0.02, r=4.0, **meta)}, [("input", "fc"), ("fc", "lif")]))
    assert g.populations["events"].model.polarity == "both"
    m = g.populations["lif"].model
    assert (m.kind, m.tau_m, m.cm) == ("DeltaLIF", 20.0, 5.0)


def test_a_layer_the_conventions_refuse_is_named_by_its_node(tmp_path):
    path = written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.eye(2)),
                              "layer3": lif(2, tau=1e-3)}, [("input", "fc"), ("fc", "layer3")])
    e = refusal(path, dt=1e-3, spike="per-step")
    assert e.what.startswith("node 'layer3': tau 0.001 s is not longer than the step"), e.what
    cuba = nir.CubaLIF(tau_syn=np.full(2, 5e-3), tau_mem=np.full(2, 0.02), r=np.zeros(2), v_leak=np.zeros(2),
                       v_threshold=np.ones(2), v_reset=np.zeros(2))
    e = refusal(written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.eye(2)), "cuba": cuba},
                        [("input", "fc"), ("fc", "cuba")], name="cuba.nir"))
    assert e.what == "node 'cuba': CubaLIF r must be > 0, got 0"
    e = refusal(written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.eye(2)),
                                   "if": nir.IF(np.zeros(2), np.ones(2), np.zeros(2))}, [("input", "fc"), ("fc", "if")],
                        name="if.nir"))
    assert e.what == "node 'if': IF r must be > 0, got 0"


def test_an_unknown_spike_convention_or_reset_is_refused_with_the_choices(tmp_path):
    path = written(tmp_path, {"input": nir.Input(np.array([2])), "fc": nir.Linear(np.eye(2)), "lif": lif(2)},
                   [("input", "fc"), ("fc", "lif")])
    e = refusal(path, spike="pulse")
    assert (e.what, e.fix) == ("unknown spike convention 'pulse'", "use --nir-spike dirac or per-step")
    e = refusal(path, reset="clamp")
    assert (e.what, e.fix) == ("unknown reset 'clamp'", "use --nir-reset zero or subtract")


def test_our_file_brings_its_own_step(tmp_path):
    g = Graph({"input": Population("input", (2,), SpikeSource()), "a": Population("a", (2,), CELL)},
              [Projection("input", "a", AllToAll(), "excitatory", 1.0, 1.5)], 0.5, "half")
    write_nir(g, tmp_path / "half.nir")
    assert read_nir(tmp_path / "half.nir").dt == 0.5
    assert read_nir(tmp_path / "half.nir", dt=1e-4).dt == pytest.approx(0.1, rel=1e-15)  # unless told


def test_a_field_no_check_names_still_fails_as_the_projects_error_with_the_first_line_of_why(tmp_path):
    """Two inputs of different sizes into one Delay: its delays cannot cover both, and numpy says so."""
    path = written(tmp_path, {"i1": nir.Input(np.array([2])), "i2": nir.Input(np.array([3])),
                              "d": nir.Delay(np.full(2, 0.001)), "lif": lif(2)},
                   [("i1", "d"), ("i2", "d"), ("d", "lif")])
    e = refusal(path)
    assert e.what.startswith("a node has fields of the wrong type or shape (ValueError: operands could not be "
                             "broadcast together"), e.what
    assert e.fix == "check the file with nir.read; re-export it with nir 1.0"


def test_float32_biases_of_two_paths_add_in_float64(tmp_path):
    """Frameworks save float32 (snnTorch, Sinabs). Two Conv2d paths into one layer, with float32 biases 0.1 and
    0.2 and two Affine paths into another, with 0.6 and 0.7: each layer's constant input is the sum of the two
    biases in float64, as by hand (in float32 the sums are 7.5e-9 and 6e-8 off)."""
    tau, r = 0.01, 2.0
    jump = (1 - math.exp(-1e-3 / tau)) * r
    f32 = np.float32
    one = np.ones((1, 1, 1, 1), dtype=f32)
    nodes = {"input": nir.Input(np.array([1, 1, 1])),
             "c1": nir.Conv2d((1, 1), one, 1, 0, 1, 1, np.array([0.1], f32)),
             "c2": nir.Conv2d((1, 1), one, 1, 0, 1, 1, np.array([0.2], f32)),
             "conv_sum": lif(1, tau=tau, r=r),
             "a1": nir.Affine(np.ones((1, 1), f32), np.array([0.6], f32)),
             "a2": nir.Affine(np.ones((1, 1), f32), np.array([0.7], f32)), "dense_sum": lif(1, tau=tau, r=r)}
    edges = [("input", "c1"), ("input", "c2"), ("c1", "conv_sum"), ("c2", "conv_sum"),
             ("conv_sum", "a1"), ("conv_sum", "a2"), ("a1", "dense_sum"), ("a2", "dense_sum")]
    g = read_nir(written(tmp_path, nodes, edges))
    for post, (b1, b2) in (("conv_sum", (0.1, 0.2)), ("dense_sum", (0.6, 0.7))):
        bias = {k: v for k, v in table(g, post).items() if k[0] == "bias"}
        by_hand = (float(f32(b1)) + float(f32(b2))) * jump
        assert float(f32(b1) + f32(b2)) * jump != pytest.approx(by_hand, rel=1e-12)  # float32 would be seen
        assert list(bias.values()) == [pytest.approx(by_hand, rel=1e-12)], bias
