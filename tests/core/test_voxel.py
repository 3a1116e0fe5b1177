"""voxel_downsample: one point per voxel, the first seen, in scan order (the compiled hash pass
against numpy's unique)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lcr_core.geometry import voxel


def _by_unique(points: np.ndarray, size: float) -> np.ndarray:
    keys = np.floor(points / size).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 400), spread=st.sampled_from([0.5, 3.0, 50.0]), size=st.sampled_from([0.1, 0.4, 1.0]),
       seed=st.integers(0, 2**31))
def test_first_point_of_each_voxel_in_scan_order(n, spread, size, seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-spread, spread, size=(n, 3))
    pts[::3] = np.round(pts[::3])  # exact repeats and voxel corners
    extra = np.arange(n)
    kept, kept_extra = voxel.voxel_downsample(pts, size, extra)
    expected = _by_unique(pts, size) if n else np.zeros(0, np.int64)
    assert np.array_equal(kept_extra, expected)
    assert np.array_equal(kept, pts[expected])


@pytest.mark.skipif(voxel.first_of_each is None, reason="numba is not installed: np.unique runs")
def test_hash_pass_equals_numpys_unique_on_a_large_cloud():
    rng = np.random.default_rng(1)
    keys = rng.integers(0, 5000, size=200_000)  # ~40 repeats of each key, some keys absent
    _, first = np.unique(keys, return_index=True)
    assert np.array_equal(voxel.first_of_each(keys), np.sort(first))
