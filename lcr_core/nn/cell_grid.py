"""The uniform cell grid shared by the compiled neighbour searches (`grid_knn.radius_knn`, nearest
first, and `grid_ball.radius_sets`, the same sets unordered): one build of the grid, one order of
the queries, one gathering of a cell's candidates, so both searches see the same candidates in the
same order and differ only in what they keep of them.

Numba's on-disk cache keys a compiled function on its own file only: after editing this file, touch
grid_knn.py and grid_ball.py (or delete lcr_core/nn/__pycache__/*.nb[ci]) so that their cached
searches are compiled again with it.
"""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # optional: callers keep their KD-tree versions
    numba = None


def _cell_grid(s: np.ndarray, radius: float, cells_per_radius: int, max_cells: int):
    """The supports counting-sorted by cell (z fastest, so a (x, y) column's z-range is one run; a
    cell's points by increasing index): the grid's origin `lo`, cell size, dims, the reach in cells
    of one radius, the cells' starts and the sorted coordinates (float64, (3, n)) and indices."""
    n_s = s.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for d in range(3):
        lo[d] = np.float64(s[0, d])
        hi[d] = lo[d]
    for i in range(n_s):
        for d in range(3):
            v = np.float64(s[i, d])
            lo[d] = min(lo[d], v)
            hi[d] = max(hi[d], v)
    cell = radius / cells_per_radius
    dims = np.empty(3, dtype=np.int64)
    while True:  # coarser cells while the dense table would exceed max_cells (same neighbours)
        for d in range(3):
            dims[d] = np.int64((hi[d] - lo[d]) / cell) + 1
        if dims[0] * dims[1] * dims[2] <= max_cells:
            break
        cell *= 2.0
    reach = np.int64(np.ceil(radius / cell))
    n_cells = dims[0] * dims[1] * dims[2]
    key = np.empty(n_s, dtype=np.int64)
    start = np.zeros(n_cells + 1, dtype=np.int64)
    for i in range(n_s):
        cx = min(np.int64((np.float64(s[i, 0]) - lo[0]) / cell), dims[0] - 1)
        cy = min(np.int64((np.float64(s[i, 1]) - lo[1]) / cell), dims[1] - 1)
        cz = min(np.int64((np.float64(s[i, 2]) - lo[2]) / cell), dims[2] - 1)
        k = (cx * dims[1] + cy) * dims[2] + cz
        key[i] = k
        start[k + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    xyz = np.empty((3, n_s))
    ids = np.empty(n_s, dtype=np.int64)
    for i in range(n_s):  # in index order, so each cell lists its points by increasing index
        j = fill[key[i]]
        fill[key[i]] += 1
        for d in range(3):
            xyz[d, j] = s[i, d]
        ids[j] = i
    return lo, cell, dims, reach, start, xyz, ids


def _query_order(q: np.ndarray, lo: np.ndarray, cell: float, dims: np.ndarray, reach: int):
    """Each query's cell coordinates (n, 3), its cell key (n_cells for a query outside the grid:
    it gets its own gathering) and the queries in cell order (a counting sort, stable), so the
    candidates of the cells around a cell are gathered once for all its queries (~6 at level 0)."""
    n_q = q.shape[0]
    n_cells = dims[0] * dims[1] * dims[2]
    qcell = np.empty(n_q, dtype=np.int64)
    qc = np.empty((n_q, 3), dtype=np.int64)
    below = -1.0 - reach
    for i in range(n_q):
        inside = True
        for d in range(3):
            # clamped before the integer conversion: a query far outside the grid finds nothing
            f = np.floor((np.float64(q[i, d]) - lo[d]) / cell)
            f = min(max(f, below), np.float64(dims[d] + reach))
            qc[i, d] = np.int64(f)
            inside = inside and 0 <= qc[i, d] and qc[i, d] < dims[d]
        qcell[i] = (qc[i, 0] * dims[1] + qc[i, 1]) * dims[2] + qc[i, 2] if inside else n_cells
    qstart = np.zeros(n_cells + 2, dtype=np.int64)
    for i in range(n_q):
        qstart[qcell[i] + 1] += 1
    for c in range(n_cells + 1):
        qstart[c + 1] += qstart[c]
    qorder = np.empty(n_q, dtype=np.int64)
    for i in range(n_q):
        qorder[qstart[qcell[i]]] = i
        qstart[qcell[i]] += 1
    return qc, qcell, qorder


def _gather(cx: int, cy: int, cz: int, reach: int, dims: np.ndarray, start: np.ndarray, xyz: np.ndarray,
            ids: np.ndarray, gx: np.ndarray, gy: np.ndarray, gz: np.ndarray, gi: np.ndarray) -> int:
    """Copies the supports of the cells within `reach` of cell (cx, cy, cz) contiguously into
    gx, gy, gz, gi (cell order, z-runs by increasing index); returns how many."""
    x0, x1 = max(cx - reach, 0), min(cx + reach, dims[0] - 1)
    y0, y1 = max(cy - reach, 0), min(cy + reach, dims[1] - 1)
    z0, z1 = max(cz - reach, 0), min(cz + reach, dims[2] - 1)
    g_count = 0
    if z0 <= z1:
        for ix in range(x0, x1 + 1):
            for iy in range(y0, y1 + 1):
                base = (ix * dims[1] + iy) * dims[2]
                for j in range(start[base + z0], start[base + z1 + 1]):
                    gx[g_count] = xyz[0, j]
                    gy[g_count] = xyz[1, j]
                    gz[g_count] = xyz[2, j]
                    gi[g_count] = ids[j]
                    g_count += 1
    return g_count


def _within(qx: float, qy: float, qz: float, g_count: int, gx: np.ndarray, gy: np.ndarray, gz: np.ndarray,
            gi: np.ndarray, gd: np.ndarray, r2: float, cand_d: np.ndarray, cand_i: np.ndarray) -> int:
    """Writes the gathered candidates at squared distance < r2 (float64) to cand_d, cand_i, in
    gathered order; returns how many."""
    for j in range(g_count):  # vectorises
        dx = qx - gx[j]
        dy = qy - gy[j]
        dz = qz - gz[j]
        gd[j] = dx * dx + dy * dy + dz * dz
    c = 0
    for j in range(g_count):
        # without a branch (1 candidate in 3 is in range: a test would mispredict)
        d2 = gd[j]
        cand_d[np.uint64(c)] = d2  # unsigned: no negative-index wrap-around per access
        cand_i[np.uint64(c)] = gi[j]
        c += d2 < r2
    return c


if numba is not None:
    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    cell_grid, query_order, gather, within = _jit(_cell_grid), _jit(_query_order), _jit(_gather), _jit(_within)
else:
    cell_grid, query_order, gather, within = _cell_grid, _query_order, _gather, _within
