"""Saved keyframe maps: the round trip, damaged files, the refusal of pickles, relocalization in one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lcr_core import cli, config, se3
from lcr_core.errors import DataError
from lcr_core.registry import load_registry
from lcr_core.slam import mapfile
from lcr_core.slam import run as slam_run


def _saved(k=5, seed=0) -> mapfile.SavedMap:
    rng = np.random.default_rng(seed)
    sizes = rng.integers(10, 50, k)
    return mapfile.SavedMap(
        ids=np.arange(k), scan_index=np.arange(k) * 3, timestamp=np.arange(k) * 0.3 + 1e-9,
        pose=np.stack([se3.make(se3.rot_z(0.1 * i), (i, 2.0 * i, 0.1)) for i in range(k)]),
        degenerate=np.arange(k) % 2 == 0, min_eigenvalue=rng.random(k), descriptor_ids=np.arange(0, k, 2),
        descriptors=rng.random((len(range(0, k, 2)), 8)).astype(np.float32),
        points=rng.normal(size=(int(sizes.sum()), 3)).astype(np.float32),
        offsets=np.concatenate([[0], np.cumsum(sizes)]), voxel=0.4, config={"retrieval": {"name": "scan_context"}})


def test_a_saved_map_loads_back_with_the_same_arrays(tmp_path):
    saved = _saved()
    mapfile.save_map(tmp_path / "map", _saved(3, seed=1))  # an older map there is replaced
    mapfile.save_map(tmp_path / "map", saved)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map"]  # no temporary left over
    assert sorted(p.name for p in (tmp_path / "map").iterdir()) == ["clouds.npz", "descriptors.npz",
                                                                    "keyframes.npz", "map.json"]
    loaded = mapfile.load_map(tmp_path / "map")
    for name in ("ids", "scan_index", "timestamp", "pose", "degenerate", "min_eigenvalue", "descriptor_ids",
                 "descriptors", "points", "offsets"):
        a, b = getattr(saved, name), getattr(loaded, name)
        assert a.shape == b.shape and np.array_equal(a, b), name
    assert loaded.voxel == 0.4 and loaded.config == saved.config
    np.testing.assert_array_equal(loaded.cloud(2), saved.points[saved.offsets[2]:saved.offsets[3]])


@pytest.mark.parametrize("name", ["map.json", "keyframes.npz", "descriptors.npz", "clouds.npz"])
def test_a_truncated_map_file_is_a_one_line_error_naming_it(tmp_path, capsys, name):
    mapfile.save_map(tmp_path / "map", _saved())
    path = tmp_path / "map" / name
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(DataError, match=name):
        mapfile.load_map(tmp_path / "map")
    scan = tmp_path / "scan.npy"
    np.save(scan, np.zeros((200, 3), np.float32))
    assert cli.main(["relocalize", str(tmp_path / "map"), str(scan)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lcr: error: ") and name in err and "\n" not in err


class _Payload:
    """What a malicious map could hide in an object array: unpickling it would create `path`."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


def test_a_map_holding_a_pickle_is_refused_without_running_it(tmp_path):
    mapfile.save_map(tmp_path / "map", _saved())
    sentinel = tmp_path / "code_ran"
    objects = np.empty(3, dtype=object)
    objects[:] = [_Payload(sentinel), 1, 2]
    with open(tmp_path / "map" / "descriptors.npz", "wb") as fh:
        np.savez(fh, ids=np.arange(3), descriptors=objects)
    with pytest.raises(DataError, match=r"descriptors.npz: holds an object array \(a pickle\)"):
        mapfile.load_map(tmp_path / "map")
    assert not sentinel.exists()


def test_a_scan_of_the_second_lap_is_relocalized_in_a_map_of_the_first(tmp_path, capsys):
    out = tmp_path / "run"
    cfg = config.compose("aloam_sc_icp", [f"dataset.cache_dir={tmp_path / 'sim'}", "dataset.frames=240",
                                          "dataset.azimuths=512", "dataset.progress=false", "system.progress=false",
                                          "system.max_frames=195", f"output_dir={out}", "save_map=true"])
    slam_run.run(cfg)  # lap 1 of sim-demo: 195 scans
    saved = mapfile.load_map(out / "map")
    assert len(saved) > 50 and len(saved.descriptor_ids) == len(saved) and saved.voxel == 0.4
    assert saved.scan_index.max() < 195
    registry = load_registry()
    dataset = registry.build("dataset", cfg.dataset)
    gt = dataset.ground_truth()
    for index in (205, 230):  # lap 2 runs 1 m further right
        scan = dataset[index]
        path = tmp_path / f"{index}.npy"
        np.save(path, np.column_stack([scan.points, scan.intensity]) if scan.intensity is not None else scan.points)
        assert cli.main(["relocalize", str(out / "map"), str(path)]) == 0
        result = json.loads(capsys.readouterr().out)
        assert result["localized"] and result["keyframe"] is not None and result["seconds"] > 0
        pose = np.asarray(result["pose"])
        err = se3.invert(gt[index]) @ pose
        assert np.linalg.norm(err[:3, 3]) < 0.3, result
        assert np.degrees(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1))) < 1.0, result
    # The default stops at the first verified candidate in retrieval order; --exhaustive registers all
    # of them and keeps the best score; the result does not depend on how many run at a time.
    first = mapfile.relocalize(out / "map", dataset[230])
    assert first["localized"]
    tried = [c for c in first["candidates"] if "score" in c]
    assert tried[-1]["accepted"] and not any(c["accepted"] for c in tried[:-1])
    assert all(c["reason"].startswith("not tried") for c in first["candidates"][len(tried):])
    serial = mapfile.relocalize(out / "map", dataset[230], exhaustive=True)
    parallel = mapfile.relocalize(out / "map", dataset[230], exhaustive=True, workers=2)
    assert all("score" in c or c.get("reason") == "distance" for c in serial["candidates"])
    assert serial["score"] == max(c["score"] for c in serial["candidates"] if c.get("accepted"))
    assert serial["score"] >= first["score"]
    # threads may sum floats in another order: the same decisions, numbers equal to rounding
    assert parallel["keyframe"] == serial["keyframe"]
    assert [c.get("accepted") for c in parallel["candidates"]] == [c.get("accepted") for c in serial["candidates"]]
    assert parallel["score"] == pytest.approx(serial["score"], abs=1e-9)
    np.testing.assert_allclose(parallel["pose"], serial["pose"], atol=1e-6)
