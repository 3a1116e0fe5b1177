"""One point per voxel: shared by the LOAM front-ends and relocalization's observability test."""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # optional: np.unique does the same
    numba = None


def _first_of_each(keys: np.ndarray) -> np.ndarray:
    """Ascending indices of the first occurrence of each distinct key (np.unique's return_index,
    sorted), by one pass over an open-addressing hash table instead of a sort."""
    n = keys.shape[0]
    size = 16
    while size < 2 * n:
        size *= 2
    shift = np.uint64(64 - int(np.log2(size)))
    table = np.full(size, -1, dtype=np.int64)  # the index of the first point of the key in each slot
    keep = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        slot = np.int64((np.uint64(keys[i]) * np.uint64(0x9E3779B97F4A7C15)) >> shift)
        while True:
            j = table[slot]
            if j < 0:
                table[slot] = i
                keep[m] = i
                m += 1
                break
            if keys[j] == keys[i]:
                break
            slot = (slot + 1) & (size - 1)
    return keep[:m]


first_of_each = numba.njit(cache=True, nogil=True)(_first_of_each) if numba is not None else None


def voxel_downsample(points: np.ndarray, voxel: float, extra: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """One point per voxel (the first one seen), with the same selection applied to `extra`."""
    if voxel <= 0 or len(points) == 0:
        return points, extra
    keys = np.floor(points / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    packed = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]  # 1-D keys
    if first_of_each is not None:
        keep = first_of_each(packed)
    else:
        _, keep = np.unique(packed, return_index=True)
        keep.sort()
    return np.take(points, keep, axis=0), (None if extra is None else extra[keep])
