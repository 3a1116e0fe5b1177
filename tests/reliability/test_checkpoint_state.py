"""The resume checkpoint's parts: each component's state through a checkpoint file, and the refusal
of truncated files, pickles and components that cannot be checkpointed."""

import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from lcr_core import config, se3
from lcr_core.errors import ConfigError, DataError
from lcr_core.hookspecs import hookimpl
from lcr_core.registry import load_registry
from lcr_core.slam import checkpoint as ckpt
from lcr_core.slam import run as slam_run
from lcr_core.slam.keyframe_map import KeyframeMap
from lcr_core.slam.loop_closing import LoopRecord
from lcr_core.slam.relocalization import RelocalizationRecord
from lcr_core.slam.store import ScanStore, scan_bytes
from lcr_core.slam.system import ScanRecord
from tests.reliability.test_resume import same_state

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    dataset = load_registry().build("dataset", {"name": "sim", "preset": "sim-demo",
                                                "cache_dir": str(tmp_path_factory.mktemp("sim")),
                                                "frames": 12, "azimuths": 512, "progress": False})
    return [dataset[i] for i in range(len(dataset))]


def _through_file(component, tmp_path, name="c.npz"):
    """A fresh state of `component` read back from a checkpoint file."""
    ckpt.save(tmp_path / name, {}, component.state_dict())
    return ckpt.state_of(tmp_path / name, ckpt.read(tmp_path / name))


@pytest.mark.parametrize("name", ["kiss_icp", "aloam", "floam"])
def test_an_odometry_continues_from_its_state_as_it_would_have(name, scans, tmp_path):
    registry = load_registry()
    first, second = (registry.build("odometry", {"name": name}) for _ in range(2))
    for scan in scans[:8]:
        first.register_frame(scan)
    second.load_state_dict(_through_file(first, tmp_path))
    a, b = first.state_dict(), second.state_dict()
    if name == "kiss_icp":  # kiss-icp's voxel map gives its points in hash order: the same points, in another order
        a["map"], b["map"] = (m[np.lexsort(m.T)] for m in (a["map"], b["map"]))
    assert same_state(a, b)
    for scan in scans[8:]:
        a, b = first.register_frame(scan), second.register_frame(scan)
        assert np.allclose(a.pose, b.pose, rtol=0, atol=1e-9) and a.degenerate == b.degenerate


def _graph(backend, nodes):
    for k in nodes:
        backend.add_node(k, se3.make(translation=(k, 0.1 * k, 0)))
        if k > 0:
            info = None if k % 2 else np.diag([400.0] * 3 + [100.0] * 3)
            backend.add_odometry(k - 1, k, se3.make(translation=(1.0, 0.0, 0.0)), info)


@pytest.mark.parametrize("name", ["isam2", "chain"])
def test_a_backend_rebuilt_from_its_factors_continues_to_the_same_poses(name, tmp_path):
    registry = load_registry()
    first, second = (registry.build("backend", {"name": name}) for _ in range(2))
    _graph(first, range(6))
    first.add_loop(0, 5, se3.make(translation=(5.2, 0.0, 0.0)), np.eye(6) * 50.0, robust=True)
    first.optimize()
    _graph(first, [6, 7])  # pending when the state is taken
    first.add_loop(1, 7, se3.make(translation=(6.1, 0.0, 0.0)), robust=False)
    second.load_state_dict(_through_file(first, tmp_path))
    a, b = first.state_dict(), second.state_dict()
    if name == "isam2":  # the rebuilt solver's estimate: the saved one plus a micrometre step (test_resume.py)
        assert np.abs(a.pop("estimate") - b.pop("estimate")).max() < 1e-6
    assert same_state(a, b)
    for backend in (first, second):
        _graph(backend, [8])
        backend.add_loop(2, 8, se3.make(translation=(5.9, 0.0, 0.0)), np.eye(6) * 50.0)
        backend.optimize()
    a, b = first.poses(), second.poses()
    assert a.keys() == b.keys() == set(range(9))
    # iSAM2 is rebuilt linearised at the saved estimate (test_resume.py): equal to micrometres
    assert max(np.abs(a[k] - b[k]).max() for k in a) < 1e-6


@pytest.mark.parametrize("settings", [{"index": "flat"}, {"index": "auto", "switch_at": 45},
                                      {"index": "auto", "switch_at": 45, "switch_to": "hnsw"}])
def test_scan_context_keeps_its_database(settings, tmp_path):
    registry = load_registry()
    first, second = (registry.build("retrieval", {"name": "scan_context", **settings}) for _ in range(2))
    rng = np.random.default_rng(0)
    descriptors = rng.random((60, 20, 60)).astype(np.float32)
    for key, desc in enumerate(descriptors[:50]):
        first.add(key, desc)
    second.load_state_dict(_through_file(first, tmp_path))
    assert len(second) == 50 and second._index.trained == first._index.trained
    for key, desc in enumerate(descriptors[50:], start=50):
        first.add(key, desc)
        second.add(key, desc)
    for query in descriptors[::7] + 0.01:
        assert first.query(query, k=3, exclude_recent=2) == second.query(query, k=3, exclude_recent=2)


