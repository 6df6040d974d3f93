"""NIR's linear nodes as matrices (nir_io/layers.py), each against what torch's own operator computes for the same
node, and each refusal word for word. The importer composes these matrices along every path of a file, so a matrix
off by one pixel, a padding on the wrong side or a bias repeated the wrong way is a wrong import of every file
with that layer; the round-trip tests restore layers from the project's metadata and do not see it."""

from __future__ import annotations

import nir
import numpy as np
import pytest

from nir_io.conventions import NIRError
from nir_io.layers import LAYERS, layer, shape_of, size

torch = pytest.importorskip("torch")
F = torch.nn.functional
FILE = "net.nir"


def _apply(M, bias, x):
    y = M @ x.ravel()
    return y if bias is None else y + bias


def _raises(node, in_shape, name="n"):
    with pytest.raises(NIRError) as e:
        layer(node, name, in_shape, FILE)
    assert e.value.where.file == FILE
    return e.value.what, e.value.fix


CONVS = [  # (in C, H, W), (out, kh, kw), stride, padding, dilation
    ((2, 7, 6), (3, 3, 3), (1, 1), (1, 1), (1, 1)),
    ((1, 9, 8), (2, 3, 2), (2, 3), (0, 1), (1, 1)),  # strides that do not tile, padding on one axis
    ((2, 9, 9), (2, 2, 3), (1, 2), (2, 0), (2, 1)),  # dilation on one axis
    ((3, 5, 5), (1, 4, 4), (1, 1), "same", (1, 1)),  # an even kernel: torch pads 1 before, 2 after
    ((2, 6, 7), (2, 3, 2), (1, 1), "same", (2, 3)),
    ((1, 6, 8), (2, 3, 5), (1, 1), "same", (1, 1)),  # 4 columns of padding: 2 before, 2 after
    ((1, 7, 9), (1, 2, 4), (1, 1), "same", (1, 2)),  # 1 row (0 before) and 6 columns (3 before)
    ((2, 6, 7), (2, 3, 3), (1, 1), "valid", (1, 1)),
]


@pytest.mark.filterwarnings("ignore:Using padding='same'")  # torch's note on its own speed
@pytest.mark.parametrize("cin_hw, k, stride, padding, dilation", CONVS,
                         ids=[f"{c[3]}-s{c[2]}-d{c[4]}-{c[0]}" for c in CONVS])
def test_a_convolution_is_torchs_conv2d_for_every_stride_padding_and_dilation(cin_hw, k, stride, padding, dilation):
    rng = np.random.default_rng(sum(cin_hw) + sum(k))
    C, H, W = cin_hw
    w = rng.normal(size=(k[0], C, k[1], k[2]))
    b = rng.normal(size=k[0])
    node = nir.Conv2d((H, W), w, stride=stride, padding=padding, dilation=dilation, groups=1, bias=b)
    x = rng.normal(size=cin_hw)
    out_shape, M, bias, delays = layer(node, "c", cin_hw, FILE)
    want = F.conv2d(torch.from_numpy(x)[None], torch.from_numpy(w), torch.from_numpy(b), stride=stride,
                    padding=padding, dilation=dilation)[0].numpy()
    assert out_shape == want.shape and delays is None
    assert M.shape == (want.size, x.size)
    assert np.allclose(_apply(M, bias, x), want.ravel(), rtol=1e-12, atol=1e-12)


