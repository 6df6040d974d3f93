"""The NIR writer's rules (nir_io/writer.py's docstring), each file read back with nir's own reader and every
node, shape, weight and delay compared with a value worked out by hand from the graph: which connectors stay
a Conv2d and which become a dense Linear, when a population keeps its grid, the signs, the Delay nodes, the
Flatten before a dense projection from a grid, the Outputs, the TDE subgraph, and the refusals' words."""

import json

import nir
import numpy as np
import pytest

from nir_io import write_nir
from nir_io.conventions import NIRError
from nir_io.reader import META
from snn_graph import (LIF, TDE, AllToAll, CondLIF, Conv2d, DeltaLIF, FromList, Graph, Neighbour, OneToOne, Population,
                       Projection, SpikeSource, SumPool2d)

CELL = dict(cm=0.25, tau_m=10.0, tau_refrac=0.0, v_rest=-60.0, v_reset=-60.0, v_thresh=-50.0)
KERNEL = ((0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (0.7, 0.8, 0.9))


def grid_graph() -> Graph:
    """A 6x6 camera; a 3x3 convolution to 4x4 and a 2x2 sum-pool to 2x2 (inhibitory, 3 steps late) that keep
    their grids; a vertical neighbour pair (a 2x1 kernel, which NIR's Conv2d cannot hold) to 5x6 and a square
    one (2x2) to 5x5; a DeltaLIF readout fed all to all from the pool, by both receptors."""
    pops = {"cam": Population("cam", (6, 6), SpikeSource()),
            "conv": Population("conv", (4, 4), LIF(**CELL, tau_syn_E=5.0)),
            "pool": Population("pool", (2, 2), LIF(**CELL, tau_syn_E=5.0)),
            "edge": Population("edge", (5, 6), LIF(**CELL, tau_syn_E=5.0)),
            "pair": Population("pair", (5, 5), LIF(**CELL, tau_syn_E=5.0)),
            "out": Population("out", (5,), DeltaLIF(cm=0.3, tau_m=12.0, tau_refrac=0.0, v_rest=-60.0, v_reset=-60.0,
                                                    v_thresh=-50.0))}
    projs = [Projection("cam", "conv", Conv2d(KERNEL), "excitatory", 1.5, 1.0),
             Projection("conv", "pool", SumPool2d((2, 2)), "inhibitory", 0.5, 3.0),
             Projection("cam", "edge", Neighbour(dx=0, dy=1), "excitatory", 0.7, 1.0),
             Projection("cam", "pair", Neighbour(dx=1, dy=0), "excitatory", 0.9, 1.0),
             Projection("pool", "out", AllToAll(), "excitatory", 2.0, 1.0),
             Projection("pool", "out", AllToAll(), "inhibitory", 1.0, 1.0)]
    return Graph(pops, projs, 1.0, "grid")


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    path = tmp_path_factory.mktemp("nir") / "grid.nir"
    write_nir(grid_graph(), path)
    return nir.read(path)


def meta(node) -> dict:
    return json.loads(node.metadata[META])


def test_spatial_connectors_stay_convolutions_on_kept_grids(grid):
    n = grid.nodes
    assert isinstance(n["cam"], nir.Input) and n["cam"].input_type["input"].tolist() == [1, 6, 6]
    conv = n["w0_cam_conv"]
    assert isinstance(conv, nir.Conv2d) and conv.weight.shape == (1, 1, 3, 3)
    np.testing.assert_allclose(conv.weight[0, 0], np.array(KERNEL) * 1.5, rtol=1e-15)
    assert conv.stride.tolist() == [1, 1] and conv.padding.tolist() == [0, 0] and conv.input_shape.tolist() == [6, 6]
    # a sum-pool is a convolution of ones at its own stride, inhibitory: negative
    pool = n["w1_conv_pool"]
    assert isinstance(pool, nir.Conv2d) and pool.weight.tolist() == [[[[-0.5, -0.5], [-0.5, -0.5]]]]
    assert pool.stride.tolist() == [2, 2] and pool.input_shape.tolist() == [4, 4]
    # 3 steps of 1 ms: one is the step every synapse has, a Delay node holds the other 2 ms
    assert isinstance(n["w1_conv_pool_delay"], nir.Delay)
    assert n["w1_conv_pool_delay"].delay.shape == (1, 2, 2) and set(n["w1_conv_pool_delay"].delay.ravel()) == {0.002}
    assert ("w1_conv_pool", "w1_conv_pool_delay") in grid.edges and ("w1_conv_pool_delay", "pool") in grid.edges
    assert ("w1_conv_pool", "pool") not in grid.edges
    # the square neighbour pair: a one-hot 2x2 kernel, its 1 at (dy, dx) = (0, 1)
    pair = n["w3_cam_pair"]
    assert isinstance(pair, nir.Conv2d) and pair.weight.tolist() == [[[[0.0, 0.9], [0.0, 0.0]]]]
    for name, shape in (("conv", [1, 4, 4]), ("pool", [1, 2, 2]), ("pair", [1, 5, 5])):
        assert isinstance(n[name], nir.CubaLIF) and list(n[name].tau_mem.shape) == shape, name


def test_what_a_convolution_cannot_hold_is_a_dense_matrix_into_a_flat_population(grid):
    n = grid.nodes
    # the vertical pair's kernel is 2x1: edge cell (r, c) takes cam cell (r + 1, c), and edge is written flat
    w = n["w2_cam_edge"]
    assert isinstance(w, nir.Linear) and w.weight.shape == (30, 36)
    want = np.zeros((30, 36))
    for r in range(5):
        for c in range(6):
            want[r * 6 + c, (r + 1) * 6 + c] = 0.7
    np.testing.assert_array_equal(w.weight, want)
    assert list(n["edge"].tau_mem.shape) == [30]
    # a dense projection out of a grid goes through one Flatten of that grid, shared by both receptors
    assert isinstance(n["flatten_pool"], nir.Flatten) and n["flatten_pool"].input_type["input"].tolist() == [1, 2, 2]
    assert [e for e in grid.edges if e[0] == "pool"] == [("pool", "flatten_pool")]
    assert ("flatten_pool", "w4_pool_out") in grid.edges and ("flatten_pool", "w5_pool_out") in grid.edges
    # the cam -> edge matrix reads the camera flat as well
    assert ("flatten_cam", "w2_cam_edge") in grid.edges and ("cam", "flatten_cam") in grid.edges
    # a DeltaLIF weight is the mV jump: NIR's LIF jumps by r w / tau, so w = jump x tau / r, tau / r = cm x 1e-3 s
    np.testing.assert_allclose(n["w4_pool_out"].weight, np.full((5, 4), 2.0 * 0.3e-3), rtol=1e-12)
    np.testing.assert_allclose(n["w5_pool_out"].weight, np.full((5, 4), -1.0 * 0.3e-3), rtol=1e-12)
    assert isinstance(n["out"], nir.LIF) and list(n["out"].tau.shape) == [5]


def test_every_population_that_feeds_none_gets_its_output(grid):
    assert {k for k, v in grid.nodes.items() if isinstance(v, nir.Output)} == {"output_edge", "output_pair", "output_out"}
    assert ("edge", "output_edge") in grid.edges and ("out", "output_out") in grid.edges
    assert grid.nodes["output_pair"].output_type["output"].tolist() == [1, 5, 5]
    m = meta(grid)
    assert (m["dt"], m["name"], m["profile"], m["populations"]) == (
        1.0, "grid", "exact", ["cam", "conv", "pool", "edge", "pair", "out"])
    assert "time" not in m  # the exact profile reads NIR's continuous time


def test_a_grid_fed_by_a_dense_projection_is_flat_and_so_is_what_it_feeds(tmp_path):
    """A 4x4 map fed all to all is flat; the 2x2 pool after it cannot keep a grid its input does not have."""
    pops = {"cam": Population("cam", (4, 4), SpikeSource()),
            "map": Population("map", (4, 4), LIF(**CELL, tau_syn_E=5.0)),
            "pool": Population("pool", (2, 2), LIF(**CELL, tau_syn_E=5.0))}
    # the pool's projection first: that the map is flat is found after the pool was looked at
    projs = [Projection("map", "pool", SumPool2d((2, 2)), "excitatory", 1.0, 1.0),
             Projection("cam", "map", AllToAll(), "excitatory", 0.1, 1.0)]
    write_nir(Graph(pops, projs, 1.0, "flat"), tmp_path / "flat.nir")
    n = nir.read(tmp_path / "flat.nir").nodes
    assert list(n["map"].tau_mem.shape) == [16] and list(n["pool"].tau_mem.shape) == [4]
    w = n["w0_map_pool"]
    assert isinstance(w, nir.Linear)
    want = np.zeros((4, 16))
    for y in range(4):
        for x in range(4):
            want[(y // 2) * 2 + x // 2, y * 4 + x] = 1.0
    np.testing.assert_array_equal(w.weight, want)


def test_a_convolution_with_uneven_padding_is_a_dense_matrix(tmp_path):
    pops = {"cam": Population("cam", (3, 3), SpikeSource()),
            "map": Population("map", (3, 2), LIF(**CELL, tau_syn_E=5.0))}
    projs = [Projection("cam", "map", Conv2d(((1.0, 2.0), (3.0, 4.0)), padding=(1, 0, 0, 0)), "excitatory", 1.0, 1.0)]
    write_nir(Graph(pops, projs, 1.0, "pad"), tmp_path / "pad.nir")
    n = nir.read(tmp_path / "pad.nir").nodes
    w = n["w0_cam_map"]
    assert isinstance(w, nir.Linear) and w.weight.shape == (6, 9)
    # output (oy, ox) sums kernel[ky, kx] * cam[oy + ky - 1, ox + kx]; row -1 is padding
    want = np.zeros((6, 9))
    for oy in range(3):
        for ox in range(2):
            for ky in range(2):
                for kx in range(2):
                    y, x = oy + ky - 1, ox + kx
                    if 0 <= y < 3:
                        want[oy * 2 + ox, y * 3 + x] = (1.0, 2.0, 3.0, 4.0)[ky * 2 + kx]
    np.testing.assert_array_equal(w.weight, want)


def test_a_sum_pool_with_uneven_padding_is_a_dense_matrix(tmp_path):
    """3x4 padded by one row on top: 2x2 blocks over rows (-1, 0) and (1, 2)."""
    pops = {"cam": Population("cam", (3, 4), SpikeSource()),
            "pool": Population("pool", (2, 2), LIF(**CELL, tau_syn_E=5.0))}
    write_nir(Graph(pops, [Projection("cam", "pool", SumPool2d((2, 2), padding=(1, 0, 0, 0)), "excitatory", 1.0, 1.0)],
                    1.0, "pad"), tmp_path / "p.nir")
    w = nir.read(tmp_path / "p.nir").nodes["w0_cam_pool"]
    assert isinstance(w, nir.Linear)
    want = np.zeros((4, 12))
    for y in range(3):
        for x in range(4):
            want[((y + 1) // 2) * 2 + x // 2, y * 4 + x] = 1.0
    np.testing.assert_array_equal(w.weight, want)


def test_synapses_of_several_delays_split_into_one_matrix_per_delay(tmp_path):
    pops = {"a": Population("a", (3,), SpikeSource()), "b": Population("b", (2,), LIF(**CELL, tau_syn_E=5.0))}
    rows = ((0, 0, 1.0, 1.0), (1, 1, 2.0, 3.0), (2, 1, 0.5, 3.0), (2, 0, 0.25, 1.0))
    projs = [Projection("a", "b", FromList(rows), "inhibitory", 2.0, 1.0)]
    write_nir(Graph(pops, projs, 1.0, "delays"), tmp_path / "d.nir")
    g = nir.read(tmp_path / "d.nir")
    n = g.nodes
    assert n["w0_a_b_d1"].weight.tolist() == [[-2.0, 0.0, -0.5], [0.0, 0.0, 0.0]]
    assert n["w0_a_b_d3"].weight.tolist() == [[0.0, 0.0, 0.0], [0.0, -4.0, -1.0]]
    assert "w0_a_b_d1_delay" not in n and n["w0_a_b_d3_delay"].delay.tolist() == [0.002, 0.002]
    assert {("a", "w0_a_b_d1"), ("w0_a_b_d1", "b"), ("a", "w0_a_b_d3"), ("w0_a_b_d3", "w0_a_b_d3_delay"),
            ("w0_a_b_d3_delay", "b")} <= set(g.edges)
    assert meta(n["w0_a_b_d3"])["receptor"] == "inhibitory" and meta(n["w0_a_b_d3"])["delay"] == 1.0


def test_a_loop_to_the_end_gets_its_output_after_the_last_layer(tmp_path):
    """a -> b -> c -> d, and d back to b: every population feeds another; one Output, after d."""
    pops = {"a": Population("a", (2,), SpikeSource()),
            **{n: Population(n, (2,), LIF(**CELL, tau_syn_E=5.0, i_offset=0.5)) for n in "bcd"}}
    projs = [Projection("a", "b", OneToOne(), "excitatory", 1.0, 1.0),
             Projection("b", "c", OneToOne(), "excitatory", 1.0, 1.0),
             Projection("c", "d", OneToOne(), "excitatory", 1.0, 1.0),
             Projection("d", "b", OneToOne(), "inhibitory", 1.0, 1.0, recurrent=True)]
    write_nir(Graph(pops, projs, 1.0, "loop"), tmp_path / "loop.nir")
    g = nir.read(tmp_path / "loop.nir")
    assert [k for k, v in g.nodes.items() if isinstance(v, nir.Output)] == ["output"] and ("d", "output") in g.edges


def test_a_tde_is_a_subgraph_of_its_receptors_and_a_placeholder_cell(tmp_path):
    tde = TDE(**CELL, tau_syn_E=20.0, tau_syn_E2=5.0, tau_syn_I=10.0, scaling_factor=50.0)
    pops = {"a": Population("a", (3,), SpikeSource()), "t": Population("t", (3,), tde),
            "u": Population("u", (3,), tde)}
    projs = [Projection("a", "t", OneToOne(), "facilitation", 0.3, 1.0),
             Projection("a", "t", OneToOne(), "trigger", 0.2, 1.0),
             Projection("a", "t", OneToOne(), "inhibitory", 0.1, 1.0),
             Projection("a", "u", OneToOne(), "trigger", 0.2, 1.0),
             Projection("a", "u", OneToOne(), "facilitation", 0.3, 1.0)]
    with pytest.raises(NIRError) as e:
        write_nir(Graph(pops, projs, 1.0, "tde"), tmp_path / "no.nir")
    assert e.value.what == "NIR has no Time-Difference Encoder: population(s) t, u cannot be written as standard NIR"
    assert not (tmp_path / "no.nir").exists()
    with pytest.raises(NIRError) as e:
        write_nir(Graph(pops, projs, 1.0, "tde"), tmp_path / "no.nir", profile="norse", extensions=True)
    assert (e.value.what, e.value.fix) == ("norse has no TDE: population(s) t, u",
                                           "use --nir-profile exact --nir-extensions")
    write_nir(Graph(pops, projs, 1.0, "tde"), tmp_path / "tde.nir", extensions=True)
    g = nir.read(tmp_path / "tde.nir")
    t, u = g.nodes["t"], g.nodes["u"]
    assert isinstance(t, nir.NIRGraph) and set(t.nodes) == {"input", "receptors", "placeholder", "output"}
    # three receptors into t (facilitation, trigger, inhibitory: the last negative), two into u
    eye = np.eye(3)
    assert t.nodes["receptors"].weight.tolist() == np.hstack([eye, eye, -eye]).tolist()
    assert u.nodes["receptors"].weight.tolist() == np.hstack([eye, eye]).tolist()
    assert t.nodes["input"].input_type["input"].tolist() == [9] and u.nodes["input"].input_type["input"].tolist() == [6]
    assert meta(t)["receptors"] == ["facilitation", "trigger", "inhibitory"]
    assert meta(u)["receptors"] == ["facilitation", "trigger"]  # the cell's order, not the projections'
    assert (meta(t)["tau_syn_E2"], meta(t)["scaling_factor"], meta(t)["reset"]) == (5.0, 50.0, "value")
    # the placeholder is the cell a stock NIR reader runs: the LIF part in NIR's units (s, MOhm, mV)
    cell = t.nodes["placeholder"]
    assert isinstance(cell, nir.CubaLIF) and cell.tau_mem.tolist() == [0.01] * 3 and cell.tau_syn.tolist() == [0.02] * 3
    assert cell.r.tolist() == [40.0] * 3 and cell.v_threshold.tolist() == [-50.0] * 3 and cell.v_leak.tolist() == [-60.0] * 3
    # each projection writes into its receptor's block of the subgraph's input: trigger is rows 3..5 of t
    w = g.nodes["w1_a_t"].weight
    assert w.shape == (9, 3) and w[3:6].tolist() == (0.2 * eye).tolist() and not w[:3].any() and not w[6:].any()
    assert g.nodes["w2_a_t"].weight[6:].tolist() == (-0.1 * eye).tolist()
    assert g.nodes["w3_a_u"].weight[3:].tolist() == (0.2 * eye).tolist() and not g.nodes["w3_a_u"].weight[:3].any()


def test_what_nir_cannot_hold_is_refused_naming_the_population(tmp_path):
    pops = {"a": Population("a", (2,), SpikeSource()),
            "c": Population("c", (2,), CondLIF(**CELL))}
    with pytest.raises(NIRError) as e:
        write_nir(Graph(pops, [Projection("a", "c", AllToAll(), "excitatory", 0.01, 1.0)], 1.0, "cond"),
                  tmp_path / "c.nir")
    assert (e.value.what, e.value.fix) == ("population 'c': model CondLIF has no NIR node",
                                           "NIR holds LIF (CubaLIF) and DeltaLIF (LIF) populations")
    assert e.value.where.file == str(tmp_path / "c.nir")
    pops = {"a": Population("a", (2,), SpikeSource()),
            "b": Population("b", (2,), LIF(**CELL), initial={"v": [-60.0, -55.0]})}
    with pytest.raises(NIRError) as e:
        write_nir(Graph(pops, [Projection("a", "b", AllToAll(), "excitatory", 1.0, 1.0)], 1.0, "apart"),
                  tmp_path / "b.nir")
    assert e.value.what == "population 'b' starts its neurons at different v: NIR has no initial state"
    assert e.value.fix == "give the population one initial value (its model's v_init), or keep the network as YAML"
    assert not (tmp_path / "b.nir").exists() and not (tmp_path / "c.nir").exists()


@pytest.mark.parametrize("profile, time", [("snntorch", "one snnTorch step of 1e-4 s per IR step"),
                                           ("norse", "Norse's from_nir(dt=0.0005) steps with the IR")])
def test_a_per_step_profile_says_how_its_steps_map_to_time(tmp_path, profile, time):
    pops = {"a": Population("a", (2,), SpikeSource()),
            "b": Population("b", (2,), LIF(**CELL, tau_syn_E=5.0, tau_syn_I=5.0))}
    write_nir(Graph(pops, [Projection("a", "b", AllToAll(), "excitatory", 1.0, 0.5)], 0.5, "p"),
              tmp_path / "p.nir", profile=profile)
    m = meta(nir.read(tmp_path / "p.nir"))
    assert (m["profile"], m["time"], m["dt"]) == (profile, time, 0.5)


def test_a_tde_on_a_grid_merges_its_receptor_channels_with_a_convolution(tmp_path):
    """TDE pairs from a 4x4 map onto 3x3 by square 2x2 one-hot kernels: the TDE keeps its grid, its input is one
    channel per receptor, a plain convolution merges them, and each projection writes into its receptor's channel."""
    tde = TDE(**CELL, tau_syn_E=20.0, tau_syn_E2=5.0, tau_syn_I=10.0, scaling_factor=50.0)
    pops = {"src": Population("src", (4, 4), SpikeSource()), "t": Population("t", (3, 3), tde)}
    projs = [Projection("src", "t", Neighbour(dx=0, dy=0), "facilitation", 0.3, 1.0),
             Projection("src", "t", Neighbour(dx=1, dy=1), "trigger", 0.2, 1.0)]
    write_nir(Graph(pops, projs, 1.0, "tde_grid"), tmp_path / "t.nir", extensions=True)
    g = nir.read(tmp_path / "t.nir")
    t = g.nodes["t"]
    assert t.nodes["input"].input_type["input"].tolist() == [2, 3, 3]
    merge = t.nodes["receptors"]
    assert isinstance(merge, nir.Conv2d) and merge.weight.tolist() == [[[[1.0]], [[1.0]]]]
    assert (merge.stride.tolist(), merge.padding.tolist(), merge.dilation.tolist(), merge.groups) == ([1, 1], [0, 0],
                                                                                                        [1, 1], 1)
    assert merge.bias.tolist() == [0.0] and merge.input_shape.tolist() == [3, 3]
    for w in (g.nodes["w0_src_t"], g.nodes["w1_src_t"]):
        assert (w.dilation.tolist(), w.groups, w.bias.tolist()) == ([1, 1], 1, [0.0, 0.0])
    assert t.nodes["placeholder"].tau_mem.shape == (1, 3, 3) and t.nodes["output"].output_type["output"].tolist() == [1, 3, 3]
    fac, trig = g.nodes["w0_src_t"], g.nodes["w1_src_t"]
    assert fac.weight.shape == trig.weight.shape == (2, 1, 2, 2)
    assert fac.weight.tolist() == [[[[0.3, 0.0], [0.0, 0.0]]], [[[0.0, 0.0], [0.0, 0.0]]]]
    assert trig.weight.tolist() == [[[[0.0, 0.0], [0.0, 0.0]]], [[[0.0, 0.0], [0.0, 0.2]]]]


def test_a_channels_camera_keeps_its_channels_and_is_flattened_once_for_dense_projections(tmp_path):
    pops = {"cam": Population("cam", (2, 3, 4), SpikeSource("channels")),
            "a": Population("a", (2,), LIF(**CELL, tau_syn_E=5.0)), "b": Population("b", (3,), LIF(**CELL, tau_syn_E=5.0))}
    projs = [Projection("cam", "a", AllToAll(), "excitatory", 1.0, 1.0),
             Projection("cam", "b", AllToAll(), "excitatory", 1.0, 1.0)]
    write_nir(Graph(pops, projs, 1.0, "ch"), tmp_path / "ch.nir")
    g = nir.read(tmp_path / "ch.nir")
    assert g.nodes["cam"].input_type["input"].tolist() == [2, 3, 4]
    assert g.nodes["flatten_cam"].input_type["input"].tolist() == [2, 3, 4]
    assert [e for e in g.edges if e[0] == "cam"] == [("cam", "flatten_cam")]
    assert g.nodes["w0_cam_a"].weight.shape == (2, 24) and g.nodes["w1_cam_b"].weight.shape == (3, 24)


def test_each_population_node_says_its_reset_and_weight_scale(grid):
    for name in ("conv", "pool", "edge", "pair"):  # a current-based LIF: NIR weight = IR weight (nA)
        assert (meta(grid.nodes[name])["reset"], meta(grid.nodes[name])["weight_scale"]) == ("value", 1.0), name
    m = meta(grid.nodes["out"])  # a DeltaLIF: an IR weight is w / (cm x 1e-3 s) in NIR's units
    assert m["reset"] == "value" and m["weight_scale"] == pytest.approx(1 / 0.3e-3, rel=1e-12)
    assert (m["population"], m["shape"], m["model"]) == ("out", [5], "DeltaLIF")


def test_a_projection_without_synapses_is_a_zero_matrix_at_its_own_delay(tmp_path):
    """An empty FromList (dense) and an all-zero kernel (a convolution whose expansion holds no synapse)."""
    pops = {"a": Population("a", (3, 3), SpikeSource()), "b": Population("b", (2,), LIF(**CELL, tau_syn_E=5.0)),
            "c": Population("c", (3, 3), LIF(**CELL, tau_syn_E=5.0))}
    zeros = ((0.0, 0.0, 0.0),) * 3
    projs = [Projection("a", "b", FromList(()), "excitatory", 1.0, 3.0),
             Projection("a", "c", Conv2d(zeros, padding=(1, 1, 1, 1)), "excitatory", 1.0, 2.0)]
    write_nir(Graph(pops, projs, 0.5, "empty", metadata={"allow_unreached": True}), tmp_path / "e.nir")
    g = nir.read(tmp_path / "e.nir")
    n = g.nodes
    assert isinstance(n["w0_a_b"], nir.Linear) and n["w0_a_b"].weight.tolist() == [[0.0] * 9] * 2
    assert n["w0_a_b_delay"].delay.tolist() == [0.0025, 0.0025]  # 3 ms: 6 steps of 0.5 ms, 2.5 ms after the first
    assert isinstance(n["w1_a_c"], nir.Conv2d) and not n["w1_a_c"].weight.any()
    assert n["w1_a_c_delay"].delay.shape == (1, 3, 3) and set(n["w1_a_c_delay"].delay.ravel()) == {0.0015}


def test_the_exporters_refusals_name_the_file(tmp_path):
    path = tmp_path / "x.nir"
    pops = {"a": Population("a", (2,), SpikeSource()), "b": Population("b", (2,), LIF(**CELL, tau_syn_E=5.0))}
    graph = Graph(pops, [Projection("a", "b", AllToAll(), "excitatory", 1.0, 1.0)], 1.0, "x")
    with pytest.raises(NIRError) as e:
        write_nir(graph, path, profile="sinabs")
    assert (e.value.what, e.value.fix, e.value.where.file) == ("unknown NIR profile 'sinabs'",
                                                               "use --nir-profile exact or snntorch or norse", str(path))
    tde = {"a": Population("a", (2,), SpikeSource()), "t": Population("t", (2,), TDE(**CELL))}
    with pytest.raises(NIRError) as e:
        write_nir(Graph(tde, [Projection("a", "t", OneToOne(), "facilitation", 1.0, 1.0),
                              Projection("a", "t", OneToOne(), "trigger", 1.0, 1.0)], 1.0, "t"), path)
    assert e.value.where.file == str(path)
    assert e.value.fix == ("add --nir-extensions (a subgraph stock NIR reads, with the TDE in metadata) or remove "
                           "them")
    apart = {"a": Population("a", (2,), SpikeSource()),
             "b": Population("b", (2,), LIF(**CELL), initial={"v": [-60.0, -55.0]})}
    with pytest.raises(NIRError) as e:
        write_nir(Graph(apart, [Projection("a", "b", AllToAll(), "excitatory", 1.0, 1.0)], 1.0, "apart"), path)
    assert e.value.where.file == str(path)
    assert not path.exists()


def test_what_nir_itself_refuses_is_reported_with_its_first_line_and_nothing_is_published(tmp_path, monkeypatch):
    path = tmp_path / "x.nir"
    pops = {"a": Population("a", (2,), SpikeSource()), "b": Population("b", (2,), LIF(**CELL, tau_syn_E=5.0))}
    graph = Graph(pops, [Projection("a", "b", AllToAll(), "excitatory", 1.0, 1.0)], 1.0, "x")

    def refuses(*a, **k):
        raise ValueError("Type check failed for edge w0_a_b -> b\nshapes (2,) and (3,)")

    with monkeypatch.context() as m:
        m.setattr(nir, "NIRGraph", refuses)
        with pytest.raises(NIRError) as e:
            write_nir(graph, path)
    assert e.value.what == "NIR refused the graph: Type check failed for edge w0_a_b -> b"
    assert e.value.fix == "report this network: the exporter built inconsistent shapes"
    assert e.value.where.file == str(path)
    with monkeypatch.context() as m:
        m.setattr(nir, "read", lambda p: refuses())
        with pytest.raises(NIRError) as e:
            write_nir(graph, path)
    assert e.value.what == "the written file does not read back with nir.read: Type check failed for edge w0_a_b -> b"
    assert (e.value.fix, e.value.where.file) == ("report this network", str(path))
    assert list(tmp_path.iterdir()) == []  # neither the file nor its temporary is left
