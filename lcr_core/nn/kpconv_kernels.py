"""Compiled (Numba) inference kernels of KPConv: the kernel-point influence and the neighbour
aggregation, one loop nest each instead of a chain of tensor passes (and GroupNorm + LeakyReLU of
(N, C) point features in two passes, and the strided blocks' neighbour max-pooling).

Why: on the CPU the tensor form of KPConv is bound by memory traffic and per-call overhead, not
arithmetic. The (M, H, K) influence is ~87% zeros (a neighbour lies within sigma of few kernel
points), and the per-point (K, H) @ (H, C) products are too small for BLAS. Looping skips the
shadow neighbours and the zero weights. Used only without autograd; `available()` is False when
Numba is not installed and KPConv then keeps its tensor path (same results within float32 rounding).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np

try:
    import numba
except ImportError:  # optional: the tensor path works without it
    numba = None

_enabled = True


def available() -> bool:
    return numba is not None and _enabled


@contextlib.contextmanager
def disabled() -> Iterator[None]:
    """KPConv on its tensor path inside the block (benchmarks compare the two side by side)."""
    global _enabled
    before, _enabled = _enabled, False
    try:
        yield
    finally:
        _enabled = before


def _influence(q: np.ndarray, s: np.ndarray, nb: np.ndarray, kp: np.ndarray, sigma: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The influence max(0, 1 - |s[nb] - q - kp| / sigma) (0 for shadow indices >= len(s)) as a
    (K, M * H) float32 array, and its non-zero entries per query in (k, h) order: row pointers
    (M + 1,), support index, kernel point and weight of each entry (what `aggregate_sparse` reads)."""
    m_count, h_count = nb.shape
    k_count = kp.shape[0]
    n_supports = s.shape[0]
    j_count = m_count * h_count
    # neighbour offsets as three flat arrays, so the loop over (query, neighbour) pairs below is one
    # long contiguous loop per kernel point (it vectorises); shadows sit far beyond every kernel point
    rx = np.empty(j_count, dtype=np.float32)
    ry = np.empty(j_count, dtype=np.float32)
    rz = np.empty(j_count, dtype=np.float32)
    far = np.float32(1.0e6)
    for m in range(m_count):
        for h in range(h_count):
            n = nb[m, h]
            j = m * h_count + h
            if n >= n_supports:
                rx[j] = far
                ry[j] = far
                rz[j] = far
            else:
                rx[j] = s[n, 0] - q[m, 0]
                ry[j] = s[n, 1] - q[m, 1]
                rz[j] = s[n, 2] - q[m, 2]
    out = np.empty((k_count, j_count), dtype=np.float32)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    sig = np.float32(sigma)
    for k in range(k_count):
        ax = kp[k, 0]
        ay = kp[k, 1]
        az = kp[k, 2]
        row = out[k]
        for j in range(j_count):
            # the direct difference: no |a|^2 - 2ab + |b|^2 cancellation
            dx = rx[j] - ax
            dy = ry[j] - ay
            dz = rz[j] - az
            w = one - np.sqrt(dx * dx + dy * dy + dz * dz) / sig
            row[j] = w if w > zero else zero
    # about 1 weight in 8 is non-zero: keep those, per query, kernel point by kernel point
    cap = 0
    for k in range(k_count):
        for j in range(j_count):
            cap += out[k, j] > zero
    ptr = np.empty(m_count + 1, dtype=np.int64)
    e_n = np.empty(cap + 1, dtype=np.int64)  # + 1: the branch-free writes below touch one slot ahead
    e_k = np.empty(cap + 1, dtype=np.int64)
    e_w = np.empty(cap + 1, dtype=np.float32)
    e = 0
    for m in range(m_count):
        ptr[m] = e
        base = m * h_count
        for k in range(k_count):
            for h in range(h_count):
                # without a branch (a zero test mispredicts 1 time in 8): the slot is kept iff w > 0
                w = out[k, base + h]
                e_n[e] = nb[m, h]
                e_k[e] = k
                e_w[e] = w
                e += w > zero
    ptr[m_count] = e
    return out, ptr, e_n[:cap], e_k[:cap], e_w[:cap]