def test_a_convolution_given_a_flat_input_reads_it_through_the_nodes_own_input_shape():
    """A Conv2d after a Flatten (or fed straight from a flat layer) gets a 1-D shape: the node's input_shape
    says how to read it, and the channels come from the weight."""
    rng = np.random.default_rng(3)
    w = rng.normal(size=(2, 3, 2, 2))
    x = rng.normal(size=(3, 4, 5))
    node = nir.Conv2d((4, 5), w, stride=1, padding=0, dilation=1, groups=1, bias=np.zeros(2))
    out_shape, M, bias, _ = layer(node, "c", (60,), FILE)
    want = F.conv2d(torch.from_numpy(x)[None], torch.from_numpy(w))[0].numpy()
    assert out_shape == (2, 3, 4) and bias is None  # an all-zero bias adds nothing
    assert np.allclose(M @ x.ravel(), want.ravel(), rtol=1e-12)
    assert M.nnz == 2 * 3 * 4 * 3 * 4  # one entry per weight and output pixel: no padding, none zero
    what, _ = _raises(nir.Conv2d((4, 5), w, stride=1, padding=0, dilation=1, groups=1, bias=np.zeros(2)), (59,), "c")
    assert what == "node 'c' takes channels x height x width, but its input has shape [59]"


def test_a_convolution_on_a_two_dimensional_input_is_one_channel_and_zero_weights_make_no_synapses():
    w = np.zeros((1, 1, 3, 3))
    w[0, 0, 1, 1], w[0, 0, 0, 2] = 2.0, -1.0
    node = nir.Conv2d(None, w, stride=1, padding=1, dilation=1, groups=1, bias=np.array([0.5]))
    out_shape, M, bias, _ = layer(node, "c", (4, 4), FILE)
    assert out_shape == (1, 4, 4)
    # by hand: each output takes 2 x its own pixel and -1 x the one above and to the right (where it exists)
    assert M.nnz == 16 + 9
    x = np.arange(16.0).reshape(4, 4)
    want = 2 * x + 0.5
    want[1:, :-1] -= x[:-1, 1:]
    assert np.array_equal(_apply(M, bias, x), want.ravel())


POOLS = [  # kernel, stride (None: the kernel), padding (None: 0), (C, H, W)
    ((2, 2), None, None, (2, 6, 6)),
    ((3, 2), (2, 1), (1, 0), (1, 7, 5)),
    ((2, 3), (3, 2), (0, 1), (3, 8, 7)),
    ((3, 3), (1, 1), (1, 1), (1, 4, 4)),
]


@pytest.mark.parametrize("average", [True, False], ids=["avg", "sum"])
@pytest.mark.parametrize("kernel, stride, padding, chw", POOLS, ids=[f"k{p[0]}-s{p[1]}-p{p[2]}" for p in POOLS])
def test_pooling_is_torchs_pooling_with_padding_counted_as_zeros(kernel, stride, padding, chw, average):
    x = np.random.default_rng(5).normal(size=chw)
    cls = nir.AvgPool2d if average else nir.SumPool2d
    node = cls(kernel_size=np.array(kernel), stride=None if stride is None else np.array(stride),
               padding=None if padding is None else np.array(padding))
    out_shape, M, bias, delays = layer(node, "p", chw, FILE)
    avg = F.avg_pool2d(torch.from_numpy(x)[None], kernel, stride=stride or kernel, padding=padding or 0,
                       count_include_pad=True)[0].numpy()
    want = avg if average else avg * kernel[0] * kernel[1]
    assert out_shape == want.shape and bias is None and delays is None
    assert np.allclose(M @ x.ravel(), want.ravel(), rtol=1e-12, atol=1e-12)


def test_affine_is_w_x_plus_b_and_linear_ignores_no_bias_it_has_not():
    rng = np.random.default_rng(7)
    W, b, x = rng.normal(size=(4, 6)), rng.normal(size=4), rng.normal(size=(2, 3))
    shape, M, bias, delays = layer(nir.Affine(W, b), "a", (2, 3), FILE)
    assert shape == (4,) and delays is None
    assert np.allclose(_apply(M, bias, x), W @ x.ravel() + b, rtol=1e-12)
    assert layer(nir.Affine(W, np.zeros(4)), "a", (6,), FILE)[2] is None
    shape, M, bias, _ = layer(nir.Linear(W), "l", (6,), FILE)
    assert shape == (4,) and bias is None and np.allclose(M @ x.ravel(), W @ x.ravel(), rtol=1e-12)
    assert _raises(nir.Affine(W, b), (7,), "a") == (
        "node 'a': Affine takes 6 inputs, but its input has 7 (shape [7])",
        "the shapes of the layers do not chain: check the layer before it")
    assert _raises(nir.Linear(np.ones((2, 2, 2))), (2,), "l") == (
        "node 'l': weight must be a matrix (out, in), got shape [2, 2, 2]", "export a dense layer")


