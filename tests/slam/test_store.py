"""The keyframe scan store: eviction to disk, reading back the same arrays, the memory budget."""

import io

import numpy as np
import pytest

from lcr_core import se3
from lcr_core.errors import ConfigError, DataError
from lcr_core.registry import load_registry
from lcr_core.slam import checkpoint
from lcr_core.slam.keyframe_map import KeyframeMap
from lcr_core.slam.store import ScanStore, StoredKeyframe, parse_size, scan_bytes, set_mmap_threshold
from lcr_core.types import Scan


def _scan(i, n=1000, intensity=True):
    rng = np.random.default_rng(i)
    return Scan(rng.normal(size=(n, 3)).astype(np.float32) * 30,
                rng.random(n).astype(np.float32) if intensity else None, timestamp=0.1 * i + 1e-7, index=10 + i)


def _same(a, b):
    assert np.array_equal(a.points, b.points) and a.points.dtype == b.points.dtype == np.float32
    assert (a.intensity is None) == (b.intensity is None)
    if a.intensity is not None:
        assert np.array_equal(a.intensity, b.intensity)
    assert a.timestamp == b.timestamp and a.index == b.index


@pytest.mark.parametrize("intensity", [True, False])
def test_an_evicted_scan_reads_back_as_the_same_arrays(tmp_path, intensity):
    scans = [_scan(i, intensity=intensity) for i in range(6)]
    store = ScanStore(budget=2 * scan_bytes(scans[0]), directory=tmp_path)
    for i, scan in enumerate(scans):
        store.put(i, scan)
    assert store.count_in_memory == 2 and not store.in_memory(0) and store.spilled == 4
    assert sorted(p.name for p in tmp_path.glob("*.npy")) == [f"kf_{i:06d}.npy" for i in range(4)]
    assert not list(tmp_path.glob("*.tmp"))  # written to a temporary name, then renamed
    for i in (0, 3, 5, 0):
        _same(store.get(i), scans[i])
    assert store.loaded == 4  # each was on disk when asked for
    assert store.spilled == 6  # 4 and 5 written when evicted; the others had their files already
    store.close()
    assert not list(tmp_path.glob("*.npy"))


def test_the_budget_bounds_the_scans_in_memory(tmp_path):
    size = scan_bytes(_scan(0))
    store = ScanStore(budget=int(3.5 * size), directory=tmp_path)
    for i in range(40):
        store.put(i, _scan(i))
        assert store.bytes_in_memory <= store.budget
    assert store.count_in_memory == 3 and len(store) == 40
    assert [store.in_memory(i) for i in range(36, 40)] == [False, True, True, True]
    store.get(5)  # recently used: kept, the oldest of the others goes
    assert store.in_memory(5) and not store.in_memory(37) and store.count_in_memory == 3


def test_no_budget_keeps_everything_and_writes_nothing(tmp_path):
    store = ScanStore(budget=None, directory=tmp_path / "kf")
    for i in range(10):
        store.put(i, _scan(i))
    assert store.count_in_memory == 10 and store.spilled == 0 and not (tmp_path / "kf").exists()


def test_a_budget_smaller_than_one_keyframe_is_a_clear_error(tmp_path):
    store = ScanStore(budget=1000, directory=tmp_path, label="system.memory_budget")
    with pytest.raises(ConfigError, match=r"system.memory_budget=1 kB is smaller than one keyframe scan"):
        store.put(0, _scan(0))


@pytest.mark.parametrize("text, size", [("1.5GB", 1_500_000_000), ("512MiB", 512 * 2**20), ("2e6", 2_000_000),
                                        (4096, 4096), ("64 kB", 64_000), (None, None), ("none", None)])
def test_sizes_parse(text, size):
    assert parse_size(text, "system.memory_budget") == size


@pytest.mark.parametrize("text", ["lots", "1.5 GBs", "-1GB", "0", True])
def test_a_bad_size_names_the_key_and_the_value(text):
    with pytest.raises(ConfigError, match=r"system.memory_budget=.*" + str(text)[:2]):
        parse_size(text, "system.memory_budget")


def test_a_damaged_spill_file_is_a_data_error_naming_it(tmp_path):
    store = ScanStore(budget=scan_bytes(_scan(0)), directory=tmp_path)
    store.put(0, _scan(0))
    store.put(1, _scan(1))
    path = store.path(0)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(DataError, match="kf_000000.npy"):
        store.get(0)