def test_lcrnet_retrieval_keeps_its_database_not_its_network(tmp_path):
    if not (ROOT / "weights" / "lcrnet_sim.pt").is_file():
        pytest.skip("no shipped LCR-Net weights")
    registry = load_registry()
    first, second = (registry.build("retrieval", {"name": "lcrnet", "index": "auto", "switch_at": 45,
                                                  "checkpoint": str(ROOT / "weights" / "lcrnet_sim.pt")})
                     for _ in range(2))
    rng = np.random.default_rng(1)
    descriptors = rng.normal(size=(50, first.dim)).astype(np.float32)
    descriptors /= np.linalg.norm(descriptors, axis=1, keepdims=True)
    for key, desc in enumerate(descriptors):
        first.add(key, desc)
    state = first.state_dict()
    assert set(state) == {"keys", "index"}  # no weights: the network comes from its checkpoint again
    second.load_state_dict(_through_file(first, tmp_path))
    for query in descriptors[::5]:
        assert first.query(query, k=3) == second.query(query, k=3)


def test_a_keyframe_map_checkpoints_without_its_scans(scans, tmp_path):
    store = ScanStore(budget=2 * scan_bytes(scans[0]), directory=tmp_path / "kf")
    kmap = KeyframeMap(load_registry().build("backend", {"name": "isam2"}), store)
    retrieval = load_registry().build("retrieval", {"name": "scan_context"})
    for i, scan in enumerate(scans):
        kf = kmap.new_keyframe(i, scan.index, scan, se3.make(translation=(i, 0, 0)), timestamp=scan.timestamp)
        kmap.add(kf, None if i == 0 else se3.make(translation=(1.0, 0, 0)),
                 None if i % 3 else np.diag([100.0] * 3 + [25.0] * 3))
        if i % 2:
            kmap.describe(kf, retrieval)
    kmap.add_constraint(0, 9, se3.make(translation=(9.1, 0, 0)), np.eye(6) * 20.0)
    ckpt.save(tmp_path / "c.npz", {}, kmap.state_dict({"retrieval": retrieval}))
    assert (tmp_path / "c.npz").stat().st_size < scan_bytes(scans[0])  # no scan in a checkpoint
    state = ckpt.state_of(tmp_path / "c.npz", ckpt.read(tmp_path / "c.npz"))
    again = KeyframeMap(load_registry().build("backend", {"name": "isam2"}),
                        ScanStore(budget=2 * scan_bytes(scans[0]), directory=tmp_path / "kf2"))
    other = load_registry().build("retrieval", {"name": "scan_context"})
    again.load_state_dict(state, {"retrieval": other})
    assert again.store.count_in_memory == 0 and all(kf.scan is None for kf in again.keyframes)
    again.restore_scans(lambda index: scans[index])
    assert 0 < again.store.bytes_in_memory <= again.store.budget
    for a, b in zip(kmap.keyframes, again.keyframes, strict=True):
        assert np.array_equal(a.scan.points, b.scan.points) and np.array_equal(a.odom_pose, b.odom_pose)
        assert (a.descriptor is None) == (b.descriptor is None) and a.degenerate == b.degenerate
        assert np.array_equal(kmap.pose(a.id), again.pose(b.id))
        assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(kmap.chain(0, a.id), again.chain(0, b.id),
                                                                        strict=True))
    assert again.descriptors_of(other).keys() == kmap.descriptors_of(retrieval).keys() == {1, 3, 5, 7, 9, 11}


def test_records_go_through_columns_unchanged(tmp_path):
    loops = [LoopRecord(3, 1, 30, 10, 0.2, 0.7, True, se3.make(translation=(1, 2, 3)), 0.1, 0.01, "accepted"),
             LoopRecord(4, 0, 40, 0, 0.3, 0.1, False, np.eye(4), float("nan"), 0.02, "score", pairwise_sigmas=1.5)]
    relocs = [RelocalizationRecord(5, 50, 2, 20, "recent", float("nan"), 0.4, True, 0.1, np.eye(4), 0.05,
                                   "observable", {"observability": 12, "unstable": False}),
              RelocalizationRecord(6, 60, 1, 10, "retrieval", 0.3, 0.2, False, 0.1)]
    scans = [ScanRecord(0, -1, np.eye(4)), ScanRecord(1, 0, se3.make(translation=(1, 0, 0)), True, 0.01, "empty")]
    table = {"loops": ckpt.columns(loops, LoopRecord), "relocs": ckpt.columns(relocs, RelocalizationRecord),
             "scans": ckpt.columns(scans, ScanRecord), "none": ckpt.columns([], ScanRecord)}
    ckpt.save(tmp_path / "c.npz", {}, table)
    back = ckpt.state_of(tmp_path / "c.npz", ckpt.read(tmp_path / "c.npz"))
    for name, cls, records in (("loops", LoopRecord, loops), ("relocs", RelocalizationRecord, relocs),
                               ("scans", ScanRecord, scans), ("none", ScanRecord, [])):
        again = ckpt.rows(back[name], cls)
        assert len(again) == len(records)
        for a, b in zip(records, again, strict=True):
            assert repr(a) == repr(b)
    assert again == [] and ckpt.rows(back["relocs"], RelocalizationRecord)[1].transform is None


