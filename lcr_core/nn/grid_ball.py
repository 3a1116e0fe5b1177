"""Radius-limited k-nearest neighbour *sets* on a uniform cell grid, compiled with Numba (numpy in,
numpy out): the pyramid's convolution and pooling neighbourhoods.

The same supports as `grid_knn.radius_knn` keeps (squared distance, float64, strictly below
radius^2; over the limit the `limit` nearest, equal distances by lower index), but not nearest
first: KPConv sums over a neighbourhood and max-pooling takes its maximum, so only which supports
are in it matters. That leaves out the sort of every neighbourhood: a row within the limit is
written in the order the cells list it; a truncated row (~85 % of a KITTI pyramid's) takes its
nearest candidates from a histogram of distances, and only the bucket the limit cuts is ordered
(19.4 -> 12.6 ms for the pyramid of a KITTI scan). Padded with `shadow` as radius_knn's rows are.
"""

from __future__ import annotations

import numpy as np

from lcr_core.nn.cell_grid import cell_grid, gather, query_order, within

try:
    import numba
except ImportError:  # optional: callers keep their KD-tree versions
    numba = None

# Buckets of the distance histogram of a truncated row: ~1 candidate per bucket at KITTI's limits
# (uniform in d^2 for points on a surface), so the cut bucket is nearly always one or two values.
N_BUCKETS = 64


def _radius_sets(q: np.ndarray, s: np.ndarray, radius: float, limit: int, cells_per_radius: int,
                 max_cells: int, offset: int, shadow: int) -> np.ndarray:
    """(len(q), limit) int64: offset + the indices into s of the `limit` nearest supports at squared
    distance < radius^2 (ties by lower index), in no particular order, then `shadow` padding."""
    n_s = s.shape[0]
    n_q = q.shape[0]
    out = np.full((n_q, limit), shadow, dtype=np.int64)
    if n_s == 0 or n_q == 0 or limit == 0:
        return out
    lo, cell, dims, reach, start, xyz, ids = cell_grid(s, radius, cells_per_radius, max_cells)
    n_cells = dims[0] * dims[1] * dims[2]
    r2 = radius * radius
    scale = N_BUCKETS / r2  # monotone: a lower bucket means a strictly smaller distance
    cand_d = np.empty(n_s + 1)
    cand_i = np.empty(n_s + 1, dtype=np.int64)
    cand_b = np.empty(n_s + 1, dtype=np.int64)
    count = np.empty(N_BUCKETS, dtype=np.int64)
    cut_d = np.empty(n_s + 1)
    cut_i = np.empty(n_s + 1, dtype=np.int64)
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
        row = out[i]
        if c <= limit:
            for u in range(c):
                row[u] = cand_i[u] + offset
            continue
        # truncated: the buckets wholly below the limit go in as they are; of the bucket the limit
        # cuts, the nearest (ties by index) fill the rest
        for b in range(N_BUCKETS):
            count[b] = 0
        for u in range(c):
            b = min(np.int64(cand_d[u] * scale), N_BUCKETS - 1)
            cand_b[u] = b
            count[np.uint64(b)] += 1
        cut = 0
        taken = 0
        while taken + count[cut] < limit:
            taken += count[cut]
            cut += 1
        h = 0
        n_cut = 0
        for u in range(c):  # without branches: both stores always, the counters say which stick
            b = cand_b[u]
            row[h] = cand_i[u] + offset  # h <= taken < limit: in the row, overwritten unless kept
            h += b < cut
            cut_d[np.uint64(n_cut)] = cand_d[u]
            cut_i[np.uint64(n_cut)] = cand_i[u]
            n_cut += b == cut
        for u in range(limit - taken):  # a partial selection sort: the cut bucket holds few
            best = u
            for v in range(u + 1, n_cut):
                if cut_d[v] < cut_d[best] or (cut_d[v] == cut_d[best] and cut_i[v] < cut_i[best]):
                    best = v
            row[h] = cut_i[best] + offset
            h += 1
            cut_d[best] = cut_d[u]
            cut_i[best] = cut_i[u]
    return out


radius_sets = (numba.njit(cache=True, nogil=True, error_model="numpy")(_radius_sets) if numba is not None
               else None)
