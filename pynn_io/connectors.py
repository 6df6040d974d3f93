"""sPyNNaker's KernelConnector, as the front end offers it: a convolution of a 2-D pre population onto a
2-D post population, expanded to its connections (the IR's Sparse), the same ones sPyNNaker computes.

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