def test_scale_flatten_delay_and_identity_keep_the_values_in_order():
    x = np.arange(1.0, 7.0)
    s = np.array([1.0, -2.0, 0.5, 3.0, 0.0, 4.0])
    shape, M, bias, delays = layer(nir.Scale(s), "s", (2, 3), FILE)
    assert shape == (2, 3) and bias is None and delays is None and np.array_equal(M @ x, s * x)
    shape, M, _, _ = layer(nir.Scale(np.array([2.0])), "s", (3,), FILE)  # one factor for every value
    assert np.array_equal(M @ x[:3], 2 * x[:3])
    shape, M, _, _ = layer(nir.Flatten(input_type={"input": np.array([2, 3])}), "f", (2, 3), FILE)
    assert shape == (6,) and np.array_equal(M @ x, x)
    shape, M, _, delays = layer(nir.Delay(np.array([0.001, 0.002, 0.003])), "d", (3,), FILE)
    assert shape == (3,) and M is None and np.array_equal(delays, [0.001, 0.002, 0.003])
    identity = type("Identity", (), {})()  # a later nir's node type; this nir 1.0 has none, the table takes it
    for node in (identity, nir.Input(np.array([2, 3])), nir.Output(np.array([2, 3]))):
        shape, M, bias, delays = layer(node, "i", (2, 3), FILE)
        assert shape == (2, 3) and bias is None and delays is None and np.array_equal(M @ x, x)
    # a subgraph's boundary passes its input on, whatever its node is
    shape, M, _, _ = layer(nir.Affine(np.ones((1, 6)), np.zeros(1)), "g", (6,), FILE, passthrough=True)
    assert shape == (6,) and np.array_equal(M @ x, x)


def test_a_node_type_with_no_matrix_is_refused_with_the_types_that_have_one():
    what, fix = _raises(nir.Threshold(np.ones(3)), (3,), "t")
    assert what == ("node 't': type Threshold has no IR equivalent: the IR imports neurons (CubaLIF, LIF, IF) and "
                    "the linear nodes of the table LAYERS in nir_io/layers.py (Affine, Linear, Conv2d, "
                    "SumPool2d, AvgPool2d, Scale, Flatten, Delay, Identity)")
    assert fix == "use the node types docs/nir.md lists"
    assert set(LAYERS) == {"Affine", "Linear", "Conv2d", "SumPool2d", "AvgPool2d", "Scale", "Flatten", "Delay",
                           "Identity"}


def _conv(**kw):
    args = dict(input_shape=None, weight=np.ones((2, 1, 3, 3)), stride=1, padding=0, dilation=1, groups=1,
                bias=np.zeros(2))
    args.update(kw)
    node = nir.Conv2d(**{k: v for k, v in args.items() if k != "padding"}, padding=0)
    node.padding = args["padding"]  # nir's constructor turns what it can into pairs; a file gives it as stored
    return node


