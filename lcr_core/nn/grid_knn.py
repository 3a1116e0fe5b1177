"""Radius-limited k-nearest search on a uniform cell grid, compiled with Numba (numpy in, numpy out;
no torch, so the classical plugins can use it too: the kiss_icp degeneracy measure's normals).

The supports at squared distance (float64, as cKDTree computes it) strictly below radius^2, the
`limit` nearest, nearest first, equal distances by lower index, padded with `shadow`: what
cKDTree.query(q, limit, distance_upper_bound=radius) gives, apart from the order of exact ties.
"""

from __future__ import annotations

import numpy as np

from lcr_core.nn.cell_grid import cell_grid, gather, query_order, within

try:
    import numba
except ImportError:  # optional: callers keep their KD-tree versions
    numba = None

# Cells per ball radius (any value gives the same neighbours): 1, the 27 cells around the query's,
# measured fastest on KITTI pyramids; 2 scans 25 % fewer candidates but its 8x larger cell table
# costs more than that saves.
CELLS_PER_RADIUS = 1
MAX_CELLS = 1 << 22  # the dense cell table's size cap; coarser cells beyond it (same neighbours)


def _radius_knn(q: np.ndarray, s: np.ndarray, radius: float, limit: int, cells_per_radius: int,
                max_cells: int, offset: int, shadow: int) -> np.ndarray:
    """(len(q), limit) int64: offset + the indices into s of the `limit` nearest supports at squared
    distance < radius^2, nearest first, ties by lower index; padded with `shadow`."""
    n_s = s.shape[0]
    n_q = q.shape[0]
    out = np.full((n_q, limit), shadow, dtype=np.int64)
    if n_s == 0 or n_q == 0 or limit == 0:
        return out
    lo, cell, dims, reach, start, xyz, ids = cell_grid(s, radius, cells_per_radius, max_cells)
    n_cells = dims[0] * dims[1] * dims[2]
    r2 = radius * radius
    cand_d = np.empty(n_s + 1)  # the in-radius candidates of one query
    cand_i = np.empty(n_s + 1, dtype=np.int64)
    # a bucket sort by distance, then an insertion sort of the nearly sorted front: a few
    # predictable passes where a top-k insertion mispredicts at every candidate
    n_buckets = 64
    scale = n_buckets / r2  # monotone: a lower bucket means a strictly smaller distance
    bucket_of = np.empty(n_s + 1, dtype=np.int64)
    bucket_start = np.empty(n_buckets + 1, dtype=np.int64)
    sorted_d = np.empty(n_s + 1)
    sorted_i = np.empty(n_s + 1, dtype=np.int64)
    qc, qcell, qorder = query_order(q, lo, cell, dims, reach)
    gx = np.empty(n_s)
    gy = np.empty(n_s)
    gz = np.empty(n_s)
    gi = np.empty(n_s, dtype=np.int64)
    gd = np.empty(n_s)
    g_count = 0
    current = np.int64(-1)
    for t in range(n_q):
        i = qorder[t]
        if qcell[i] != current or qcell[i] == n_cells:
            current = qcell[i]
            g_count = gather(qc[i, 0], qc[i, 1], qc[i, 2], reach, dims, start, xyz, ids, gx, gy, gz, gi)
        c = within(np.float64(q[i, 0]), np.float64(q[i, 1]), np.float64(q[i, 2]), g_count, gx, gy, gz, gi, gd,
                   r2, cand_d, cand_i)
        for b in range(n_buckets + 1):
            bucket_start[b] = 0
        for u in range(c):
            b = min(np.int64(cand_d[u] * scale), n_buckets - 1)
            bucket_of[u] = b
            bucket_start[np.uint64(b + 1)] += 1
        front = c  # the first buckets that hold the `limit` nearest: only they need sorting
        for b in range(n_buckets):
            bucket_start[b + 1] += bucket_start[b]
            if bucket_start[b + 1] >= limit and front == c:
                front = bucket_start[b + 1]
        for u in range(c):
            j = bucket_start[np.uint64(bucket_of[u])]
            bucket_start[np.uint64(bucket_of[u])] = j + 1
            sorted_d[j] = cand_d[u]
            sorted_i[j] = cand_i[u]
        for u in range(1, front):
            d2 = sorted_d[u]
            idx = sorted_i[u]
            j = u
            while j > 0 and (sorted_d[j - 1] > d2 or (sorted_d[j - 1] == d2 and sorted_i[j - 1] > idx)):
                sorted_d[j] = sorted_d[j - 1]
                sorted_i[j] = sorted_i[j - 1]
                j -= 1
            sorted_d[j] = d2
            sorted_i[j] = idx
        for h in range(min(c, limit)):
            out[i, h] = sorted_i[h] + offset
    return out


radius_knn = (numba.njit(cache=True, nogil=True, error_model="numpy")(_radius_knn) if numba is not None
              else None)


def knn_within(supports: np.ndarray, queries: np.ndarray, k: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(M, k) indices of the k nearest supports of each query within `radius` (padded with
    len(supports)) and whether all k were found."""
    n = len(supports)
    idx = radius_knn(np.ascontiguousarray(queries, dtype=np.float64), np.ascontiguousarray(supports, dtype=np.float64),
                     float(radius), int(k), CELLS_PER_RADIUS, MAX_CELLS, 0, n)
    return idx, idx[:, -1] < n if k > 0 else np.ones(len(queries), bool)
