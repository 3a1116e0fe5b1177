"""The LOAM matcher's line and plane fits, compiled with Numba: one pass per neighbourhood instead of
a dozen numpy passes over (M, k, 3) arrays (the matcher fits ~4,500 neighbourhoods per association,
30 times a scan; numpy spent 15 ms a scan on it, mostly in call overhead).

The arithmetic follows loam.py's numpy path (linalg3.covariances / eigvalsh3 / eigvec3,
loam._perpendiculars) operation by operation, with numpy's summation orders, so both give the same
fits (the trigonometric functions may differ in the last bit; tests compare the two).
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # optional: loam.py keeps its numpy path
    numba = None


def _moments(nb: np.ndarray, m: int, c: np.ndarray, centred: np.ndarray, cov: np.ndarray) -> None:
    """Centroid, centred points and covariance of neighbourhood m, summed as numpy sums them: the
    mean over the neighbour axis row by row; the covariance's mean over a contiguous axis as the
    first term plus the sequential sum of the others."""
    k = nb.shape[1]
    for d in range(3):
        s = nb[m, 0, d]
        for j in range(1, k):
            s += nb[m, j, d]
        c[d] = s / k
    for j in range(k):
        for d in range(3):
            centred[j, d] = nb[m, j, d] - c[d]
    for a in range(3):
        for b in range(a, 3):
            rest = 0.0
            for j in range(1, k):
                rest += centred[j, a] * centred[j, b]
            cov[a, b] = (centred[0, a] * centred[0, b] + rest) / k
            cov[b, a] = cov[a, b]


def _eigenvalues(cov: np.ndarray, vals: np.ndarray) -> None:
    """Ascending eigenvalues of a symmetric 3x3 (linalg3.eigvalsh3's trigonometric solution)."""
    a, b, c = cov[0, 0], cov[1, 1], cov[2, 2]
    d, e, f = cov[0, 1], cov[1, 2], cov[0, 2]
    q = (a + b + c) / 3.0
    p = math.sqrt(max(((a - q) * (a - q) + (b - q) * (b - q) + (c - q) * (c - q) + 2.0 * (d * d + e * e + f * f)) / 6.0,
                      1e-300))
    A, B, C, D, E, F = (a - q) / p, (b - q) / p, (c - q) / p, d / p, e / p, f / p
    half_det = (A * (B * C - E * E) - D * (D * C - E * F) + F * (D * E - B * F)) / 2.0
    phi = math.acos(min(max(half_det, -1.0), 1.0)) / 3.0
    largest = q + 2.0 * p * math.cos(phi)
    smallest = q + 2.0 * p * math.cos(phi + 2.0 * np.pi / 3.0)
    vals[0] = smallest
    vals[1] = 3.0 * q - smallest - largest
    vals[2] = largest


def _eigenvector(cov: np.ndarray, lam: float, out: np.ndarray, r: np.ndarray, cands: np.ndarray) -> None:
    """Unit null direction of cov - lam I: its rows' longest cross product (linalg3.eigvec3); r and
    cands are (3, 3) scratch arrays."""
    for a in range(3):
        for b in range(3):
            r[a, b] = cov[a, b] - lam if a == b else cov[a, b]
    best, best_sq = 0, -1.0
    for t in range(3):  # rows (0, 1), (0, 2), (1, 2)
        u, v = (0, 0, 1)[t], (1, 2, 2)[t]
        cands[t, 0] = r[u, 1] * r[v, 2] - r[u, 2] * r[v, 1]
        cands[t, 1] = r[u, 2] * r[v, 0] - r[u, 0] * r[v, 2]
        cands[t, 2] = r[u, 0] * r[v, 1] - r[u, 1] * r[v, 0]
        sq = (cands[t, 0] * cands[t, 0] + cands[t, 1] * cands[t, 1]) + cands[t, 2] * cands[t, 2]
        if sq > best_sq:
            best, best_sq = t, sq
    norm = math.sqrt(max(best_sq, 1e-300))
    for d in range(3):
        out[d] = cands[best, d] / norm


def _fit_planes(nb: np.ndarray, plane_tolerance: float, planarity: float):
    """(M,) planar, (M, 3) normals, (M, 3) centroids of (M, k, 3) neighbourhoods: planar when the
    points lie within plane_tolerance of the plane and the smallest eigenvalue is below planarity
    times the middle one."""
    n_m, k = nb.shape[0], nb.shape[1]
    good = np.zeros(n_m, dtype=np.bool_)
    normals = np.empty((n_m, 3))
    centroids = np.empty((n_m, 3))
    centred = np.empty((k, 3))
    cov, r, cands = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    vals = np.empty(3)
    for m in range(n_m):
        _moments(nb, m, centroids[m], centred, cov)
        _eigenvalues(cov, vals)
        _eigenvector(cov, vals[0], normals[m], r, cands)
        thick = 0.0
        for j in range(k):
            t = abs((centred[j, 0] * normals[m, 0] + centred[j, 1] * normals[m, 1]) + centred[j, 2] * normals[m, 2])
            thick = max(thick, t)
        good[m] = thick < plane_tolerance and vals[0] < planarity * vals[1]
    return good, normals, centroids


def _fit_lines(nb: np.ndarray, line_ratio: float):
    """(M,) linear, (M, 3) and (M, 3) two unit directions perpendicular to the line and each other,
    (M, 3) centroids: linear when the largest eigenvalue exceeds line_ratio times the middle one."""
    n_m, k = nb.shape[0], nb.shape[1]
    good = np.zeros(n_m, dtype=np.bool_)
    e1 = np.zeros((n_m, 3))
    e2 = np.zeros((n_m, 3))
    centroids = np.empty((n_m, 3))
    centred = np.empty((k, 3))
    cov, r, cands = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    vals = np.empty(3)
    line = np.empty(3)
    for m in range(n_m):
        _moments(nb, m, centroids[m], centred, cov)
        _eigenvalues(cov, vals)
        good[m] = vals[2] > line_ratio * max(vals[1], 1e-12)
        if not good[m]:
            continue
        _eigenvector(cov, vals[2], line, r, cands)
        h = 0  # the axis of the smallest |component| (the first of equals, as argmin)
        for d in range(1, 3):
            if abs(line[d]) < abs(line[h]):
                h = d
        # e1 = line x unit(h), normalised; e2 = line x e1
        hx, hy, hz = (1.0 if h == 0 else 0.0), (1.0 if h == 1 else 0.0), (1.0 if h == 2 else 0.0)
        x = line[1] * hz - line[2] * hy
        y = line[2] * hx - line[0] * hz
        z = line[0] * hy - line[1] * hx
        norm = math.sqrt(x * x + (y * y + z * z))
        e1[m, 0], e1[m, 1], e1[m, 2] = x / norm, y / norm, z / norm
        e2[m, 0] = line[1] * e1[m, 2] - line[2] * e1[m, 1]
        e2[m, 1] = line[2] * e1[m, 0] - line[0] * e1[m, 2]
        e2[m, 2] = line[0] * e1[m, 1] - line[1] * e1[m, 0]
    return good, e1, e2, centroids


if numba is not None:
    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    _moments, _eigenvalues, _eigenvector = _jit(_moments), _jit(_eigenvalues), _jit(_eigenvector)
    fit_planes, fit_lines = _jit(_fit_planes), _jit(_fit_lines)
else:
    fit_planes = fit_lines = None
