"""LSD radix sorts of int64 keys, compiled by numba when it is installed.

Event streams and per-package spike keys span a small range (a package's steps
times a population's size, a camera call's microseconds), so one 8-bit pass
per byte of ``max - min`` beats a comparison sort: two or three passes over a
few thousand keys. Both sorts are stable and match numpy's ``kind="stable"``.
"""

from __future__ import annotations

import numpy as np

try:
    from numba import njit
except ImportError:  # the same loops run as plain Python
    njit = None


#: at most this many keys are sorted by insertion
SMALL = 32


def stable_order(keys):
    """The stable sorting permutation of int64 ``keys`` (``np.argsort(keys, kind="stable")``)."""
    n = keys.shape[0]
    order = np.arange(n)
    if n < 2:
        return order
    if n <= SMALL:  # an insertion sort, stable: fewer steps than a pass over the radix's 256 buckets
        for k in range(1, n):
            o = order[k]
            j = k - 1
            while j >= 0 and keys[order[j]] > keys[o]:
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = o
        return order
    lo = keys.min()
    span = keys.max() - lo
    tmp = np.empty(n, np.int64)
    counts = np.empty(257, np.int64)
    shift = 0
    while span >> shift:
        counts[:] = 0
        for k in range(n):
            counts[((keys[order[k]] - lo) >> shift & 255) + 1] += 1
        for b in range(256):
            counts[b + 1] += counts[b]
        for k in range(n):
            o = order[k]
            b = (keys[o] - lo) >> shift & 255
            tmp[counts[b]] = o
            counts[b] += 1
        order, tmp = tmp, order
        shift += 8
    return order


def sorted_unique(keys):
    """The distinct values of int64 ``keys``, ascending (``np.unique(keys)``)."""
    order = stable_order(keys)
    out = np.empty(keys.shape[0], np.int64)
    m = 0
    for k in range(keys.shape[0]):
        v = keys[order[k]]
        if m == 0 or v != out[m - 1]:
            out[m] = v
            m += 1
    return out[:m]


if njit is not None:
    stable_order = njit(cache=True, nogil=True)(stable_order)
    sorted_unique = njit(cache=True, nogil=True)(sorted_unique)
