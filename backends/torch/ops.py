"""Projections lowered to tensor operations on a batch of spike vectors.

Each op maps pre spikes of N rows (N = steps x streams) to summed arriving
weights ``(N, n_post)``. Two implementations, chosen by what they declare:

- ``structured`` (dense input ``(N, n_pre)``; the default on CUDA): Conv2d and
  SumPool2d are strided convolutions, Neighbour is a shifted crop,
  PopulationToOne a row sum; the rest are dense (small) or sparse COO
  matrices of the connector's expansion.
- ``event`` (the list of spikes; the default on CPU): each spike adds its
  outgoing synapses (CSR by pre neuron) with one ``index_add_``. Input is
  sparse in time and space, so this does work in proportion to the spikes,
  and it sums in the reference's order (spikes by neuron, synapses in
  expansion order), bit for bit.

Effective weights are the IR's ``weight * factor`` products in float64.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from snn_graph.connectors import Conv2d, Neighbour, PopulationToOne, SumPool2d, kernel_array
from snn_graph.graph import Graph, Projection, csr_indptr

DENSE_LIMIT = 1 << 22  # pre x post entries below which a dense matrix beats sparse


def _grid(shape):
    return (1, shape[0]) if len(shape) == 1 else tuple(shape)


class Op:
    """Structured: ``op(dense_spikes (N, n_pre)) -> (N, n_post)``."""

    needs = "dense"

    def __init__(self, fn, delay: int):
        self.fn = fn
        self.delay = delay

    def __call__(self, spikes):
        return self.fn(spikes)


class EventOp:
    """Event-driven: ``op((rows, pre), N) -> (N, n_post)`` for spikes at (row, pre)."""

    needs = "events"

    def __init__(self, pre, post, weight, n_pre, n_post, delay, dtype, device):
        # pre, post, weight come in CSR order (Synapses.by_delay)
        indptr = csr_indptr(pre, n_pre)
        self.indptr = torch.tensor(indptr, device=device)
        self.post = torch.tensor(post, dtype=torch.int64, device=device)
        self.weight = torch.tensor(weight, dtype=dtype, device=device)
        self.n_post = n_post
        self.delay = delay

    def __call__(self, events, N):
        rows, pre = events
        out = torch.zeros(N * self.n_post, dtype=self.weight.dtype, device=self.weight.device)
        if len(pre) == 0:
            return out.view(N, self.n_post)
        starts = self.indptr[pre]
        lengths = self.indptr[pre + 1] - starts
        which = torch.repeat_interleave(lengths)  # spike of each synapse
        if len(which) == 0:
            return out.view(N, self.n_post)
        first = torch.cumsum(lengths, 0) - lengths
        pos = starts[which] + torch.arange(len(which), device=which.device) - first[which]
        out.index_add_(0, rows[which] * self.n_post + self.post[pos], self.weight[pos])
        return out.view(N, self.n_post)


class SequentialDenseOp:
    """Small recurrent projections (a WTA's lateral inhibition), per step:
    ``out_j = sum_i s_i W_ij`` accumulated over i in ascending order with a
    cumulative sum, i.e. the reference's order, without a spike list."""

    needs = "dense"

    def __init__(self, pre, post, weight, n_pre, n_post, delay, dtype, device):
        m = np.zeros((n_pre, n_post))
        m[pre, post] = weight
        self.matrix = torch.tensor(m, dtype=dtype, device=device)
        self.delay = delay

    def __call__(self, spikes):
        return torch.cumsum(spikes.unsqueeze(-1) * self.matrix, dim=-2)[..., -1, :]


SEQUENTIAL_LIMIT = 4096  # pre x post entries of a small recurrent projection


def lower(graph: Graph, proj: Projection, dtype, device, mode: str = "structured", recurrent: bool = False) -> list:
    """Ops of one projection, one per distinct delay. Recurrent projections run every step:
    small ones become a sequential dense sum; ``mode`` picks event or structured ops for the rest."""
    syn = graph.expand(proj)
    n_pre, n_post = graph.populations[proj.pre].size, graph.populations[proj.post].size
    if recurrent and n_pre * n_post <= SEQUENTIAL_LIMIT and len(np.unique(syn.pre * n_post + syn.post)) == len(syn):
        return [SequentialDenseOp(pre, post, w, n_pre, n_post, d, dtype, device)
                for d, pre, post, w in syn.by_delay()]
    if mode == "event":
        return [EventOp(pre, post, w, n_pre, n_post, d, dtype, device) for d, pre, post, w in syn.by_delay()]
    pre, post = graph.populations[proj.pre], graph.populations[proj.post]
    c = proj.connector
    delays = np.unique(syn.delay)
    H, W = _grid(pre.shape)
    Ho, Wo = _grid(post.shape)
    if len(delays) == 1 and isinstance(c, (Conv2d, SumPool2d)):
        if isinstance(c, Conv2d):
            k = proj.weight * kernel_array(c.kernel)
            stride = c.stride
        else:
            k = np.full(c.size, proj.weight * 1.0)
            stride = c.size
        kernel = torch.tensor(k, dtype=dtype, device=device)[None, None]
        t, b, l, r = c.padding

        def conv(s):
            x = F.pad(s.reshape(-1, 1, H, W), (l, r, t, b))
            return F.conv2d(x, kernel, stride=stride)[:, :, :Ho, :Wo].reshape(-1, Ho * Wo)

        return [Op(conv, int(delays[0]))]
    if len(delays) == 1 and isinstance(c, Neighbour):
        w = torch.tensor(proj.weight, dtype=dtype, device=device)

        def shifted(s):
            return (s.reshape(-1, H, W)[:, c.dy:c.dy + Ho, c.dx:c.dx + Wo] * w).reshape(-1, Ho * Wo)

        return [Op(shifted, int(delays[0]))]
    if len(delays) == 1 and isinstance(c, PopulationToOne):
        w = torch.tensor(proj.weight, dtype=dtype, device=device)
        n_post, target = post.size, c.target

        def to_one(s):
            out = torch.zeros(s.shape[0], n_post, dtype=s.dtype, device=s.device)
            out[:, target] = (s * w).sum(dim=1)
            return out

        return [Op(to_one, int(delays[0]))]
    return [Op(_matrix(pre_i, post_i, w, n_pre, n_post, dtype, device), d)
            for d, pre_i, post_i, w in syn.by_delay()]


def _matrix(pre, post, weight, n_pre, n_post, dtype, device):
    if n_pre * n_post <= DENSE_LIMIT:
        m = np.zeros((n_pre, n_post))
        np.add.at(m, (pre, post), weight)
        mat = torch.tensor(m, dtype=dtype, device=device)
        return lambda s: s @ mat
    idx = torch.tensor(np.stack([post, pre]), dtype=torch.int64, device=device)
    mat_t = torch.sparse_coo_tensor(idx, torch.tensor(weight, dtype=dtype, device=device),
                                    (n_post, n_pre)).coalesce()
    return lambda s: torch.sparse.mm(mat_t, s.T).T