# ---- damaged and hostile files ------------------------------------------------------------------------
@pytest.fixture
def built(tmp_path):
    cfg = config.compose("aloam_sc_icp", [f"dataset.cache_dir={tmp_path / 'sim'}", "dataset.frames=3",
                                          "dataset.azimuths=512", "dataset.progress=false",
                                          f"output_dir={tmp_path / 'out'}"])
    system, _ = slam_run.build_system(cfg, load_registry())
    path = tmp_path / "out" / "state" / "checkpoint.npz"
    slam_run.save_checkpoint(path, cfg, system, 0, 0.0)
    return cfg, system, path


def test_a_checkpoint_loads_into_a_freshly_built_system(built):
    cfg, system, path = built
    assert slam_run.load_checkpoint(path, cfg, system) == (0, 0.0)


@pytest.mark.parametrize("keep", [0.5, 0.97])
def test_a_truncated_checkpoint_is_a_clear_error(built, keep):
    cfg, system, path = built
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])
    with pytest.raises(DataError, match=rf"{path.name}: corrupt checkpoint.*delete it"):
        slam_run.load_checkpoint(path, cfg, system)


class _Payload:
    """Unpickling it would create `marker`: a pickle runs code."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return Path.touch, (self.marker,)


def test_a_checkpoint_holding_a_pickle_is_refused_without_running_it(built, tmp_path):
    cfg, system, path = built
    marker = tmp_path / "ran"
    path.write_bytes(pickle.dumps({"version": ckpt.VERSION, "system": _Payload(marker)}))
    with pytest.raises(DataError, match=rf"{path.name}: holds a pickle.*runs no code"):
        slam_run.load_checkpoint(path, cfg, system)
    arrays = {"state.x": np.array([_Payload(marker)], dtype=object)}
    np.savez(path, **arrays)
    with pytest.raises(DataError, match=rf"{path.name}: (holds a pickle|not an lcr-slam-checkpoint)"):
        slam_run.load_checkpoint(path, cfg, system)
    ckpt.save(path, {"config": slam_run._identity(cfg), "next_index": 0, "elapsed": 0.0}, {"x": np.zeros(1)})
    with zipfile.ZipFile(path, "a") as archive:  # a valid checkpoint with one object-array member more
        with archive.open("state.evil.npy", "w") as fh:
            np.save(fh, np.array([_Payload(marker)], dtype=object), allow_pickle=True)
    with pytest.raises(DataError, match=rf"{path.name}: holds a pickle"):
        slam_run.load_checkpoint(path, cfg, system)
    assert not marker.exists()


def test_a_checkpoint_of_another_version_or_config_keeps_its_message(built):
    cfg, system, path = built
    document = dict(ckpt.read(path)["document"], version=ckpt.VERSION - 1)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr(ckpt.MEMBER, json.dumps(document))
    with pytest.raises(DataError, match="checkpoint of another format version"):
        slam_run.load_checkpoint(path, cfg, system)
    ckpt.save(path, {"config": "other: 1", "next_index": 0, "elapsed": 0.0}, {})
    with pytest.raises(ConfigError, match="checkpoint was written with another config"):
        slam_run.load_checkpoint(path, cfg, system)


class _NoState:
    """A third-party odometry without state methods."""

    def __init__(self) -> None:
        self.pose = np.eye(4)

    def register_frame(self, scan):
        from lcr_core.types import OdometryResult

        self.pose = self.pose @ se3.make(se3.rot_z(0.1), translation=(1.0, 0, 0))
        return OdometryResult(pose=self.pose.copy())


def test_a_component_without_state_methods_is_named(built, tmp_path):
    cfg, system, path = built
    system.odometry = _NoState()
    with pytest.raises(ConfigError, match=r"cannot resume: odometry \(.*_NoState\) has no state_dict\(\)"):
        slam_run.load_checkpoint(path, cfg, system)

    plugin = type("plug_nostate", (), {"register_odometry": staticmethod(hookimpl(
        lambda register: register("nostate", _NoState)))})
    registry = load_registry(extra_plugins=[plugin])
    out = tmp_path / "plain"
    run_cfg = config.compose("aloam_sc_icp", [f"dataset.cache_dir={tmp_path / 'sim'}", "dataset.frames=6",
                                              "dataset.azimuths=512", "dataset.progress=false",
                                              "system.progress=false", "system.checkpoint_every=2",
                                              "loop_closing.enabled=false", "relocalization.enabled=false",
                                              f"output_dir={out}"])
    run_cfg.odometry = OmegaConf.create({"name": "nostate"})
    with pytest.warns(UserWarning, match=r"odometry \(.*_NoState\) has no state_dict.*writes no checkpoint"):
        summary = slam_run.run(run_cfg, registry)
    assert summary["frames"] == 6 and not (out / "state" / "checkpoint.npz").exists()