def test_keyframes_in_a_map_read_their_scans_back_and_checkpoint_without_them(tmp_path):
    scans = [_scan(i, n=20000) for i in range(8)]
    store = ScanStore(budget=2 * scan_bytes(scans[0]), directory=tmp_path)
    kmap = KeyframeMap(load_registry().build("backend", {"name": "isam2"}), store)
    for i, scan in enumerate(scans):
        kf = kmap.new_keyframe(i, scan.index, scan, se3.make(translation=(i, 0, 0)), timestamp=scan.timestamp)
        assert isinstance(kf, StoredKeyframe)
        kmap.add(kf, None if i == 0 else se3.make(translation=(1.0, 0, 0)), None)
    assert store.count_in_memory == 2
    _same(kmap.keyframes[1].scan, scans[1])
    path = tmp_path / "checkpoint.npz"
    checkpoint.save(path, {}, kmap.state_dict({}))
    assert path.stat().st_size < scan_bytes(scans[0])  # no scan in a checkpoint
    again = KeyframeMap(load_registry().build("backend", {"name": "isam2"}), ScanStore(
        budget=2 * scan_bytes(scans[0]), directory=tmp_path / "again"))
    again.load_state_dict(checkpoint.state_of(path, checkpoint.read(path)), {})
    assert again.store.count_in_memory == 0 and all(kf.scan is None for kf in again.keyframes)
    again.restore_scans(lambda index: scans[index - 10])
    assert again.store.count_in_memory == 2
    for kf, scan in zip(again.keyframes, scans, strict=True):
        _same(kf.scan, scan)


def test_a_slam_run_gives_the_same_results_with_a_tiny_budget_and_without_one(tmp_path):
    from lcr_core import config
    from lcr_core.slam import run as slam_run

    common = [f"dataset.cache_dir={tmp_path / 'sim'}", "dataset.frames=80", "dataset.azimuths=512",
              "dataset.progress=false", "system.progress=false", "loop_closing.exclude_recent=8",
              "loop_closing.rate_hz=0", "loop_closing.rho_s=0.6",
              "system.mode=sync"]  # the comparison is to the last bits: no thread timing in it
    summaries = {}
    for budget in ("null", "1MB"):
        cfg = config.compose("aloam_sc_icp", [*common, f"output_dir={tmp_path / budget}",
                                              f"system.memory_budget={budget}"])
        summaries[budget] = slam_run.run(cfg)
    tiny = summaries["1MB"]["keyframe_scans"]
    assert tiny["in_memory_bytes"] <= 1e6 and tiny["spilled"] > 20 and tiny["loaded"] > 0
    assert summaries["null"]["keyframe_scans"]["spilled"] == 0
    assert summaries["null"]["loops_candidates"] == summaries["1MB"]["loops_candidates"] > 0
    # Scans read back are the same arrays, so the runs agree as two runs without a budget do: to the
    # last bits of a float at most (two sync runs, nothing spilled, differed by 1e-19 once: threaded
    # reductions in the libraries), and on every loop decision exactly.
    a, b = (np.loadtxt(tmp_path / budget / "poses.txt") for budget in ("null", "1MB"))
    assert a.shape == (80, 12) and np.allclose(a, b, rtol=0, atol=1e-9)
    rows = [[line.split(",")[:5] for line in (tmp_path / budget / "loops.csv").read_text().splitlines()]
            for budget in ("null", "1MB")]
    assert rows[0] == rows[1]
    assert not list((tmp_path / "1MB" / "state" / "keyframes").glob("*.npy"))  # removed after the run


def test_a_resumed_run_reads_its_keyframe_scans_back_into_a_tiny_budget(tmp_path):
    from lcr_core import config
    from lcr_core.slam import run as slam_run

    out = tmp_path / "run"
    common = [f"dataset.cache_dir={tmp_path / 'sim'}", "dataset.frames=50", "dataset.azimuths=512",
              "dataset.progress=false", "system.progress=false", "system.checkpoint_every=20",
              "loop_closing.exclude_recent=8", "loop_closing.rate_hz=0", "loop_closing.rho_s=0.6", f"output_dir={out}"]
    full = slam_run.run(config.compose("aloam_sc_icp", [*common, "system.memory_budget=null"]))
    poses = (out / "poses.txt").read_text()
    assert (out / "state" / "checkpoint.npz").is_file()  # the one at scan 40 is left over: resume from it
    resumed = slam_run.run(config.compose("aloam_sc_icp", [*common, "system.memory_budget=1MB", "resume=true"]))
    assert resumed["keyframe_scans"]["spilled"] > 10 and resumed["keyframes"] == full["keyframes"]
    assert resumed["loops_candidates"] == full["loops_candidates"]
    a, b = np.loadtxt(io.StringIO(poses)), np.loadtxt(out / "poses.txt")
    assert np.abs(a[:, [3, 7, 11]] - b[:, [3, 7, 11]]).max() < 0.01


def test_the_mmap_threshold_reaches_glibc_and_a_bad_size_names_its_key():
    import platform

    if platform.libc_ver()[0] == "glibc":
        assert set_mmap_threshold("128KiB") is True
    assert set_mmap_threshold(None) is False  # the C library's own default stays
    with pytest.raises(ConfigError, match="system.mmap_threshold='lots'"):
        set_mmap_threshold("lots")
