"""A fused CPU kernel for the neuron update of one block over a window.

The torch cells (:mod:`.cells`) cost some 30 tensor operations per block and
step; on a CPU their dispatch and memory passes, not arithmetic, bound the
speed. This kernel (numba, compiled once and cached in ``__pycache__``) does
the same update in one pass over the neurons for every step of a window,
including small recurrent projections (a WTA's lateral inhibition), and skips
neurons that are exactly at rest with nothing arriving, for which the update
is an exact no-op (all currents 0, refractory 0, v == alpha, TDE latch 0).

Arithmetic is the reference's, operation for operation and in the same order
(no fast-math, so no fused multiply-add), hence bit-identical spikes.
"""

from __future__ import annotations

import numpy as np

from snn_graph.models import FLUSH_THRESHOLD, LATCH_THRESHOLD

try:
    from numba import njit
except ImportError:  # the kernel is optional: the torch cells are the fallback
    njit = None


def available() -> bool:
    return njit is not None


def _kernel(spikes, M, inp0, inp1, inp2, has0, has1, has2, is_tde,
            v, refract, I0, I1, I2, m, trig_old,
            init0, init1, init2, dec0, dec1, dec2, R, v_rest, exp_tc, v_thresh, v_reset, i_offset, T_refract,
            scaling, rest_alpha, rec_meta, rec_w):
    """One block over a window of T steps and B streams.

    spikes: (M + T, B, n) of this block; rows < M hold history, rows M.. are written.
    inp*: (T, B, n) summed arriving weights per receptor (ignored where has* is False).
    For LIF the receptors are (excitatory, inhibitory, unused), for TDE
    (facilitation, trigger, inhibitory). rec_meta rows: pre_off, pre_n,
    post_off, post_n, receptor, delay, weight offset; weights row-major (pre, post).
    """
    T = spikes.shape[0] - M
    B = spikes.shape[1]
    n = spikes.shape[2]
    n_rec = rec_meta.shape[0]
    # in the state's precision throughout: a float64 buffer or literal would make a float32 run's arithmetic
    # float64 (tests/test_conformance.py::test_float32_runs_in_float32_on_every_path)
    rec_in = np.zeros((3, n), dtype=v.dtype)
    zero = rec_in[0, 0]
    rec_has = np.zeros(3, dtype=np.bool_)
    for k in range(T):
        for b in range(B):
            # recurrent input of this step, projection by projection
            rec_has[:] = False
            for q in range(n_rec):
                pre_off, pre_n, post_off, post_n, r, d, w_off = rec_meta[q]
                if not rec_has[r]:
                    rec_in[r, :] = 0.0
                    rec_has[r] = True
                for j in range(post_n):
                    acc = zero
                    for i in range(pre_n):
                        if spikes[M + k - d, b, pre_off + i] != 0:
                            acc += rec_w[w_off + i * post_n + j]
                    rec_in[r, post_off + j] += acc
            for j in range(n):
                w0 = inp0[k, b, j] if has0 else zero
                w1 = inp1[k, b, j] if has1 else zero
                w2 = inp2[k, b, j] if has2 else zero
                if rec_has[0]:
                    w0 = w0 + rec_in[0, j]
                if rec_has[1]:
                    w1 = w1 + rec_in[1, j]
                if rec_has[2]:
                    w2 = w2 + rec_in[2, j]
                if (w0 == 0.0 and w1 == 0.0 and w2 == 0.0 and I0[b, j] == 0.0 and I1[b, j] == 0.0
                        and I2[b, j] == 0.0 and refract[b, j] == 0 and v[b, j] == rest_alpha[j]
                        and m[b, j] == 0.0 and trig_old[b, j] == 0.0):
                    spikes[M + k, b, j] = 0
                    continue  # exactly at rest: the update would change nothing
                i0 = I0[b, j] + w0 * init0[j]
                i1 = I1[b, j] + w1 * init1[j]
                i2 = I2[b, j] + w2 * init2[j]
                if is_tde:
                    if i1 >= LATCH_THRESHOLD and m[b, j] == 0.0 and trig_old[b, j] == 0.0:
                        m[b, j] = i0
                    elif i1 < LATCH_THRESHOLD:
                        m[b, j] = 0.0
                    trig_old[b, j] = i1
                    drive = i1 * m[b, j] * scaling[j]
                    inh = i2
                else:
                    drive = i0
                    inh = i1
                vv = v[b, j]
                if refract[b, j] <= 0:
                    current = drive - inh + i_offset[j]
                    alpha = current * R[j] + v_rest[j]
                    vv = alpha - exp_tc[j] * (alpha - vv)
                else:
                    refract[b, j] -= 1
                if vv >= v_thresh[j]:
                    spikes[M + k, b, j] = 1
                    vv = v_reset[j]
                    refract[b, j] = T_refract[j]
                else:
                    spikes[M + k, b, j] = 0
                v[b, j] = vv
                i0 = i0 * dec0[j]
                i1 = i1 * dec1[j]
                i2 = i2 * dec2[j]
                I0[b, j] = 0.0 if abs(i0) < FLUSH_THRESHOLD else i0
                I1[b, j] = 0.0 if abs(i1) < FLUSH_THRESHOLD else i1
                I2[b, j] = 0.0 if abs(i2) < FLUSH_THRESHOLD else i2


window_kernel = njit(cache=True, nogil=True)(_kernel) if njit is not None else None


def _deliver_list(rows, pre, indptr, post, weight, out, post_off, n_post, shared, tmp):
    """Arriving weights of one projection over a window, from its pre spikes.

    ``rows``/``pre``: the spikes as (step * B + stream, pre neuron), sorted by
    row then neuron; each adds its synapses in CSR order: the reference's
    order. ``out``: (T * B, n_block) receptor input of the post block.
    ``shared``: other projections also feed this receptor of the post
    population, so this one is summed apart first, as the reference sums
    projection by projection."""
    n = len(rows)
    q = 0
    while q < n:
        row = rows[q]
        if shared:
            tmp[:n_post] = 0.0
        while q < n and rows[q] == row:
            i = pre[q]
            for s in range(indptr[i], indptr[i + 1]):
                if shared:
                    tmp[post[s]] += weight[s]
                else:
                    out[row, post_off + post[s]] += weight[s]
            q += 1
        if shared:
            for j in range(n_post):
                out[row, post_off + j] += tmp[j]


deliver_list = njit(cache=True, nogil=True)(_deliver_list) if njit is not None else None


def _spike_list(buf, lo, hi, off, n):
    """Spikes in rows lo..hi-1 and columns off..off+n-1 of a (steps, B, n_block)
    buffer, as (window step * B + stream, neuron), sorted by row then neuron."""
    B = buf.shape[1]
    count = 0
    for k in range(lo, hi):
        for b in range(B):
            for i in range(n):
                if buf[k, b, off + i] != 0:
                    count += 1
    rows = np.empty(count, np.int64)
    idx = np.empty(count, np.int64)
    q = 0
    for k in range(lo, hi):
        for b in range(B):
            for i in range(n):
                if buf[k, b, off + i] != 0:
                    rows[q] = (k - lo) * B + b
                    idx[q] = i
                    q += 1
    return rows, idx


spike_list = njit(cache=True, nogil=True)(_spike_list) if njit is not None else None
