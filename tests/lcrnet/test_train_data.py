"""Training data pieces: augmentation keeps the ground truth consistent; pair mixing; negatives."""

from __future__ import annotations

import numpy as np
import pytest

from lcr_core import se3
from lcr_core.errors import ConfigError, DataError
from lcr_core.lcrnet import augment as aug
from lcr_core.lcrnet import train_data as td


def test_augmented_pair_keeps_the_transform_consistent():
    rng = np.random.default_rng(0)
    a = rng.uniform(-20, 20, (500, 3)).astype(np.float32)
    T = se3.make(se3.rot_z(0.3), (4.0, -1.0, 0.2))
    b = se3.transform_points(T, a.astype(np.float64)).astype(np.float32)
    settings = aug.AugmentSettings(noise=0.0)
    yaws, scales = [], []
    for seed in range(20):
        a2, b2, T2 = aug.augment_pair(a, b, T, np.random.default_rng(seed), settings)
        assert np.abs(se3.transform_points(T2, a2.astype(np.float64)) - b2).max() < 1e-3
        scales.append(np.linalg.norm(b2[1] - b2[0]) / np.linalg.norm(b[1] - b[0]))
        yaws.append(np.degrees(se3.yaw(T2 @ np.linalg.inv(T))) % 360)
    assert 0.8 <= min(scales) and max(scales) <= 1.2 and max(scales) - min(scales) > 0.1
    assert max(yaws) - min(yaws) > 90  # the yaw of the augmented cloud spans the circle, not a few degrees


def test_noise_and_disabled_augmentation():
    rng = np.random.default_rng(1)
    a = rng.uniform(-5, 5, (200, 3)).astype(np.float32)
    off = aug.AugmentSettings(enabled=False)
    a2, b2, T2 = aug.augment_pair(a, a, np.eye(4), rng, off)
    assert a2 is a and np.array_equal(T2, np.eye(4))
    only_noise = aug.AugmentSettings(yaw_deg=0.0, shift=0.0, scale=[1.0, 1.0], noise=0.005)
    a3 = aug.augment_cloud(a, rng, only_noise)
    d = np.abs(a3 - a)
    assert d.max() <= 0.005 + 1e-6 and d.max() > 0.003


def test_epoch_order_mixes_loop_pairs_and_is_reproducible():
    rows = np.c_[np.zeros(100), np.arange(100), np.arange(100)].astype(np.int64)
    is_loop = np.arange(100) < 10  # 10 loop pairs, 90 continuous
    pairs = td.PairSet(rows, is_loop)
    order = td.epoch_order(pairs, 3, 0, 40, 0.5)
    assert len(order) == 40 and is_loop[order].sum() == 20
    assert np.array_equal(order, td.epoch_order(pairs, 3, 0, 40, 0.5))
    assert not np.array_equal(order, td.epoch_order(pairs, 4, 0, 40, 0.5))
    natural = td.epoch_order(pairs, 0, 0, None, None)
    assert sorted(natural.tolist()) == list(range(100))


def test_negatives_are_far_or_from_another_sequence(tmp_path):
    poses = np.stack([se3.make(translation=(10.0 * k, 0, 0)) for k in range(10)])
    seq = td.SequenceData("s", tmp_path, poses, np.arange(10.0), np.arange(10))
    places = td.PlaceIndex(np.c_[np.zeros(10), np.arange(10)].astype(np.int64), [np.zeros(0, np.int64)] * 10, [seq],
                           negative_distance=35.0)
    neg = places.sample_negatives(0, 50, np.random.default_rng(0))
    assert set(neg.tolist()) == {4, 5, 6, 7, 8, 9}
    with pytest.raises(DataError, match="negative"):
        td.PlaceIndex(places.scans, places.positives, [seq], 500.0).sample_negatives(0, 1, np.random.default_rng(0))


def _elevation_deg(points: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(points[:, 2], np.linalg.norm(points[:, :2], axis=1)))


def test_a_source_can_swap_the_sensor(tmp_path):
    settings = td.DataSettings(cache_dir=str(tmp_path))
    base = {"preset": "sim-demo", "stride": 200, "azimuths": 128}
    own = td.prepare(base, settings)
    swapped = td.prepare({**base, "sensor": "hdl32"}, settings)
    assert swapped.name == "sim-demo-seeddefault-hdl32" and own.name == "sim-demo-seeddefault"
    assert swapped.root != own.root and np.allclose(swapped.poses, own.poses)
    # HDL-64E looks at most 2 degrees up, HDL-32E up to 10.7: walls above the sensor appear only in the latter
    assert _elevation_deg(own.points(0)).max() < 3.0 < _elevation_deg(swapped.points(0)).max()


def test_bad_sensor_entries_name_the_problem(tmp_path):
    settings = td.DataSettings(cache_dir=str(tmp_path))
    with pytest.raises(ConfigError, match="unknown sensor 'vlp99'.*hdl64"):
        td.prepare({"preset": "sim-demo", "sensor": "vlp99"}, settings)
    with pytest.raises(ConfigError, match="'sensor' needs a simulated sequence"):
        td.prepare({"kitti": str(tmp_path), "sensor": "hdl32"}, settings)


def test_a_randomized_source_is_cached_by_its_spec_and_presets_keep_their_key(monkeypatch, tmp_path):
    import dataclasses

    from lcr_core.data.sim import randomized

    settings = td.DataSettings(cache_dir=str(tmp_path))
    entry = {"preset": "rand-train-3", "stride": 6}
    root, params = td.cache_root(entry, 6, settings)
    assert root == td.cache_root(dict(entry), 6, settings)[0] and "spec" in params
    spec = randomized.randomized_spec("rand-train-3")
    # the same name drawn differently (a generator change) must not reuse the cached frames
    monkeypatch.setattr(randomized, "randomized_spec", lambda name: dataclasses.replace(spec, speed=spec.speed + 1.0))
    assert td.cache_root(entry, 6, settings)[0] != root
    _, preset_params = td.cache_root({"preset": "sim-demo", "stride": 5}, 5, settings)
    assert "spec" not in preset_params  # the presets' cache folders are named as before


def test_a_preset_range_becomes_one_entry_per_number_in_order():
    entries = [{"preset": "rand-train-2..4", "stride": 6}, {"preset": "sim-town-00", "seed": 100},
               {"kitti": "/data/kitti", "sequence": "00"}]
    out = td.expand_sources(entries)
    assert [e.get("preset") for e in out] == ["rand-train-2", "rand-train-3", "rand-train-4", "sim-town-00", None]
    assert all(e["stride"] == 6 for e in out[:3]) and out[3] == entries[1] and out[4] == entries[2]
    assert td.expand_sources([{"preset": "rand-val-1..1"}]) == [{"preset": "rand-val-1"}]
    with pytest.raises(ConfigError, match=r"train\.data\.val\[0\].*'rand-val-3\.\.1' runs backwards"):
        td.expand_sources([{"preset": "rand-val-3..1"}], "train.data.val")
