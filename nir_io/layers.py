"""NIR's linear nodes as sparse matrices: one function per node type, looked up in ``LAYERS``.

Each function takes ``(node, name, in_shape, file)`` and returns ``(out_shape, matrix, bias,
delays)`` for that input shape: ``matrix`` maps the flattened input (channels x height x
width, C order) onto the flattened output, ``bias`` is a constant added to the output or
None, and a ``Delay`` node alone gives per-element ``delays`` in seconds, with ``matrix``
None. The importer (:mod:`nir_io.reader`) composes them along every path between two neuron
nodes. A node type missing from ``LAYERS`` is not one the IR can import (:func:`unsupported`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from snn_graph import limits
from snn_graph.errors import Location

from .conventions import NEURON_TYPES, NIRError


def layer(node, name: str, in_shape: tuple, file, passthrough: bool = False):
    """The ``(out_shape, matrix, bias, delays)`` of one linear node. ``Input`` and ``Output`` nodes, and the
    boundaries of inlined subgraphs (``passthrough``), pass their input on."""
    t = type(node).__name__
    if passthrough or t in ("Input", "Output"):
        return identity(node, name, in_shape, file)
    if t not in LAYERS:
        raise unsupported(name, t, file)
    return LAYERS[t](node, name, in_shape, file)


def unsupported(name: str, t: str, file) -> NIRError:
    """The error for a node whose type is neither a neuron nor a linear map the IR can import."""
    return NIRError(f"node {name!r}: type {t} has no IR equivalent: the IR imports neurons ({', '.join(NEURON_TYPES)}) "
                    f"and the linear nodes of the table LAYERS in nir_io/layers.py ({', '.join(LAYERS)})",
                    Location(str(file)), "use the node types docs/nir.md lists")


# --------------------------------------------------------------------------- the layers

def affine(node, name, in_shape, file):
    """``W x + b``."""
    return _dense(node, name, in_shape, file, with_bias=True)


def linear(node, name, in_shape, file):
    """``W x``."""
    return _dense(node, name, in_shape, file, with_bias=False)


def conv2d(node, name, in_shape, file):
    """A 2-D convolution (cross-correlation, as PyTorch's), one matrix row per output neuron."""
    W = np.asarray(node.weight, dtype=np.float64)
    if W.ndim != 4:
        raise NIRError(f"node {name!r}: Conv2d weight must be (out, in, kh, kw), got shape {list(W.shape)}",
                       Location(file), "export a 2-D convolution")
    groups = int(np.asarray(node.groups).ravel()[0]) if node.groups is not None else 1
    if groups != 1:
        raise NIRError(f"node {name!r}: grouped convolution (groups={groups}) is not supported", Location(file),
                       "export it with groups=1 (a dense kernel with zeros), or as separate Conv2d nodes")
    Cout, Cin, kh, kw = W.shape
    hw = np.atleast_1d(np.asarray(node.input_shape)).tolist() if getattr(node, "input_shape", None) is not None \
        else None
    C, H, Wd = _chw(in_shape, name, file, Cin, hw)
    if C != Cin:
        raise NIRError(f"node {name!r}: Conv2d takes {Cin} input channels, but its input has {C} "
                       f"(shape {list(in_shape)})", Location(file), "check the layer before it")
    sy, sx = _pair(node.stride, "stride", name, file)
    dy, dx = _pair(node.dilation, "dilation", name, file)
    pad = node.padding
    if isinstance(pad, (str, bytes)):
        pad = pad.decode() if isinstance(pad, bytes) else pad
        if pad == "valid":
            pt = pb = pl = pr = 0
        elif pad == "same":
            if (sy, sx) != (1, 1):
                raise NIRError(f"node {name!r}: padding 'same' with stride {[sy, sx]} is undefined (nir ignores the "
                               f"stride there)", Location(file), "write the padding as numbers")
            ty, tx = dy * (kh - 1), dx * (kw - 1)
            pt, pb, pl, pr = ty // 2, ty - ty // 2, tx // 2, tx - tx // 2
        else:
            raise NIRError(f"node {name!r}: unknown padding {pad!r}", Location(file), "use numbers, 'same' or 'valid'")
    else:
        ph, pw = _pair(pad, "padding", name, file)
        pt = pb = ph
        pl = pr = pw
    Ho = _window(H, kh, sy, pt, pb, dy, "Conv2d", name, file)
    Wo = _window(Wd, kw, sx, pl, pr, dx, "Conv2d", name, file)
    _matrix_limit(Cout * Cin * kh * kw * Ho * Wo, name, file)
    co, ci, ky, kx, oy, ox = np.meshgrid(np.arange(Cout), np.arange(Cin), np.arange(kh), np.arange(kw),
                                         np.arange(Ho), np.arange(Wo), indexing="ij", sparse=True)
    iy = oy * sy + ky * dy - pt
    ix = ox * sx + kx * dx - pl
    w = np.broadcast_to(W[co, ci, ky, kx], np.broadcast_shapes(co.shape, ci.shape, ky.shape, kx.shape, oy.shape,
                                                                ox.shape))
    ok = (iy >= 0) & (iy < H) & (ix >= 0) & (ix < Wd) & (w != 0)
    rows = np.broadcast_to((co * Ho + oy) * Wo + ox, ok.shape)[ok]
    cols = np.broadcast_to((ci * H + iy) * Wd + ix, ok.shape)[ok]
    M = sp.csr_matrix((w[ok], (rows, cols)), shape=(Cout * Ho * Wo, C * H * Wd))
    bias = None
    if getattr(node, "bias", None) is not None and np.any(np.asarray(node.bias) != 0):
        b = np.asarray(node.bias, dtype=np.float64).ravel()
        bias = np.repeat(b, Ho * Wo) if b.size == Cout else np.broadcast_to(b, (Cout * Ho * Wo,)).copy()
    return (Cout, Ho, Wo), M, bias, None


def sum_pool2d(node, name, in_shape, file):
    """The sum over each window, per channel."""
    return _pool(node, name, in_shape, file, average=False)


def avg_pool2d(node, name, in_shape, file):
    """The mean over each window, per channel (padding counted as zeros)."""
    return _pool(node, name, in_shape, file, average=True)


def scale(node, name, in_shape, file):
    """``s * x``, element-wise."""
    s = np.broadcast_to(np.asarray(node.scale, dtype=np.float64).ravel(), (size(in_shape),))
    return tuple(in_shape), sp.diags(s, format="csr"), None, None


def flatten(node, name, in_shape, file):
    """The same values as one axis."""
    n = size(in_shape)
    return (n,), sp.identity(n, format="csr"), None, None


def delay(node, name, in_shape, file):
    """Each value ``delay`` seconds later: no matrix, per-element delays."""
    d = np.broadcast_to(np.asarray(node.delay, dtype=np.float64).ravel(), (size(in_shape),))
    return tuple(in_shape), None, None, d


def identity(node, name, in_shape, file):
    """The input, unchanged."""
    return tuple(in_shape), sp.identity(size(in_shape), format="csr"), None, None


#: NIR node type -> the function giving its matrix
LAYERS = {
    "Affine": affine,
    "Linear": linear,
    "Conv2d": conv2d,
    "SumPool2d": sum_pool2d,
    "AvgPool2d": avg_pool2d,
    "Scale": scale,
    "Flatten": flatten,
    "Delay": delay,
    "Identity": identity,
}


# --------------------------------------------------------------------------- their parts

def _dense(node, name, in_shape, file, with_bias: bool):
    W = np.asarray(node.weight, dtype=np.float64)
    if W.ndim != 2:
        raise NIRError(f"node {name!r}: weight must be a matrix (out, in), got shape {list(W.shape)}", Location(file),
                       "export a dense layer")
    if W.shape[1] != size(in_shape):
        raise NIRError(f"node {name!r}: {type(node).__name__} takes {W.shape[1]} inputs, but its input has "
                       f"{size(in_shape)} (shape {list(in_shape)})", Location(file),
                       "the shapes of the layers do not chain: check the layer before it")
    bias = None
    if with_bias and getattr(node, "bias", None) is not None and np.any(np.asarray(node.bias) != 0):
        bias = np.broadcast_to(np.asarray(node.bias, dtype=np.float64).ravel(), (W.shape[0],)).copy()
    return (W.shape[0],), sp.csr_matrix(W), bias, None


def _pool(node, name, in_shape, file, average: bool):
    C, H, Wd = _chw(in_shape, name, file)
    kh, kw = _pair(node.kernel_size, "kernel_size", name, file)
    sy, sx = _pair(node.stride if node.stride is not None else node.kernel_size, "stride", name, file)
    ph, pw = _pair(node.padding if node.padding is not None else 0, "padding", name, file)
    Ho = _window(H, kh, sy, ph, ph, 1, "pooling", name, file)
    Wo = _window(Wd, kw, sx, pw, pw, 1, "pooling", name, file)
    _matrix_limit(C * kh * kw * Ho * Wo, name, file)
    c, ky, kx, oy, ox = np.meshgrid(np.arange(C), np.arange(kh), np.arange(kw), np.arange(Ho), np.arange(Wo),
                                    indexing="ij", sparse=True)
    iy = oy * sy + ky - ph
    ix = ox * sx + kx - pw
    shape = np.broadcast_shapes(c.shape, ky.shape, kx.shape, oy.shape, ox.shape)
    ok = np.broadcast_to((iy >= 0) & (iy < H) & (ix >= 0) & (ix < Wd), shape)
    rows = np.broadcast_to((c * Ho + oy) * Wo + ox, shape)[ok]
    cols = np.broadcast_to((c * H + iy) * Wd + ix, shape)[ok]
    w = np.full(len(rows), 1.0 / (kh * kw) if average else 1.0)
    return (C, Ho, Wo), sp.csr_matrix((w, (rows, cols)), shape=(C * Ho * Wo, C * H * Wd)), None, None


def _ints(v, what: str, node: str, file, lo: int) -> list[int]:
    """Whole numbers >= ``lo`` from a NIR field, refused clearly when they are not (NaN, text, 1e30, a
    boolean, a complex number)."""
    try:
        a = np.atleast_1d(np.asarray(v)).ravel()
        real = np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)
        ok = a.size < 64 and real and np.all(np.isfinite(a)) and np.all(a == np.round(a))
    except (TypeError, ValueError):
        ok = False
    if not ok or np.any(a < lo) or np.any(np.abs(a) > 2 ** 31):
        shown = v.tolist() if hasattr(v, "tolist") else v
        raise NIRError(f"node {node!r}: {what} must be whole numbers >= {lo}, got {shown!r}", Location(file),
                       "re-export the graph; its shapes and sizes are not integers")
    return [int(x) for x in a]


