"""Compiled (Numba) neighbourhood builders of the pyramid: radius-limited k-nearest search on a
uniform cell grid, and voxel grid subsampling.

Why: a pyramid level is itself grid-subsampled, so its points are spread about one per voxel and a
uniform grid of cells (one ball radius wide) finds a ball's candidates in the 27 cells around the
query's, without a tree's descent and heap (scipy's cKDTree spent ~2 us per query here). Both kernels give
what the tensor / KD-tree versions in `lcr_core.nn.ops` give:
- the search keeps the supports at squared distance (float64, as cKDTree computes it) strictly below
  radius^2, the `limit` nearest, nearest first (equal distances by lower index: cKDTree leaves that
  order unspecified, so only exact ties may differ), padded with len(supports);
- subsampling yields the same barycentres, bit for bit, in the same order (cloud, then voxel key),
  the points of a voxel summed in input order as `index_add_` does.
"""

from __future__ import annotations

import numpy as np
import torch

from lcr_core.nn import kpconv_kernels, ops

try:
    import numba
except ImportError:  # optional: ops keeps the KD-tree / tensor versions
    numba = None

Tensor = torch.Tensor

# Cells per ball radius (any value gives the same neighbours): 1, the 27 cells around the query's,
# measured fastest on KITTI pyramids; 2 scans 25 % fewer candidates but its 8x larger cell table
# costs more than that saves.
_CELLS_PER_RADIUS = 1
_MAX_CELLS = 1 << 22  # the dense cell table's size cap; coarser cells beyond it (same neighbours)


def _radius_knn(q: np.ndarray, s: np.ndarray, radius: float, limit: int, cells_per_radius: int,
                max_cells: int, offset: int, shadow: int) -> np.ndarray:
    """(len(q), limit) int64: offset + the indices into s of the `limit` nearest supports at squared
    distance < radius^2, nearest first, ties by lower index; padded with `shadow`."""
    n_s = s.shape[0]
    n_q = q.shape[0]
    out = np.empty((n_q, limit), dtype=np.int64)
    for i in range(n_q):
        for h in range(limit):
            out[i, h] = shadow
    if n_s == 0 or n_q == 0 or limit == 0:
        return out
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
    while True:
        for d in range(3):
            dims[d] = np.int64((hi[d] - lo[d]) / cell) + 1
        if dims[0] * dims[1] * dims[2] <= max_cells:
            break
        cell *= 2.0
    reach = np.int64(np.ceil(radius / cell))
    n_cells = dims[0] * dims[1] * dims[2]
    # counting sort of the supports by cell, z fastest: a (x, y) column's z-range is one run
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
    fill = np.empty(n_cells, dtype=np.int64)
    for c in range(n_cells):
        fill[c] = start[c]
    xs = np.empty(n_s)
    ys = np.empty(n_s)
    zs = np.empty(n_s)
    ids = np.empty(n_s, dtype=np.int64)
    for i in range(n_s):  # in index order, so each cell lists its points by increasing index
        j = fill[key[i]]
        fill[key[i]] += 1
        xs[j] = s[i, 0]
        ys[j] = s[i, 1]
        zs[j] = s[i, 2]
        ids[j] = i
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
    # the queries visited cell by cell (a counting sort of their own), so the candidates of the
    # cells around a cell are gathered once, contiguously, for all its queries (~6 at level 0);
    # a query outside the grid gets key n_cells and its own gathering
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
        if inside:
            qcell[i] = (qc[i, 0] * dims[1] + qc[i, 1]) * dims[2] + qc[i, 2]
        else:
            qcell[i] = n_cells
    qstart = np.zeros(n_cells + 2, dtype=np.int64)
    for i in range(n_q):
        qstart[qcell[i] + 1] += 1
    for c in range(n_cells + 1):
        qstart[c + 1] += qstart[c]
    qorder = np.empty(n_q, dtype=np.int64)
    for i in range(n_q):
        qorder[qstart[qcell[i]]] = i
        qstart[qcell[i]] += 1
    gx = np.empty(n_s)
    gy = np.empty(n_s)
    gz = np.empty(n_s)
    gi = np.empty(n_s, dtype=np.int64)
    gd = np.empty(n_s)
    g_count = 0
    current = np.int64(-1)
    for t in range(n_q):
        i = qorder[t]
        qx = np.float64(q[i, 0])
        qy = np.float64(q[i, 1])
        qz = np.float64(q[i, 2])
        if qcell[i] != current or qcell[i] == n_cells:
            current = qcell[i]
            cx = qc[i, 0]
            cy = qc[i, 1]
            cz = qc[i, 2]
            x0, x1 = max(cx - reach, 0), min(cx + reach, dims[0] - 1)
            y0, y1 = max(cy - reach, 0), min(cy + reach, dims[1] - 1)
            z0, z1 = max(cz - reach, 0), min(cz + reach, dims[2] - 1)
            g_count = 0
            if z0 <= z1:
                for ix in range(x0, x1 + 1):
                    for iy in range(y0, y1 + 1):
                        base = (ix * dims[1] + iy) * dims[2]
                        for j in range(start[base + z0], start[base + z1 + 1]):
                            gx[g_count] = xs[j]
                            gy[g_count] = ys[j]
                            gz[g_count] = zs[j]
                            gi[g_count] = ids[j]
                            g_count += 1
        for j in range(g_count):  # vectorises
            dx = qx - gx[j]
            dy = qy - gy[j]
            dz = qz - gz[j]
            gd[j] = dx * dx + dy * dy + dz * dz
        c = 0
        for j in range(g_count):
            # without a branch (1 candidate in 3 is in range: a test would mispredict)
            d2 = gd[j]
            cand_d[c] = d2
            cand_i[c] = gi[j]
            c += d2 < r2
        for b in range(n_buckets + 1):
            bucket_start[b] = 0
        for u in range(c):
            b = min(np.int64(cand_d[u] * scale), n_buckets - 1)
            bucket_of[u] = b
            bucket_start[b + 1] += 1
        front = c  # the first buckets that hold the `limit` nearest: only they need sorting
        for b in range(n_buckets):
            bucket_start[b + 1] += bucket_start[b]
            if bucket_start[b + 1] >= limit and front == c:
                front = bucket_start[b + 1]
        for u in range(c):
            j = bucket_start[bucket_of[u]]
            bucket_start[bucket_of[u]] = j + 1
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


