"""sPyNNaker's KernelConnector and PoolDenseConnector, as the front end offers them: each expanded to its
connections (the IR's Sparse), the same ones the board makes (PoolDenseConnector: its class's docstring).

KernelConnector: a convolution of a 2-D pre population onto a 2-D post population.

Post neuron (r', c') (row-major, ``r' = idx // post_width``) sits at ``post_start + (r', c') * post_step``
in the common coordinates, which the pre sampling maps to ``((x - pre_start - 1) // pre_step) + 1`` per
axis; the pre neuron (r, c), if ``(r - pre_start) % pre_step == 0`` on both axes, connects through the kernel
entry ``(hh - dr, hw - dc)`` (``hh, hw`` half the kernel's height and width, ``dr, dc`` the mapped post
coordinates minus (r, c)) where that entry lies in the kernel, with its weight and delay (the synapse's
where no kernel is given). The mapping is computed in sPyNNaker's unsigned 32-bit arithmetic, wrap included,
so that the connections are the board's (tests/test_pynn.py compares them with sPyNNaker's own).
"""

from __future__ import annotations

import numpy as np
from pyNN.connectors import Connector

from .errors import PyNNError, Refused


def _pair(v, what: str, default=None) -> tuple[int, int]:
    if v is None:
        return default
    if len(v) != 2:
        raise PyNNError(f"KernelConnector {what} must be (rows, columns), got {v!r}", fix=f"give {what}=(h, w)")
    return int(v[0]), int(v[1])


