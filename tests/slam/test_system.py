"""The SLAM system end to end on a short simulated sequence, with real components."""

import csv
import json
import warnings

import numpy as np
import pytest

from lcr_core import config
from lcr_core.registry import load_registry
from lcr_core.slam import run as slam_run
from lcr_core.slam.system import WorkerError, _Worker
from lcr_core.types import Scan


@pytest.fixture(scope="module")
def sim_cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("sim"))


def _cfg(name, sim_cache, out, *extra):
    return config.compose(name, [f"dataset.cache_dir={sim_cache}", "dataset.frames=50", "dataset.azimuths=1024",
                                 "dataset.progress=false", f"output_dir={out}", "system.progress=false",
                                 "loop_closing.exclude_recent=8", "loop_closing.rate_hz=0",
                                 "loop_closing.rho_s=0.6", *extra])


def test_sync_and_threaded_modes_agree(sim_cache, tmp_path):
    results = {}
    for mode in ("sync", "threaded"):
        cfg = _cfg("kiss_icp_sc_icp", sim_cache, tmp_path / mode, f"system.mode={mode}")
        results[mode] = slam_run.run(cfg)
    sync, threaded = results["sync"], results["threaded"]
    assert sync["frames"] == threaded["frames"] == 50
    assert sync["keyframes"] == threaded["keyframes"]
    assert sync["loops_candidates"] > 0  # the test exercises loop closing
    a = np.loadtxt(tmp_path / "sync" / "poses.txt")
    b = np.loadtxt(tmp_path / "threaded" / "poses.txt")
    assert a.shape == b.shape == (50, 12)
    assert np.abs(a[:, [3, 7, 11]] - b[:, [3, 7, 11]]).max() < 0.05


def test_outputs_follow_the_contract(sim_cache, tmp_path):
    cfg = _cfg("aloam_sc_icp", sim_cache, tmp_path)
    summary = slam_run.run(cfg)
    for name in ("poses.txt", "loops.csv", "relocalizations.csv", "summary.json", "config.yaml", "trajectory.png"):
        assert (tmp_path / name).is_file(), name
    assert set(json.loads((tmp_path / "summary.json").read_text())) >= {
        "frames", "seconds", "hz", "keyframes", "loops_accepted", "relocalizations", "skipped_scans", "ape_rmse"}
    with open(tmp_path / "loops.csv") as fh:
        rows = list(csv.reader(fh))
    contract = ["query", "match", "distance", "score", "accepted"] + [f"T{r}{c}" for r in range(3) for c in range(4)]
    assert rows[0][:len(contract)] == contract  # the contract's columns first, in order; the rules' appended
    assert rows[0][len(contract):] == ["reason", "relative_score", "reference_score", "discrepancy_sigmas",
                                       "min_eigenvalue", "pairwise_sigmas"]
    assert all(row[len(contract)] in ("accepted", "score", "degenerate", "inconsistent") for row in rows[1:])
    assert all((row[4] == "1") == row[len(contract)].startswith("accepted") for row in rows[1:])
    assert len(rows) - 1 == summary["loops_candidates"]
    poses = np.loadtxt(tmp_path / "poses.txt")
    assert poses.shape == (50, 12) and np.allclose(poses[0], [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0], atol=1e-6)
    assert summary["ape_rmse"] < 1.0 and summary["odometry_ape_rmse"] > 0
    from evo.tools import file_interface

    assert file_interface.read_kitti_poses_file(str(tmp_path / "poses.txt")).num_poses == 50


def test_odometry_ape_is_the_front_ends_chain_and_equals_ape_without_loops(sim_cache, tmp_path):
    odometry_only = slam_run.run(_cfg("aloam", sim_cache, tmp_path / "aloam", "relocalization.enabled=false"))
    assert odometry_only["loops_accepted"] == odometry_only["relocalizations"] == 0
    assert odometry_only["odometry_ape_rmse"] == odometry_only["ape_rmse"] > 0
    with_loops = slam_run.run(_cfg("aloam_sc_icp", sim_cache, tmp_path / "sc"))
    assert with_loops["odometry_ape_rmse"] == odometry_only["ape_rmse"]  # loop closing leaves the chain alone


class _Failing:
    def register(self, source, target, initial=None):
        raise RuntimeError("registration exploded")


def _system(cfg, mode, registration):
    reg = load_registry()
    system, dataset = slam_run.build_system(cfg, reg)
    system.loop_closer.registration = registration
    return system, dataset


@pytest.mark.parametrize("mode", ["sync", "threaded"])
def test_a_worker_exception_stops_the_run(sim_cache, tmp_path, mode):
    cfg = _cfg("kiss_icp_sc_icp", sim_cache, tmp_path, f"system.mode={mode}", "loop_closing.rho_s=1.0",
               "loop_closing.exclude_recent=1")
    system, dataset = _system(cfg, mode, _Failing())
    with pytest.raises((WorkerError, RuntimeError), match="registration exploded"):
        for i in range(len(dataset)):
            system.track(dataset[i])
        system.finish()
    system.close()


def test_bad_scans_are_skipped_and_counted(sim_cache, tmp_path):
    cfg = _cfg("kiss_icp", sim_cache, tmp_path)
    system, dataset = slam_run.build_system(cfg, load_registry())
    good = [dataset[i] for i in range(12)]
    rng = np.random.default_rng(0)
    nan_pts = good[6].points.copy()
    nan_pts[rng.random(len(nan_pts)) < 0.1] = np.nan
    bad = {3: Scan(np.zeros((0, 3)), index=3, timestamp=good[3].timestamp),
           4: Scan(good[4].points[:3], index=4, timestamp=good[4].timestamp),
           5: Scan(np.full((500, 3), np.nan), index=5, timestamp=good[5].timestamp),
           6: Scan(nan_pts, index=6, timestamp=good[6].timestamp),
           7: Scan(good[7].points * 1e6, index=7, timestamp=good[7].timestamp),
           8: Scan(good[8].points, index=8, timestamp=good[6].timestamp)}  # repeats the last kept stamp
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for i, scan in enumerate(good):
            system.track(bad.get(i, scan))
    system.finish()
    assert system.stats.skipped_scans == 4  # empty, 3 points, all NaN, all huge
    assert system.stats.cleaned_scans == 2  # some NaN, repeated stamp
    assert len(caught) == 6
    traj = system.trajectory()
    assert traj.shape == (12, 4, 4) and np.isfinite(traj).all()


def test_a_worker_stops_only_after_its_backlog():
    """The end of a threaded run waits for every queued keyframe, however far behind the worker is
    (a time limit here would drop the loops of the keyframes still queued)."""
    import time

    done = []
    worker = _Worker("slow", lambda item: (time.sleep(0.02), item)[1], done.append)
    for i in range(40):
        worker.queue.put(i)
    worker.stop()
    assert done == list(range(40)) and not worker.thread.is_alive()
