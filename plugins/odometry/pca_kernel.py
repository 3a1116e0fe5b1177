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