def test_each_convolution_refusal_names_the_node_and_what_to_do():
    assert _raises(_conv(weight=np.ones((2, 3, 3))), (1, 5, 5), "c") == (
        "node 'c': Conv2d weight must be (out, in, kh, kw), got shape [2, 3, 3]", "export a 2-D convolution")
    conv = _conv(weight=np.ones((2, 2, 3, 3)))
    conv.groups = np.array([2])
    assert _raises(conv, (2, 5, 5), "c") == (
        "node 'c': grouped convolution (groups=2) is not supported",
        "export it with groups=1 (a dense kernel with zeros), or as separate Conv2d nodes")
    conv.groups = None  # no groups field: one group
    assert layer(conv, "c", (2, 5, 5), FILE)[0] == (2, 3, 3)
    assert _raises(_conv(), (2, 5, 5), "c") == (
        "node 'c': Conv2d takes 1 input channels, but its input has 2 (shape [2, 5, 5])", "check the layer before it")
    assert _raises(_conv(stride=(2, 1), padding="same"), (1, 5, 5), "c") == (
        "node 'c': padding 'same' with stride [2, 1] is undefined (nir ignores the stride there)",
        "write the padding as numbers")
    assert _raises(_conv(stride=(1, 2), padding=b"same"), (1, 5, 5), "c")[0] == (
        "node 'c': padding 'same' with stride [1, 2] is undefined (nir ignores the stride there)")
    assert layer(_conv(padding=b"valid"), "c", (1, 5, 5), FILE)[0] == (2, 3, 3)  # h5py gives text as bytes
    assert _raises(_conv(padding="full"), (1, 5, 5), "c") == (
        "node 'c': unknown padding 'full'", "use numbers, 'same' or 'valid'")
    assert _raises(_conv(padding=np.array([1, 1, 0, 0])), (1, 5, 5), "c") == (
        "node 'c': padding [1, 1, 0, 0] has 4 entries; NIR's Conv2d and pooling take one or two (symmetric)",
        "write symmetric padding (ph, pw); nir 1.0.8 misreads a 4-element padding")
    assert _raises(_conv(), (1, 2, 5), "c") == (
        "node 'c': a Conv2d window of 3 does not fit an input of 2 (padding 0+0)",
        "check kernel size, padding and the input shape")
    assert layer(_conv(), "c", (1, 3, 5), FILE)[0] == (2, 1, 3)  # a window that just fits
    assert _raises(_conv(dilation=(2, 1)), (1, 4, 5), "c")[0] == (
        "node 'c': a Conv2d window of 3 does not fit an input of 4 (padding 0+0)")  # dilated: 5 rows needed
    assert layer(_conv(dilation=(2, 1)), "c", (1, 5, 5), FILE)[0] == (2, 1, 3)


@pytest.mark.parametrize("field, value, shown, lo", [
    ("stride", 0, "0", 1), ("stride", 1.5, "1.5", 1), ("stride", np.array([np.nan, 1.0]), "[nan, 1.0]", 1),
    ("dilation", "two", "'two'", 1), ("padding", -1, "-1", 0), ("stride", 2 ** 31 + 1, "2147483649", 1),
    ("stride", np.array([True, True]), "[True, True]", 1), ("dilation", np.array([1 + 2j]), "[(1+2j)]", 1),
    ("padding", np.array([1 + 0j, 0j]), "[(1+0j), 0j]", 0),
])
def test_sizes_that_are_not_whole_numbers_in_range_are_refused_with_the_value(field, value, shown, lo):
    conv = _conv()
    setattr(conv, field, value)
    assert _raises(conv, (1, 5, 5), "c") == (
        f"node 'c': {field} must be whole numbers >= {lo}, got {shown}",
        "re-export the graph; its shapes and sizes are not integers")


def test_a_padding_of_zero_and_a_stride_of_two_to_the_31_are_accepted():
    conv = _conv(padding=0)
    conv.stride = 2 ** 31  # the largest stride taken: one output row and column
    assert layer(conv, "c", (1, 5, 5), FILE)[0] == (2, 1, 1)