def shape_of(v, node: str, file) -> tuple[int, ...]:
    """A layer's shape: positive whole numbers, within the neuron limit."""
    shape = tuple(_ints(v, "shape", node, file, lo=1))
    n = int(np.prod(shape, dtype=object))  # 1 for a scalar's ()
    if limits.over("neurons", n):
        raise NIRError(f"node {node!r}: shape {list(shape)} is {n:,} neurons, more than the limit of "
                       f"{limits.limit('neurons'):,}", Location(file), limits.how_to_raise("neurons"))
    return shape


def size(shape) -> int:
    """How many values a shape holds (one for a scalar's ``()``)."""
    return int(np.prod(shape)) if len(shape) else 1


def _matrix_limit(n: int, node: str, file) -> None:
    if limits.over("synapses", n):
        raise NIRError(f"node {node!r} would make {n:,} connections, more than the limit of "
                       f"{limits.limit('synapses'):,}", Location(file), limits.how_to_raise("synapses"))


def _pair(v, name: str, node: str, file):
    a = np.asarray(_ints(v, name, node, file, lo=0 if name == "padding" else 1), dtype=np.int64)
    if a.size == 1:
        return int(a[0]), int(a[0])
    if a.size == 2:
        return int(a[0]), int(a[1])
    raise NIRError(f"node {node!r}: {name} {a.tolist()} has {a.size} entries; NIR's Conv2d and pooling take one or "
                   f"two (symmetric)", Location(file),
                   "write symmetric padding (ph, pw); nir 1.0.8 misreads a 4-element padding")


def _chw(shape, node: str, file, need_c=None, hw=None):
    shape = shape_of(shape, node, file)
    if len(shape) == 3:
        return shape
    if len(shape) == 2:
        return (1,) + shape
    if hw is not None and need_c is not None and len(shape) == 1 and shape[0] == need_c * hw[0] * hw[1]:
        return (need_c, int(hw[0]), int(hw[1]))
    raise NIRError(f"node {node!r} takes channels x height x width, but its input has shape {list(shape)}",
                   Location(file), "check the shapes of the layers before it")


def _window(n, k, s, p0, p1, d, what, node, file):
    out = (n + p0 + p1 - d * (k - 1) - 1) // s + 1
    if out < 1:
        raise NIRError(f"node {node!r}: a {what} window of {k} does not fit an input of {n} (padding {p0}+{p1})",
                       Location(file), "check kernel size, padding and the input shape")
    return out