def _u32_map(x: np.ndarray, start: int, step: int) -> np.ndarray:
    """``((x - start - 1) // step) + 1`` in sPyNNaker's unsigned 32-bit arithmetic (its post coordinates are
    uint32, so a coordinate below ``start + 1`` wraps: with a step above 1 such posts connect nowhere), as int64."""
    u = np.uint32
    with np.errstate(over="ignore"):
        return ((x.astype(u) - u(start) - u(1)) // u(step) + u(1)).astype(np.int64)


class KernelConnector(Connector):
    """sPyNNaker's ``KernelConnector(shape_pre, shape_post, shape_kernel, weight_kernel, delay_kernel,
    shape_common, pre_sample_steps_in_post, pre_start_coords_in_post, post_sample_steps_in_pre,
    post_start_coords_in_pre)``; shapes are (height, width)."""

    parameter_names = ("shape_pre", "shape_post", "shape_kernel")

    def __init__(self, shape_pre, shape_post, shape_kernel, weight_kernel=None, delay_kernel=None,
                 shape_common=None, pre_sample_steps_in_post=None, pre_start_coords_in_post=None,
                 post_sample_steps_in_pre=None, post_start_coords_in_pre=None, safe=True, space=None,
                 verbose=False, callback=None):
        super().__init__(safe=safe, callback=callback)
        self.shape_pre, self.shape_post = _pair(shape_pre, "shape_pre"), _pair(shape_post, "shape_post")
        self.shape_kernel = _pair(shape_kernel, "shape_kernel")
        self.pre_step = _pair(pre_sample_steps_in_post, "pre_sample_steps_in_post", (1, 1))
        self.pre_start = _pair(pre_start_coords_in_post, "pre_start_coords_in_post", (0, 0))
        self.post_step = _pair(post_sample_steps_in_pre, "post_sample_steps_in_pre", (1, 1))
        self.post_start = _pair(post_start_coords_in_pre, "post_start_coords_in_pre", (0, 0))
        self.weights = self._kernel(weight_kernel, "weight_kernel")
        self.delays = self._kernel(delay_kernel, "delay_kernel")

    def _kernel(self, values, what: str):
        if values is None:
            return None
        a = np.asarray(values, dtype=np.float64)
        if a.ndim == 0:
            return np.full(self.shape_kernel, float(a))
        if a.shape != self.shape_kernel:
            raise PyNNError(f"KernelConnector {what} has shape {a.shape}, the kernel {self.shape_kernel}",
                            fix=f"give {what} one value per kernel entry")
        return a

    def connections(self):
        """(pre, post, kernel row, kernel column) of every connection, by pre then post neuron."""
        (ph, pw), (qh, qw), (kh, kw) = self.shape_pre, self.shape_post, self.shape_kernel
        post = np.arange(qh * qw)
        rows = self.post_start[0] + (post // qw) * self.post_step[0]  # in the common coordinates
        cols = self.post_start[1] + (post % qw) * self.post_step[1]
        pap_r, pap_c = (_u32_map(x, start, step) for x, start, step in
                        ((rows, self.pre_start[0], self.pre_step[0]), (cols, self.pre_start[1], self.pre_step[1])))
        kr, kc = np.meshgrid(np.arange(kh), np.arange(kw), indexing="ij")
        # the kernel entry hh - (pap - pre) lies in the kernel: pre = pap - hh + entry, modulo 2**32 as sPyNNaker's
        # unsigned coordinates wrap
        pre_r = (pap_r[:, None] - (kh // 2 - kr.ravel())[None, :]) % (1 << 32)
        pre_c = (pap_c[:, None] - (kw // 2 - kc.ravel())[None, :]) % (1 << 32)
        ok = (pre_r < ph) & (pre_c < pw) & \
            ((pre_r - self.pre_start[0]) % self.pre_step[0] == 0) & ((pre_c - self.pre_start[1]) % self.pre_step[1] == 0)
        q, k = np.nonzero(ok)
        pre = pre_r[q, k] * pw + pre_c[q, k]
        order = np.lexsort((q, pre))
        return pre[order], q[order], kr.ravel()[k[order]], kc.ravel()[k[order]]

    def connect(self, projection):
        (ph, pw), (qh, qw) = self.shape_pre, self.shape_post
        if projection.pre.size != ph * pw or projection.post.size != qh * qw:
            raise PyNNError(f"KernelConnector: shape_pre {self.shape_pre} and shape_post {self.shape_post} are "
                            f"{ph * pw} and {qh * qw} neurons; the projection joins {projection.pre.size} and "
                            f"{projection.post.size}", fix="give the populations' own (height, width)")
        pre, post, kr, kc = self.connections()
        space = projection.synapse_type.parameter_space
        out = {}
        for name, kernel in (("weight", self.weights), ("delay", self.delays)):
            if kernel is not None:
                out[name] = kernel[kr, kc]
                continue
            value = space[name].base_value
            if not isinstance(value, (int, float, np.number)):
                raise Refused(f"KernelConnector without a {name}_kernel and a synapse {name} of "
                              f"{type(value).__name__}", fix=f"give {name}_kernel, or a plain {name}")
            out[name] = np.full(len(pre), float(value))
        projection._connect_arrays(pre, post, out["weight"], out["delay"])


def _per_dimension(v, what: str):
    """sPyNNaker's pool_shape / pool_stride: one int for both dimensions, or two."""
    if v is None:
        return None
    a = np.atleast_1d(np.asarray(v))
    if a.size == 1:
        a = np.repeat(a, 2)
    if a.shape != (2,) or not np.all(a == np.round(a)) or not np.all(a >= 1):
        raise PyNNError(f"PoolDenseConnector {what} must be a whole number >= 1 or two of them, got {v!r}",
                        fix=f"give {what}=2 or {what}=(2, 2)")
    return a.astype(np.int64)


class PoolDenseConnector(Connector):
    """sPyNNaker's ``PoolDenseConnector(weights, pool_shape=None, pool_stride=None,
    positive_receptor_type="excitatory", negative_receptor_type="inhibitory")``: average pooling of a 2-D pre
    population, then every pooled position to every post neuron; expanded to its connections (the IR's Sparse)
    as the board computes them (``local_only_pool_dense_impl.c`` with the host code of sPyNNaker 7.4.1).

    - The pre population is 2-D (``structure=Grid2D``); its shape is ``Grid2D.calculate_size`` (d0, d1), and
      pre neuron ``i`` sits at ``(i % d0, i // d0)`` (sPyNNaker's raster order: dimension 0 varies fastest).
    - Pooling is by the stride (``pool_shape`` where no stride is given): pooled coordinate ``c // stride``
      per dimension, the pooled shape ``(d0 // s0, d1 // s1)``; a pre neuron beyond it reaches nothing.
      Without ``pool_shape`` nothing is pooled (a pool of 1 x 1); a stride without a shape is refused (the
      board would divide the coordinates of an unpooled table).
    - ``weights``: one number, a RandomDistribution (its ``next`` draws every weight at once), or one per
      (pooled position, post neuron): flattened, row ``k = p0 + p1 * P0`` of ``n_post`` (the board's index).
      Each is divided by the pool's area (``pool_shape``'s product).
    - A positive weight acts on ``positive_receptor_type``, a negative one, as its magnitude, on
      ``negative_receptor_type``; zero weights make no connection. The delay is the synapse's, one number.
    """

    parameter_names = ("pool_shape", "pool_stride")

    def __init__(self, weights, pool_shape=None, pool_stride=None, positive_receptor_type="excitatory",
                 negative_receptor_type="inhibitory", safe=True, verbose=False, callback=None):
        super().__init__(safe=safe, callback=callback)
        if pool_shape is None and pool_stride is not None:
            raise PyNNError("PoolDenseConnector: a pool_stride without a pool_shape",
                            fix="give pool_shape too, or neither")
        self.weights = weights
        self.pool_shape = _per_dimension(1 if pool_shape is None else pool_shape, "pool_shape")
        self.pool_stride = _per_dimension(pool_shape if pool_stride is None else pool_stride, "pool_stride") \
            if pool_shape is not None else self.pool_shape
        self.positive_receptor_type, self.negative_receptor_type = positive_receptor_type, negative_receptor_type

    def pre_shape(self, pre) -> tuple[int, int]:
        from pyNN.space import Grid2D
        structure = getattr(pre, "structure", None)
        if not isinstance(structure, Grid2D) or not hasattr(pre, "_ir_name"):
            raise PyNNError("PoolDenseConnector: the pre population must be 2-D, a Population with a Grid2D "
                            "structure (sPyNNaker's rule)", fix="create it with structure=sim.Grid2D(aspect_ratio)")
        try:
            d0, d1 = structure.calculate_size(pre.size)
        except Exception:
            raise PyNNError(f"PoolDenseConnector: {pre.size} neurons do not make a Grid2D of aspect ratio "
                            f"{structure.aspect_ratio}", fix="give a size and aspect ratio that fit") from None
        return int(d0), int(d1)

    def pooled_shape(self, shape) -> tuple[int, int]:
        return tuple(int(d) // int(s) for d, s in zip(shape, self.pool_stride))

    def table(self, n_pooled: int, n_post: int) -> np.ndarray:
        """The weights, (pooled position k, post neuron), before the division by the area."""
        from pyNN.random import RandomDistribution
        n = n_pooled * n_post
        w = self.weights
        if isinstance(w, RandomDistribution):
            values = np.asarray(w.next(n), dtype=np.float64).reshape(-1)
        else:
            values = np.asarray(w, dtype=np.float64)
            if values.ndim == 0:
                values = np.full(n, float(values))
            elif values.size != n:
                raise PyNNError(f"PoolDenseConnector: {values.size} weights; this pre and post need "
                                f"{n_pooled} pooled positions x {n_post} post neurons = {n}",
                                fix="give one weight per pooled position and post neuron")
        return values.reshape(n_pooled, n_post)

    def connections(self, shape, n_post):
        """(pre, post, weight) of every connection, signed weights already divided by the area."""
        d0, d1 = shape
        P0, P1 = self.pooled_shape(shape)
        table = self.table(P0 * P1, n_post) / float(np.prod(self.pool_shape))
        i = np.arange(d0 * d1)
        p0, p1 = (i % d0) // self.pool_stride[0], (i // d0) // self.pool_stride[1]
        inside = (p0 < P0) & (p1 < P1)
        pre = i[inside]
        rows = table[(p0 + p1 * P0)[inside]]
        r, post = np.nonzero(rows)
        return pre[r], post, rows[r, post]

    def connect(self, projection):
        receptors = projection.post.receptor_types
        for kind, name in (("positive", self.positive_receptor_type), ("negative", self.negative_receptor_type)):
            if name not in receptors:
                raise PyNNError(f"PoolDenseConnector {kind}_receptor_type {name!r} does not exist on "
                                f"{projection.post.label!r}", fix=f"its receptors are: {', '.join(receptors)}")
        value = projection.synapse_type.parameter_space["delay"].base_value
        if not isinstance(value, (int, float, np.number)):
            raise Refused(f"PoolDenseConnector with a synapse delay of {type(value).__name__}: sPyNNaker's takes "
                          "one delay", fix="give the synapse one delay")
        pre, post, weight = self.connections(self.pre_shape(projection.pre), projection.post.size)
        projection._split_receptors = (self.positive_receptor_type, self.negative_receptor_type)
        projection._connect_arrays(pre, post, weight, np.full(len(pre), float(value)))
