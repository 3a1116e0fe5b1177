"""Neighbourhood PCA normals as one compiled loop (Numba).

The same closed-form 3x3 eigen-solution as linalg3, one neighbourhood at a time: kiss_icp's
degeneracy measure runs it on ~500 neighbourhoods of 7 points per scan, where numpy's per-call
overhead on (M, 7, 3) arrays cost ~0.9 ms and this costs ~0.1 ms (bench_odometry: the plugin's
overhead over kiss-icp itself is what issue 8 bounds).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _normal(cloud, row, planarity, min_spread_sq, out):  # pragma: no cover - compiled
    k = row.shape[0]
    cx = cy = cz = 0.0
    for j in range(k):
        p = cloud[row[j]]
        cx += p[0]
        cy += p[1]
        cz += p[2]
    cx, cy, cz = cx / k, cy / k, cz / k
    a = b = c = d = e = f = 0.0
    for j in range(k):
        p = cloud[row[j]]
        x, y, z = p[0] - cx, p[1] - cy, p[2] - cz
        a += x * x
        b += y * y
        c += z * z
        d += x * y
        e += y * z
        f += x * z
    a, b, c, d, e, f = a / k, b / k, c / k, d / k, e / k, f / k
    q = (a + b + c) / 3.0
    p2 = ((a - q) ** 2 + (b - q) ** 2 + (c - q) ** 2 + 2.0 * (d * d + e * e + f * f)) / 6.0
    pp = math.sqrt(max(p2, 1e-300))
    A, B, C, D, E, F = (a - q) / pp, (b - q) / pp, (c - q) / pp, d / pp, e / pp, f / pp
    half_det = (A * (B * C - E * E) - D * (D * C - E * F) + F * (D * E - B * F)) / 2.0
    phi = math.acos(min(max(half_det, -1.0), 1.0)) / 3.0
    largest = q + 2.0 * pp * math.cos(phi)
    smallest = q + 2.0 * pp * math.cos(phi + 2.0 * math.pi / 3.0)
    middle = 3.0 * q - smallest - largest
    # Null direction of C - smallest I: the longest cross product of two of its rows.
    r0 = (a - smallest, d, f)
    r1 = (d, b - smallest, e)
    r2 = (f, e, c - smallest)
    best, bx, by, bz = -1.0, 0.0, 0.0, 0.0
    for u, v in ((r0, r1), (r0, r2), (r1, r2)):
        x = u[1] * v[2] - u[2] * v[1]
        y = u[2] * v[0] - u[0] * v[2]
        z = u[0] * v[1] - u[1] * v[0]
        sq = x * x + y * y + z * z
        if sq > best:
            best, bx, by, bz = sq, x, y, z
    norm = math.sqrt(max(best, 1e-300))
    out[0], out[1], out[2] = bx / norm, by / norm, bz / norm
    return smallest < planarity * middle and middle > min_spread_sq * largest


@numba.njit(cache=True, nogil=True)
def pca_normals_at(cloud, idx, planarity, min_spread):  # pragma: no cover - compiled
    """Normals (M, 3) and planarity mask (M,) of the neighbourhoods cloud[idx[m]] (idx (M, k))."""
    m = idx.shape[0]
    normals = np.zeros((m, 3))
    ok = np.zeros(m, np.bool_)
    for i in range(m):
        ok[i] = _normal(cloud, idx[i], planarity, min_spread * min_spread, normals[i])
    return normals, ok


@numba.njit(cache=True, nogil=True)
def knn_in_radius(cloud, queries, k, radius):  # pragma: no cover - compiled
    """Indices (M, k) of the k nearest points of `cloud` to each query, nearest first (ties by lower
    index), padded with len(cloud), and whether all k lie within `radius` (strictly, in squared
    distance, as scipy's distance_upper_bound): cKDTree.query(queries, k, distance_upper_bound=radius)
    without the tree. Cells of side >= `radius` hold the points (a counting sort into a dense table),
    so a query looks at the 27 cells around its own."""
    m, n = queries.shape[0], cloud.shape[0]
    idx = np.full((m, k), n, np.int64)
    full = np.zeros(m, np.bool_)
    if n == 0 or m == 0:
        return idx, full
    lo = np.empty(3)
    span = np.empty(3)
    for d in range(3):
        lo[d] = min(cloud[:, d].min(), queries[:, d].min())
        span[d] = max(cloud[:, d].max(), queries[:, d].max()) - lo[d]
    cell = radius  # cells at least `radius` wide: the 27 around a query's cover its ball
    dims = np.empty(3, np.int64)
    while True:  # one empty cell of margin on each side, so the 27 never leave the table
        for d in range(3):
            dims[d] = int(span[d] / cell) + 3
        cells = dims[0] * dims[1] * dims[2]
        if cells <= 8 * (n + m) + 1_000_000:  # a sparse cloud in a huge box: fewer, larger cells
            break
        cell *= 2.0
    for d in range(3):
        lo[d] -= cell
    keys = np.empty(n, np.int64)
    for i in range(n):
        keys[i] = ((int((cloud[i, 0] - lo[0]) / cell) * dims[1] + int((cloud[i, 1] - lo[1]) / cell)) * dims[2]
                   + int((cloud[i, 2] - lo[2]) / cell))
    start = np.zeros(cells + 1, np.int64)
    for i in range(n):
        start[keys[i] + 1] += 1
    for c in range(cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(n, np.int64)
    for i in range(n):  # in index order within a cell
        members[fill[keys[i]]] = i
        fill[keys[i]] += 1
    r2 = radius * radius
    best_d = np.empty(k)
    for q in range(m):
        x, y, z = queries[q, 0], queries[q, 1], queries[q, 2]
        cx, cy, cz = int((x - lo[0]) / cell), int((y - lo[1]) / cell), int((z - lo[2]) / cell)
        found = 0
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                base = ((cx + dx) * dims[1] + cy + dy) * dims[2] + cz
                for j in range(start[base - 1], start[base + 2]):  # the three cells along z are contiguous
                    i = members[j]
                    ex, ey, ez = cloud[i, 0] - x, cloud[i, 1] - y, cloud[i, 2] - z
                    d2 = ex * ex + ey * ey + ez * ez
                    if d2 >= r2 or (found == k and (d2 > best_d[k - 1] or (d2 == best_d[k - 1] and i > idx[q, k - 1]))):
                        continue
                    pos = found if found < k else k - 1
                    while pos > 0 and (best_d[pos - 1] > d2 or (best_d[pos - 1] == d2 and idx[q, pos - 1] > i)):
                        best_d[pos] = best_d[pos - 1]
                        idx[q, pos] = idx[q, pos - 1]
                        pos -= 1
                    best_d[pos] = d2
                    idx[q, pos] = i
                    if found < k:
                        found += 1
        full[q] = found == k
    return idx, full