def _voxel_keys(coords: np.ndarray, batch: np.ndarray) -> tuple[np.ndarray, float]:
    """The (cloud, voxel) key of every point as ops.grid_subsample builds it (coordinates offset by
    their minimum, x slowest, z fastest), and the number of possible keys (as a float: it may
    exceed int64, where the keys wrap around as ops' do)."""
    n = coords.shape[0]
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for d in range(3):
        lo[d] = coords[0, d]
        hi[d] = coords[0, d]
    for i in range(n):
        for d in range(3):
            lo[d] = min(lo[d], coords[i, d])
            hi[d] = max(hi[d], coords[i, d])
    d0, d1, d2 = hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
    key = np.empty(n, dtype=np.int64)
    n_batch = np.int64(0)
    for i in range(n):
        key[i] = ((batch[i] * d0 + coords[i, 0] - lo[0]) * d1 + coords[i, 1] - lo[1]) * d2 + coords[i, 2] - lo[2]
        n_batch = max(n_batch, batch[i] + 1)
    return key, float(n_batch) * float(d0) * float(d1) * float(d2)


def _voxel_means(points: np.ndarray, key: np.ndarray, order: np.ndarray, batch: np.ndarray, n_clouds: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Barycentres of the points sharing a key, visited in `order` (keys ascending, a voxel's points
    in input order), and the voxels per cloud: float32 sums and counts, as index_add_ makes them."""
    n = points.shape[0]
    sums = np.zeros((n, 3), dtype=np.float32)
    counts = np.zeros(n, dtype=np.float32)
    lengths = np.zeros(n_clouds, dtype=np.int64)
    v = -1
    last = np.int64(-1)
    for t in range(n):
        i = order[t]
        if key[i] != last:
            v += 1
            last = key[i]
            lengths[batch[i]] += 1
        for d in range(3):
            sums[v, d] += points[i, d]
        counts[v] += np.float32(1.0)
    m = v + 1
    out = np.empty((m, 3), dtype=np.float32)
    for u in range(m):
        for d in range(3):
            out[u, d] = sums[u, d] / counts[u]
    return out, lengths


if numba is not None:
    radius_knn = numba.njit(cache=True, nogil=True, error_model="numpy")(_radius_knn)
    voxel_keys = numba.njit(cache=True, nogil=True, error_model="numpy")(_voxel_keys)
    voxel_means = numba.njit(cache=True, nogil=True, error_model="numpy")(_voxel_means)
else:
    radius_knn = voxel_keys = voxel_means = None


def available() -> bool:
    """Whether the compiled builders run (Numba present and the KPConv kernels not disabled)."""
    return numba is not None and kpconv_kernels.available()


def _cpu(*tensors: Tensor) -> bool:
    return all(t.device.type == "cpu" for t in tensors)


def radius_neighbors_many(query_sets: list[tuple[Tensor, Tensor]], supports: Tensor, s_lengths: Tensor,
                          radius: float, limit: int) -> list[Tensor]:
    """`ops.radius_neighbors_many` (same signature and results) on the cell grid when it may run
    (a finite radius > 0: the grid's cells are sized by it)."""
    if not available() or not _cpu(supports, *(q for q, _ in query_sets)) or not 0.0 < radius < np.inf:
        return ops.radius_neighbors_many(query_sets, supports, s_lengths, radius, limit)
    n_total = len(supports)
    s_off = [0, *np.cumsum(s_lengths.numpy()).tolist()]
    q_offs = [[0, *np.cumsum(q_len.numpy()).tolist()] for _, q_len in query_sets]
    parts: list[list[Tensor]] = [[] for _ in query_sets]
    for b in range(len(s_lengths)):
        s = supports[s_off[b]:s_off[b + 1]].detach().numpy()
        qs = [q[off[b]:off[b + 1]].detach() for (q, _), off in zip(query_sets, q_offs)]
        q_all = qs[0] if len(qs) == 1 else torch.cat(qs, 0)
        idx = torch.from_numpy(radius_knn(np.ascontiguousarray(q_all.numpy()), np.ascontiguousarray(s),
                                          float(radius), int(limit), _CELLS_PER_RADIUS, _MAX_CELLS,
                                          s_off[b], n_total))
        for out, part in zip(parts, torch.split(idx, [len(q) for q in qs])):
            out.append(part)
    return [(p[0] if len(p) == 1 else torch.cat(p, 0)) if p else torch.zeros((0, limit), dtype=torch.long)
            for p in parts]


def grid_subsample(points: Tensor, lengths: Tensor, voxel_size: float) -> tuple[Tensor, Tensor]:
    """`ops.grid_subsample` (same points, same order) in one compiled pass when it may run."""
    if not available() or not _cpu(points) or points.dtype != torch.float32 or len(points) == 0:
        return ops.grid_subsample(points, lengths, voxel_size)
    # the voxel coordinates exactly as ops computes them (torch's float32 division and floor)
    coords = torch.floor(points / voxel_size).long().numpy()
    batch = np.repeat(np.arange(len(lengths)), lengths.numpy())
    key, span = voxel_keys(coords, batch)
    bits = max(1, (len(key) - 1).bit_length())
    if span * 2.0**bits < 2.0**62:
        # (key, index) packed in one int64 and sorted unstably: all distinct, so the order is the
        # stable one, at the speed of numpy's SIMD sort (4x a stable argsort here)
        packed = (key << bits) | np.arange(len(key))
        packed.sort()
        order = packed & ((1 << bits) - 1)
    else:
        order = np.argsort(key, kind="stable")
    means, counts = voxel_means(np.ascontiguousarray(points.numpy()), key, order, batch, len(lengths))
    return torch.from_numpy(means), torch.from_numpy(counts)