def test_pooling_refuses_a_window_that_does_not_fit_and_a_shape_that_is_not_an_image():
    pool = nir.SumPool2d(kernel_size=np.array([3, 3]), stride=np.array([1, 1]), padding=np.array([0, 0]))
    assert _raises(pool, (1, 2, 6), "p") == (
        "node 'p': a pooling window of 3 does not fit an input of 2 (padding 0+0)",
        "check kernel size, padding and the input shape")
    assert layer(pool, "p", (1, 3, 6), FILE)[0] == (1, 1, 4)
    assert _raises(pool, (12,), "p") == (
        "node 'p' takes channels x height x width, but its input has shape [12]", "check the shapes of the layers "
        "before it")
    assert _raises(pool, (1, 1, 3, 6), "p")[0] == (
        "node 'p' takes channels x height x width, but its input has shape [1, 1, 3, 6]")


def test_a_layer_that_would_make_more_connections_than_the_limit_is_refused_and_one_at_it_is_made(monkeypatch):
    """A 2-channel 3 x 3 convolution on 1 x 5 x 5 gives 2 x 1 x 3 x 3 x 3 x 3 = 162 candidate connections, counted
    before any is dropped at the border; pooling 2 x 2 on 2 x 4 x 4 gives 2 x 2 x 2 x 2 x 2 = 32."""
    monkeypatch.setenv("SNN_COMPILE_MAX_SYNAPSES", "162")
    assert layer(_conv(), "c", (1, 5, 5), FILE)[0] == (2, 3, 3)
    monkeypatch.setenv("SNN_COMPILE_MAX_SYNAPSES", "161")
    assert _raises(_conv(), (1, 5, 5), "c") == (
        "node 'c' would make 162 connections, more than the limit of 161",
        "if this size is meant, raise the limit: --max-synapses N or SNN_COMPILE_MAX_SYNAPSES=N")
    pool = nir.AvgPool2d(kernel_size=np.array([2, 2]), stride=np.array([2, 2]), padding=np.array([0, 0]))
    monkeypatch.setenv("SNN_COMPILE_MAX_SYNAPSES", "32")
    assert layer(pool, "p", (2, 4, 4), FILE)[0] == (2, 2, 2)
    monkeypatch.setenv("SNN_COMPILE_MAX_SYNAPSES", "31")
    assert _raises(pool, (2, 4, 4), "p")[0] == "node 'p' would make 32 connections, more than the limit of 31"


def test_a_shape_is_positive_whole_numbers_within_the_neuron_limit(monkeypatch):
    assert shape_of(np.array([2, 3, 4]), "x", FILE) == (2, 3, 4)
    assert shape_of(np.array(7.0), "x", FILE) == (7,) and shape_of(np.array([], int), "x", FILE) == ()  # a scalar
    monkeypatch.setenv("SNN_COMPILE_MAX_NEURONS", "24")
    assert shape_of([2, 3, 4], "x", FILE) == (2, 3, 4)
    monkeypatch.setenv("SNN_COMPILE_MAX_NEURONS", "23")
    with pytest.raises(NIRError) as e:
        shape_of([2, 3, 4], "x", FILE)
    assert (e.value.what, e.value.fix) == (
        "node 'x': shape [2, 3, 4] is 24 neurons, more than the limit of 23",
        "if this size is meant, raise the limit: --max-neurons N or SNN_COMPILE_MAX_NEURONS=N")
    assert shape_of(np.ones(63), "x", FILE) == (1,) * 63
    for bad, shown in (([2, 0], "[2, 0]"), ([2.5], "[2.5]"), ([1] * 64, "[" + ", ".join(["1"] * 64) + "]"), (list(range(1, 66)), "[" + ", ".join(map(str, range(1, 66)))
                                                                               + "]")):
        with pytest.raises(NIRError) as e:
            shape_of(np.array(bad), "x", FILE)
        assert e.value.what == f"node 'x': shape must be whole numbers >= 1, got {shown}"
    assert size(()) == 1 and size((2, 3)) == 6