def _aggregate_sparse(ptr: np.ndarray, e_n: np.ndarray, e_k: np.ndarray, e_w: np.ndarray, feats: np.ndarray,
                      k_count: int) -> np.ndarray:
    """(M, K, C) float32 from the sparse influence: sum over the entries of query m of w * feats[n]
    into kernel point k (the same sums, in the same order, as `_aggregate`)."""
    m_count = ptr.shape[0] - 1
    c_count = feats.shape[1]
    out = np.zeros((m_count, k_count, c_count), dtype=np.float32)
    for m in range(m_count):
        for e in range(ptr[m], ptr[m + 1]):
            n = e_n[e]
            k = e_k[e]
            w = e_w[e]
            for c in range(c_count):
                out[m, k, c] += w * feats[n, c]
    return out


def _aggregate(influence: np.ndarray, nb: np.ndarray, feats: np.ndarray) -> np.ndarray:
    """(M, K, C) float32: sum_h influence[m, h, k] * feats[nb[m, h]] over the non-zero weights."""
    m_count, h_count, k_count = influence.shape
    n_supports, c_count = feats.shape
    out = np.zeros((m_count, k_count, c_count), dtype=np.float32)
    for m in range(m_count):
        for h in range(h_count):
            n = nb[m, h]
            if n >= n_supports:
                continue
            for k in range(k_count):
                w = influence[m, h, k]
                if w != 0:
                    for c in range(c_count):
                        out[m, k, c] += w * feats[n, c]
    return out


def _group_norm(x: np.ndarray, groups: int, weight: np.ndarray, bias: np.ndarray, eps: float,
                negative_slope: float, activation: bool) -> np.ndarray:
    """GroupNorm over the N points of (N, C) features (population variance, as torch), then
    LeakyReLU(negative_slope) when `activation`: two passes, no transposed copies."""
    n, c = x.shape
    per_group = c // groups
    s1 = np.zeros(c)  # float64 moments per channel
    s2 = np.zeros(c)
    for i in range(n):
        for j in range(c):
            v = np.float64(x[i, j])
            s1[j] += v
            s2[j] += v * v
    mean = np.empty(c, dtype=np.float32)
    scale = np.empty(c, dtype=np.float32)
    count = n * per_group
    for g in range(groups):
        a = 0.0
        b = 0.0
        for j in range(g * per_group, (g + 1) * per_group):
            a += s1[j]
            b += s2[j]
        mu = a / count
        rstd = 1.0 / np.sqrt(max(b / count - mu * mu, 0.0) + eps)
        for j in range(g * per_group, (g + 1) * per_group):
            mean[j] = mu
            scale[j] = rstd * weight[j]
    out = np.empty((n, c), dtype=np.float32)
    slope = np.float32(negative_slope)
    zero = np.float32(0.0)
    for i in range(n):
        for j in range(c):
            y = (x[i, j] - mean[j]) * scale[j] + bias[j]
            if activation and y < zero:
                y = y * slope
            out[i, j] = y
    return out


def _max_pool(feats: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """(M, C): max over each query's neighbour features, a shadow index (>= len(feats)) counting as 0."""
    m_count, h_count = nb.shape
    n_supports, c_count = feats.shape
    out = np.empty((m_count, c_count), dtype=feats.dtype)
    zero = feats.dtype.type(0)
    for m in range(m_count):
        for c in range(c_count):
            out[m, c] = -np.inf
        for h in range(h_count):
            n = nb[m, h]
            if n >= n_supports:
                for c in range(c_count):
                    out[m, c] = max(out[m, c], zero)
            else:
                for c in range(c_count):
                    out[m, c] = max(out[m, c], feats[n, c])
    return out


if numba is not None:
    # cache=True: compiled once per machine into __pycache__ (a few seconds), then loaded.
    # error_model="numpy": no Python zero-division checks inside the loops (they block vectorising).
    influence = numba.njit(cache=True, nogil=True, error_model="numpy")(_influence)
    aggregate = numba.njit(cache=True, nogil=True, error_model="numpy")(_aggregate)
    aggregate_sparse = numba.njit(cache=True, nogil=True, error_model="numpy")(_aggregate_sparse)
    group_norm = numba.njit(cache=True, nogil=True, error_model="numpy")(_group_norm)
    max_pool = numba.njit(cache=True, nogil=True, error_model="numpy")(_max_pool)
else:
    influence = aggregate = aggregate_sparse = group_norm = max_pool = None
