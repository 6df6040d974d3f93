"""Structured connectors.

Each connector is a frozen dataclass that knows its structure (a kernel, a
pooling size, a neighbour offset, ...) and can ``expand`` to explicit COO
arrays. Backends may use the structure for speed; the expansion is the
ground truth that equivalence tests compare.

``expand(pre_shape, post_shape)`` returns an :class:`Expansion` of
``pre``/``post`` flat neuron indices (row-major, ``y * width + x``), a
dimensionless ``factor`` per synapse (the projection's weight multiplies it)
and, for :class:`FromList` only, per-synapse delays in ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from .errors import ConnectorError, GraphError, suggest


@dataclass(frozen=True)
class Expansion:
    pre: np.ndarray
    post: np.ndarray
    factor: np.ndarray
    delay: np.ndarray | None = None  # ms, per synapse; None: the projection's delay

    def __len__(self) -> int:
        return len(self.pre)


def _size(shape) -> int:
    return int(np.prod(shape))


def _pair(v, name: str) -> tuple[int, int]:
    if isinstance(v, int) and not isinstance(v, bool):
        return (v, v)
    if isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, int) for x in v):
        return (int(v[0]), int(v[1]))
    raise ConnectorError(f"{name} must be an integer or [rows, cols], got {v!r}",
                         fix=f"write {name}: 2 or {name}: [2, 2]")


def _padding(v) -> tuple[int, int, int, int]:
    """int | [rows, cols] | [top, bottom, left, right] -> (top, bottom, left, right)."""
    if isinstance(v, int) and not isinstance(v, bool):
        return (v, v, v, v)
    if isinstance(v, (list, tuple)) and all(isinstance(x, int) for x in v):
        if len(v) == 2:
            return (v[0], v[0], v[1], v[1])
        if len(v) == 4:
            return tuple(int(x) for x in v)
    raise ConnectorError(
        f"padding must be an integer, [rows, cols] or [top, bottom, left, right], got {v!r}",
        fix="write padding: 1 or padding: [1, 1, 1, 1]",
    )


def _grid(shape) -> tuple[int, int]:
    """Height and width of a 1-D or 2-D population shape."""
    if len(shape) == 1:
        return 1, shape[0]
    if len(shape) == 2:
        return shape[0], shape[1]
    raise ConnectorError(f"spatial connectors need a 1-D or 2-D population, got shape {list(shape)}")


def _fmt(shape) -> str:
    return "x".join(str(s) for s in shape)


class Connector:
    """Base: generic ``to_dict`` over the dataclass fields."""

    kind: ClassVar[str] = ""

    def check(self, pre_shape, post_shape) -> None:
        """Raise :class:`ConnectorError` when the shapes do not fit."""

    def expand(self, pre_shape, post_shape) -> Expansion:
        raise NotImplementedError

    def max_synapses(self, pre_shape, post_shape) -> int:
        """An upper bound on ``len(expand(...))``, computed without expanding (for the size limit)."""
        return _size(pre_shape) * _size(post_shape)

    def to_dict(self) -> dict:
        d = {"type": self.kind}
        for f in fields(self):
            d[f.name] = _plain(getattr(self, f.name))
        return d


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if hasattr(v, "to_dict"):
        return v.to_dict()
    return v


# --------------------------------------------------------------------------- kernels

@dataclass(frozen=True)
class GaussianKernel:
    """``G(x, y) = exp(-(x^2 + y^2) / (2 sigma^2))`` on a size x size grid
    centred on 0, normalised to sum 1 (the paper's filter-map kernel)."""

    size: int
    sigma: float

    def __post_init__(self):
        if not (isinstance(self.size, int) and self.size >= 1 and self.size % 2 == 1):
            raise ConnectorError(f"Gaussian kernel size must be an odd integer >= 1, got {self.size!r}",
                                 fix="use size: 3")
        if not self.sigma > 0:
            raise ConnectorError(f"Gaussian kernel sigma must be > 0, got {self.sigma!r}", fix="use sigma: 0.8")

    def array(self) -> np.ndarray:
        h = self.size // 2
        y, x = np.mgrid[-h:h + 1, -h:h + 1].astype(np.float64)
        g = np.exp(-(x**2 + y**2) / (2.0 * self.sigma**2))
        return g / g.sum()

    def to_dict(self) -> dict:
        return {"gaussian": {"size": self.size, "sigma": self.sigma}}


def make_kernel(spec):
    if isinstance(spec, dict):
        if set(spec) != {"gaussian"} or not isinstance(spec["gaussian"], dict):
            raise ConnectorError(f"unknown kernel {sorted(spec)}",
                                 fix="write kernel: {gaussian: {size: 3, sigma: 0.8}} or a list of rows")
        g = spec["gaussian"]
        extra = set(map(str, g)) - {"size", "sigma"}
        if extra:
            raise ConnectorError(f"unknown Gaussian kernel key {sorted(extra)[0]!r}", fix="known: size, sigma")
        size, sigma = g.get("size", 3), g.get("sigma", 1.0)
        if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= MAX_KERNEL:
            raise ConnectorError(f"Gaussian kernel size must be an integer 1..{MAX_KERNEL}, got {size!r}",
                                 fix="write size: 3")
        if not _finite_number(sigma) or sigma <= 0:
            raise ConnectorError(f"Gaussian kernel sigma must be a positive number, got {sigma!r}",
                                 fix="write sigma: 0.8")
        return GaussianKernel(size, float(sigma))
    if isinstance(spec, (list, tuple)) and spec and all(isinstance(r, (list, tuple)) for r in spec):
        if len(spec) > MAX_KERNEL or any(len(r) > MAX_KERNEL for r in spec):
            raise ConnectorError(f"a kernel has at most {MAX_KERNEL} rows and columns", fix="give a smaller kernel")
        if not all(_finite_number(x) for r in spec for x in r):
            raise ConnectorError("kernel entries must be finite numbers", fix="write kernel: [[0, 1, 0], [1, 1, 1]]")
        rows = tuple(tuple(float(x) for x in r) for r in spec)
        if len({len(r) for r in rows}) != 1:
            raise ConnectorError("kernel rows have different lengths", fix="give every row the same length")
        return rows
    raise ConnectorError(f"kernel must be a list of rows or {{gaussian: ...}}, got {spec!r}",
                         fix="write kernel: [[0, 1, 0], [1, 1, 1], [0, 1, 0]]")


MAX_KERNEL = 255  # rows or columns of a kernel


def _finite_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def kernel_array(kernel) -> np.ndarray:
    return kernel.array() if isinstance(kernel, GaussianKernel) else np.array(kernel, dtype=np.float64)


# --------------------------------------------------------------------------- spatial

def _window_output(n_in: int, pad0: int, pad1: int, k: int, s: int, axis: str, what: str) -> int:
    """Output length of a strided window along one axis, refusing inputs it does not tile."""
    padded = n_in + pad0 + pad1
    if padded < k:
        raise ConnectorError(f"{what}: padded input {axis} {padded} is smaller than the window {k}",
                             fix="add padding or use a smaller kernel")
    n_out = (padded - k) // s + 1
    if s > k:
        raise ConnectorError(f"{what}: stride {s} > window {k} skips input {axis}s",
                             fix=f"use a stride <= {k}")
    last_seen = (n_out - 1) * s + k - 1  # in padded coordinates
    if last_seen < pad0 + n_in - 1:
        lost = pad0 + n_in - 1 - last_seen
        need = s - (padded - k) % s
        raise ConnectorError(
            f"{what}: stride {s} does not tile the input {axis}s: the last {lost} input {axis}(s) "
            f"reach no output",
            fix=f"add {need} to the trailing padding of the {axis}s, or change the stride",
        )
    return n_out


@dataclass(frozen=True)
class Conv2d(Connector):
    """``post[o] = sum_k kernel[k] * pre[o*stride + k - pad]`` (cross-correlation).

    Padding is explicit, ``(top, bottom, left, right)``; padded cells are absent
    neurons. Output (oy, ox) is centred on input (oy*sy + kh//2 - top, ...)."""

    kernel: object  # tuple of rows, or GaussianKernel
    stride: tuple[int, int] = (1, 1)
    padding: tuple[int, int, int, int] = (0, 0, 0, 0)

    kind: ClassVar[str] = "Conv2d"

    def output_shape(self, pre_shape) -> tuple[int, int]:
        H, W = _grid(pre_shape)
        kh, kw = kernel_array(self.kernel).shape
        t, b, l, r = self.padding
        sy, sx = self.stride
        return (_window_output(H, t, b, kh, sy, "row", "Conv2d"),
                _window_output(W, l, r, kw, sx, "column", "Conv2d"))

    def check(self, pre_shape, post_shape):
        out = self.output_shape(pre_shape)
        if tuple(post_shape) != out:
            raise ConnectorError(
                f"Conv2d on {_fmt(pre_shape)} with kernel {kernel_array(self.kernel).shape[0]}, "
                f"stride {list(self.stride)}, padding {list(self.padding)} gives {_fmt(out)}, "
                f"but the target population is {_fmt(post_shape)}",
                fix=f"set the target shape to {list(out)} or change stride/padding",
            )

    def max_synapses(self, pre_shape, post_shape) -> int:
        return _size(post_shape) * int(np.prod(kernel_array(self.kernel).shape))

    def expand(self, pre_shape, post_shape):
        self.check(pre_shape, post_shape)
        H, W = _grid(pre_shape)
        Ho, Wo = post_shape
        k = kernel_array(self.kernel)
        kh, kw = k.shape
        t, _, l, _ = self.padding
        sy, sx = self.stride
        oy, ox, ky, kx = np.meshgrid(np.arange(Ho), np.arange(Wo), np.arange(kh), np.arange(kw), indexing="ij")
        iy = oy * sy + ky - t
        ix = ox * sx + kx - l
        w = k[ky, kx]
        ok = (iy >= 0) & (iy < H) & (ix >= 0) & (ix < W) & (w != 0)
        return Expansion((iy * W + ix)[ok].ravel(), (oy * Wo + ox)[ok].ravel(), w[ok].ravel())


@dataclass(frozen=True)
class SumPool2d(Connector):
    """Non-overlapping size x size blocks each converge on one post neuron
    (factor 1): the paper's receptive-field segmentation. Padding must make
    the padded input a whole number of blocks."""

    size: tuple[int, int]
    padding: tuple[int, int, int, int] = (0, 0, 0, 0)

    kind: ClassVar[str] = "SumPool2d"

    def output_shape(self, pre_shape):
        H, W = _grid(pre_shape)
        t, b, l, r = self.padding
        out = []
        for n, p0, p1, s, axis in ((H, t, b, self.size[0], "row"), (W, l, r, self.size[1], "column")):
            padded = n + p0 + p1
            if padded % s:
                need = s - padded % s
                raise ConnectorError(
                    f"SumPool2d: blocks of {s} do not tile {padded} padded input {axis}s",
                    fix=f"pad {need} more {axis}(s) (e.g. padding {p0 + need // 2} before and "
                        f"{p1 + need - need // 2} after) so the padded size is a multiple of {s}",
                )
            out.append(padded // s)
        return tuple(out)

    def check(self, pre_shape, post_shape):
        out = self.output_shape(pre_shape)
        if tuple(post_shape) != out:
            raise ConnectorError(
                f"SumPool2d of {list(self.size)} blocks with padding {list(self.padding)} on "
                f"{_fmt(pre_shape)} gives {_fmt(out)}, but the target population is {_fmt(post_shape)}",
                fix=f"set the target shape to {list(out)}",
            )

    def max_synapses(self, pre_shape, post_shape) -> int:
        return _size(pre_shape)  # blocks do not overlap: each input cell feeds one output

    def expand(self, pre_shape, post_shape):
        self.check(pre_shape, post_shape)
        H, W = _grid(pre_shape)
        t, _, l, _ = self.padding
        y, x = np.mgrid[0:H, 0:W]
        oy = (y + t) // self.size[0]
        ox = (x + l) // self.size[1]
        pre = (y * W + x).ravel()
        post = (oy * post_shape[1] + ox).ravel()
        return Expansion(pre, post, np.ones(len(pre)))


@dataclass(frozen=True)
class Neighbour(Connector):
    """TDE pairs: post cell (r, c) receives from pre cell (r + dy, c + dx).

    A TDE population over pairs of neighbouring cells is the pre grid shrunk
    by the pair's extent (1 row and/or column); its facilitation projection
    uses the offset of the cell the motion reaches first, its trigger
    projection the offset of the cell it reaches second. dx, dy are in
    0..(pre size - post size) along each axis."""

    dx: int = 0
    dy: int = 0

    kind: ClassVar[str] = "Neighbour"

    def check(self, pre_shape, post_shape):
        H, W = _grid(pre_shape)
        Ho, Wo = _grid(post_shape)
        sy, sx = H - Ho, W - Wo
        if sy < 0 or sx < 0:
            raise ConnectorError(
                f"Neighbour: target {_fmt(post_shape)} is larger than source {_fmt(pre_shape)}",
                fix="a pair population has one row and/or column fewer than its source grid",
            )
        if not (0 <= self.dy <= sy and 0 <= self.dx <= sx):
            raise ConnectorError(
                f"Neighbour offset dx={self.dx}, dy={self.dy} leaves the source grid: with source "
                f"{_fmt(pre_shape)} and target {_fmt(post_shape)}, dx must lie in 0..{sx} and dy in 0..{sy}",
                fix="use dx/dy of 0 or 1 and a target shape one smaller along the pair's axis",
            )

    def expand(self, pre_shape, post_shape):
        self.check(pre_shape, post_shape)
        _, W = _grid(pre_shape)
        Ho, Wo = _grid(post_shape)
        r, c = np.mgrid[0:Ho, 0:Wo]
        pre = ((r + self.dy) * W + (c + self.dx)).ravel()
        post = (r * Wo + c).ravel()
        return Expansion(pre, post, np.ones(len(pre)))


# --------------------------------------------------------------------------- dense

@dataclass(frozen=True)
class OneToOne(Connector):
    """pre i -> post i."""

    kind: ClassVar[str] = "OneToOne"

    def check(self, pre_shape, post_shape):
        if _size(pre_shape) != _size(post_shape):
            raise ConnectorError(
                f"OneToOne needs equal sizes, got {_size(pre_shape)} -> {_size(post_shape)}",
                fix="make both populations the same size or use another connector",
            )

    def max_synapses(self, pre_shape, post_shape) -> int:
        return _size(pre_shape)

    def expand(self, pre_shape, post_shape):
        self.check(pre_shape, post_shape)
        i = np.arange(_size(pre_shape))
        return Expansion(i, i.copy(), np.ones(len(i)))


@dataclass(frozen=True)
class AllToAll(Connector):
    """Every pre neuron -> every post neuron (factor 1)."""

    allow_self: bool = True

    kind: ClassVar[str] = "AllToAll"

    def expand(self, pre_shape, post_shape):
        pre, post = np.meshgrid(np.arange(_size(pre_shape)), np.arange(_size(post_shape)), indexing="ij")
        pre, post = pre.ravel(), post.ravel()
        if not self.allow_self:
            keep = pre != post
            pre, post = pre[keep], post[keep]
        return Expansion(pre, post, np.ones(len(pre)))


@dataclass(frozen=True)
class LateralInhibition(Connector):
    """Within one population: every neuron -> every other neuron (no self),
    factor 1; with an inhibitory receptor this is a winner-take-all."""

    kind: ClassVar[str] = "LateralInhibition"

    def check(self, pre_shape, post_shape):
        if tuple(pre_shape) != tuple(post_shape):
            raise ConnectorError("LateralInhibition connects a population to itself",
                                 fix="use the same population as pre and post")

    def expand(self, pre_shape, post_shape):
        self.check(pre_shape, post_shape)
        return AllToAll(allow_self=False).expand(pre_shape, post_shape)


@dataclass(frozen=True)
class PopulationToOne(Connector):
    """Every pre neuron -> post neuron ``target`` (factor 1): a DS population
    converging on its WTA unit."""

    target: int = 0

    kind: ClassVar[str] = "PopulationToOne"

    def check(self, pre_shape, post_shape):
        n = _size(post_shape)
        if not (0 <= self.target < n):
            raise ConnectorError(f"PopulationToOne target {self.target} is outside the {n} post neurons",
                                 fix=f"use a target in 0..{n - 1}")

    def max_synapses(self, pre_shape, post_shape) -> int:
        return _size(pre_shape)

    def expand(self, pre_shape, post_shape):
        self.check(pre_shape, post_shape)
        pre = np.arange(_size(pre_shape))
        return Expansion(pre, np.full(len(pre), self.target), np.ones(len(pre)))


def wrap_deg(a):
    """Angular difference mapped to [-180, 180)."""
    return (np.asarray(a, dtype=np.float64) + 180.0) % 360.0 - 180.0


def angular_weights(sigma_deg: float, n_directions: int = 8, n_readout: int = 36) -> np.ndarray:
    """The paper's w_ij, shape (n_directions, n_readout): Gaussian tuning of
    readout neuron j (phi_j = j*360/n_readout) to DS direction i
    (theta_i = i*360/n_directions), normalised over i for each j."""
    theta = np.arange(n_directions) * 360.0 / n_directions
    phi = np.arange(n_readout) * 360.0 / n_readout
    g = np.exp(-wrap_deg(theta[:, None] - phi[None, :]) ** 2 / (2.0 * sigma_deg**2))
    return g / g.sum(axis=0, keepdims=True)


@dataclass(frozen=True)
class GaussianAngular(Connector):
    """DS population i (preferred angle ``pre_angle_deg`` = theta_i) -> every
    readout neuron j with factor ``w_ij / N_i``: the paper's angular readout
    weight, divided evenly among the N_i connections of the population."""

    sigma_deg: float = 30.0
    pre_angle_deg: float = 0.0
    n_directions: int = 8

    kind: ClassVar[str] = "GaussianAngular"

    def __post_init__(self):
        if not (math.isfinite(self.sigma_deg) and self.sigma_deg > 0):
            raise ConnectorError(f"GaussianAngular sigma_deg must be a positive number, got {self.sigma_deg}",
                                 fix="use sigma_deg: 30")
        if not math.isfinite(self.pre_angle_deg):
            raise ConnectorError(f"GaussianAngular pre_angle_deg must be a number, got {self.pre_angle_deg}",
                                 fix="use pre_angle_deg: 45")
        if self.n_directions < 1 or self.n_directions > 3600:
            raise ConnectorError(f"GaussianAngular n_directions must be 1..3600, got {self.n_directions}",
                                 fix="use n_directions: 8")
        step = 360.0 / self.n_directions
        i = self.pre_angle_deg / step
        if abs(i - round(i)) > 1e-9:
            raise ConnectorError(
                f"GaussianAngular pre_angle_deg {self.pre_angle_deg} is not one of the "
                f"{self.n_directions} directions k*{step:g}",
                fix=f"use a multiple of {step:g}",
            )

    def expand(self, pre_shape, post_shape):
        n_pre, n_post = _size(pre_shape), _size(post_shape)
        i = int(round(self.pre_angle_deg / (360.0 / self.n_directions))) % self.n_directions
        w = angular_weights(self.sigma_deg, self.n_directions, n_post)[i] / n_pre
        pre, post = np.meshgrid(np.arange(n_pre), np.arange(n_post), indexing="ij")
        return Expansion(pre.ravel(), post.ravel(), np.broadcast_to(w, (n_pre, n_post)).ravel().copy())


@dataclass(frozen=True)
class FromList(Connector):
    """Explicit synapses: rows ``[pre, post]``, ``[pre, post, factor]`` or
    ``[pre, post, factor, delay_ms]``."""

    connections: tuple = ()

    kind: ClassVar[str] = "FromList"

    def _arrays(self):
        rows = self.connections
        widths = {len(r) for r in rows}
        if len(widths) > 1 or (widths and widths.pop() not in (2, 3, 4)):
            raise ConnectorError("FromList rows must all be [pre, post], [pre, post, w] or [pre, post, w, delay]",
                                 fix="give every row the same 2, 3 or 4 numbers")
        a = np.array(rows, dtype=np.float64).reshape(len(rows), -1) if rows else np.zeros((0, 2))
        return a

    def check(self, pre_shape, post_shape):
        a = self._arrays()
        if len(a) == 0:
            return
        n_pre, n_post = _size(pre_shape), _size(post_shape)
        for col, n, what in ((0, n_pre, "pre"), (1, n_post, "post")):
            bad = (a[:, col] < 0) | (a[:, col] >= n) | (a[:, col] != np.round(a[:, col]))
            if bad.any():
                k = int(np.argmax(bad))
                raise ConnectorError(f"FromList row {k}: {what} index {a[k, col]:g} is not in 0..{n - 1}",
                                     fix=f"use whole {what} indices below {n}")

    def max_synapses(self, pre_shape, post_shape) -> int:
        return len(self.connections)

    def expand(self, pre_shape, post_shape):
        self.check(pre_shape, post_shape)
        a = self._arrays()
        factor = a[:, 2] if a.shape[1] > 2 else np.ones(len(a))
        delay = a[:, 3] if a.shape[1] > 3 else None
        return Expansion(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), factor.copy(), delay)


@dataclass(frozen=True, eq=False)
class Sparse(Connector):
    """Explicit synapses held as arrays: ``pre``, ``post`` flat indices and a non-negative
    ``factor`` per synapse, optional per-synapse ``delay`` in ms. Imported weight matrices
    (NIR's Affine, Conv2d, pooling chains) become this. In YAML the arrays are inline lists
    or ``file: NAME.npz`` with ``key: K`` (arrays ``K.pre``, ``K.post``, ``K.factor``,
    ``K.delay``) beside the YAML file; ``dump`` writes the file form."""

    pre: np.ndarray
    post: np.ndarray
    factor: np.ndarray
    delay: np.ndarray | None = None

    kind: ClassVar[str] = "Sparse"

    def __post_init__(self):
        pre = np.asarray(self.pre)
        n = len(pre)
        for name in ("post", "factor") + (("delay",) if self.delay is not None else ()):
            if len(np.asarray(getattr(self, name))) != n:
                raise ConnectorError(f"Sparse: {name} has {len(np.asarray(getattr(self, name)))} entries, "
                                     f"pre has {n}", fix="give pre, post, factor (and delay) one entry per synapse")
        for name in ("pre", "post"):
            a = np.asarray(getattr(self, name))
            if n and (a.dtype.kind not in "iu" and not np.all(a == np.round(a))):
                raise ConnectorError(f"Sparse: {name} indices must be whole numbers", fix="use integer indices")
        f = np.asarray(self.factor, dtype=np.float64)
        if n and (not np.all(np.isfinite(f)) or (f < 0).any()):
            raise ConnectorError("Sparse: factors must be finite and >= 0 (the receptor gives the sign)",
                                 fix="split signed weights into an excitatory and an inhibitory projection")
        object.__setattr__(self, "pre", pre.astype(np.int64))
        object.__setattr__(self, "post", np.asarray(self.post).astype(np.int64))
        object.__setattr__(self, "factor", f)
        if self.delay is not None:
            object.__setattr__(self, "delay", np.asarray(self.delay, dtype=np.float64))

    def check(self, pre_shape, post_shape):
        for a, n, what in ((self.pre, _size(pre_shape), "pre"), (self.post, _size(post_shape), "post")):
            if len(a) and (a.min() < 0 or a.max() >= n):
                k = int(np.argmax((a < 0) | (a >= n)))
                raise ConnectorError(f"Sparse synapse {k}: {what} index {a[k]} is not in 0..{n - 1}",
                                     fix=f"the {what} population has {n} neurons")

    def max_synapses(self, pre_shape, post_shape) -> int:
        return len(self.pre)

    def expand(self, pre_shape, post_shape):
        self.check(pre_shape, post_shape)
        return Expansion(self.pre.copy(), self.post.copy(), self.factor.copy(),
                         None if self.delay is None else self.delay.copy())

    def to_dict(self) -> dict:
        d = {"type": self.kind, "pre": self.pre.tolist(), "post": self.post.tolist(),
             "factor": self.factor.tolist()}
        if self.delay is not None:
            d["delay"] = self.delay.tolist()
        return d


def _sparse_from_spec(args: dict, base) -> Sparse:
    from pathlib import Path

    if "file" in args:
        extra = set(args) - {"file", "key"}
        if extra:
            raise ConnectorError(f"Sparse with a file takes file and key only, not {sorted(extra)[0]!r}",
                                 fix="write connector: {type: Sparse, file: net.weights.npz, key: p0}")
        path = Path(args["file"])
        if not path.is_absolute() and base is not None:
            path = Path(base) / path
        key = str(args.get("key", ""))
        try:
            with np.load(path) as z:
                if f"{key}.pre" not in z:
                    raise ConnectorError(f"Sparse: {path} holds no arrays for key {key!r}",
                                         fix=f"keys there: {sorted({k.rsplit('.', 1)[0] for k in z.files})}")
                return Sparse(z[f"{key}.pre"], z[f"{key}.post"], z[f"{key}.factor"],
                              z[f"{key}.delay"] if f"{key}.delay" in z else None)
        except (OSError, ValueError) as e:
            raise ConnectorError(f"Sparse: cannot read weights file {path}: {e}",
                                 fix="dump the network again, or keep the .npz beside its YAML") from None
    for key in ("pre", "post", "factor"):
        if key not in args:
            raise ConnectorError(f"Sparse needs {key} (or file and key)",
                                 fix="write connector: {type: Sparse, pre: [...], post: [...], factor: [...]}")
    return Sparse(np.asarray(args["pre"]), np.asarray(args["post"]), np.asarray(args["factor"], dtype=float),
                  None if args.get("delay") is None else np.asarray(args["delay"], dtype=float))


CONNECTORS: dict[str, type] = {
    c.kind: c
    for c in (Conv2d, SumPool2d, Neighbour, PopulationToOne, AllToAll,
              GaussianAngular, LateralInhibition, OneToOne, FromList, Sparse)
}


def make_connector(spec: dict, base=None) -> Connector:
    """Build a connector from its YAML mapping ``{type: ..., **args}``; ``base`` is the folder
    relative file names (a Sparse connector's weights) are read from."""
    try:
        return _make_connector(spec, base)
    except (TypeError, ValueError, OverflowError, ZeroDivisionError) as e:  # a wrong type or value deep in a conversion
        if isinstance(e, GraphError):  # already the project's error (GraphError is a ValueError)
            raise
        kind = spec.get("type") if isinstance(spec, dict) else None
        raise ConnectorError(f"{kind if isinstance(kind, str) else 'connector'} arguments do not fit: "
                             f"{type(e).__name__}: {e}", fix="check each argument's type: numbers, "
                                                              "lists of numbers, names as text") from None


def _make_connector(spec, base) -> Connector:
    if not isinstance(spec, dict) or "type" not in spec:
        raise ConnectorError("a connector is a mapping with a 'type'",
                             fix="write connector: {type: OneToOne}")
    kind = spec["type"]
    if not isinstance(kind, str) or kind not in CONNECTORS:
        raise ConnectorError(f"unknown connector type {kind!r}", fix=suggest(kind, CONNECTORS))
    cls = CONNECTORS[kind]
    if cls is Sparse:
        return _sparse_from_spec({k: v for k, v in spec.items() if k != "type"}, base)
    names = [f.name for f in fields(cls)]
    args = {}
    for key, value in spec.items():
        if key == "type":
            continue
        if key not in names:
            raise ConnectorError(f"unknown {kind} argument {key!r}", fix=suggest(key, names) if names else
                                 f"{kind} takes no arguments")
        args[key] = value
    if cls is Conv2d:
        if "kernel" not in args:
            raise ConnectorError("Conv2d needs a kernel", fix="write kernel: {gaussian: {size: 3, sigma: 0.8}}")
        args["kernel"] = make_kernel(args["kernel"])
        args["stride"] = _pair(args.get("stride", 1), "stride")
        args["padding"] = _padding(args.get("padding", 0))
    elif cls is SumPool2d:
        if "size" not in args:
            raise ConnectorError("SumPool2d needs a size", fix="write size: 3")
        args["size"] = _pair(args["size"], "size")
        args["padding"] = _padding(args.get("padding", 0))
    elif cls is FromList:
        args["connections"] = tuple(tuple(r) for r in args.get("connections", ()))
    elif cls is GaussianAngular:
        for k in ("sigma_deg", "pre_angle_deg"):
            if k in args:
                args[k] = float(args[k])
    for key in ("dx", "dy", "target", "n_directions"):
        if key in args and not (isinstance(args[key], int) and not isinstance(args[key], bool)):
            raise ConnectorError(f"{kind} {key} must be an integer, got {args[key]!r}", fix=f"write {key}: 1")
    if cls is Conv2d and min(args["stride"]) < 1 or cls is SumPool2d and min(args["size"]) < 1:
        raise ConnectorError(f"{kind} stride/size must be >= 1", fix="use 1 or more")
    return cls(**args)