def test_float32_nodes_give_float64_matrices_so_that_composed_layers_do_not_round_in_float32():
    """A framework that saves float32 weights (snnTorch, Sinabs) gives float32 arrays; the importer multiplies
    the matrices along a path, and two float32 matrices multiply in float32. Each layer's matrix is float64,
    so the product of two scales is float64(a) x float64(b), as by hand."""
    a = np.array([0.1, 0.3, 0.7], dtype=np.float32)
    b = np.array([0.3, 0.9, 1.1], dtype=np.float32)
    M1, M2 = (layer(nir.Scale(s), "s", (3,), FILE)[1] for s in (a, b))
    assert np.array_equal((M2 @ M1).diagonal(), a.astype(np.float64) * b.astype(np.float64))
    for node in (nir.Linear(a.reshape(3, 1)), nir.Affine(a.reshape(3, 1), b),
                 nir.Conv2d(None, a.reshape(3, 1, 1, 1), 1, 0, 1, 1, b)):
        shape, M, bias, _ = layer(node, "n", (1, 1, 1) if isinstance(node, nir.Conv2d) else (1,), FILE)
        assert (M @ M.T).dtype == np.float64 and np.array_equal((M @ M.T).diagonal(), a.astype(np.float64) ** 2)


def test_pooling_refuses_sizes_naming_its_node_and_file_on_either_axis():
    pool = nir.SumPool2d(kernel_size=np.array([2, 4]), stride=np.array([2, 2]), padding=np.array([0, 1]))
    assert layer(pool, "p", (1, 4, 2), FILE)[0] == (1, 2, 1)  # 2 columns, padded by 1 on each side, fit 4
    assert _raises(pool, (1, 4, 1), "p") == (
        "node 'p': a pooling window of 4 does not fit an input of 1 (padding 1+1)",
        "check kernel size, padding and the input shape")
    for field, value, what in (("stride", np.array([0, 1]), "stride must be whole numbers >= 1, got [0, 1]"),
                               ("kernel_size", np.array([2.5]), "kernel_size must be whole numbers >= 1, got [2.5]"),
                               ("padding", np.array([-1, 0]), "padding must be whole numbers >= 0, got [-1, 0]")):
        bad = nir.SumPool2d(kernel_size=np.array([2, 2]), stride=np.array([2, 2]), padding=np.array([0, 0]))
        setattr(bad, field, value)
        assert _raises(bad, (1, 4, 4), "p")[0] == f"node 'p': {what}"


def test_a_convolutions_bias_may_be_one_per_channel_one_for_all_or_one_per_output_neuron():
    """By hand on a 1 x 1 kernel of weight 1 over a 2 x 3 input (the output is the input, per channel): a bias of
    Cout values adds one per channel, of one value adds it everywhere, of Cout x Ho x Wo values one per neuron."""
    x = np.arange(6.0).reshape(1, 2, 3)
    w = np.ones((2, 1, 1, 1))
    per_neuron = np.arange(12.0) / 10
    for b, want in ((np.array([1.0, -2.0]), np.concatenate([x.ravel() + 1, x.ravel() - 2])),
                    (np.array([0.5]), np.concatenate([x.ravel(), x.ravel()]) + 0.5),
                    (per_neuron, np.concatenate([x.ravel(), x.ravel()]) + per_neuron)):
        shape, M, bias, _ = layer(nir.Conv2d((2, 3), w, 1, 0, 1, 1, b), "c", (1, 2, 3), FILE)
        assert shape == (2, 2, 3) and np.array_equal(_apply(M, bias, x), want)


def test_a_shape_a_pooling_or_convolution_cannot_take_is_refused_naming_the_node():
    pool = nir.SumPool2d(kernel_size=np.array([1, 1]), stride=np.array([1, 1]), padding=np.array([0, 0]))
    assert _raises(pool, (1, 0, 4), "p")[0] == "node 'p': shape must be whole numbers >= 1, got (1, 0, 4)"
    assert _raises(_conv(), (1, 2.5, 4), "c")[0] == "node 'c': shape must be whole numbers >= 1, got (1, 2.5, 4)"
