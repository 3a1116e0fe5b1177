"""Kill `lcr slam` mid-run; `resume=true` continues from the last checkpoint to the same result."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from lcr_core.slam import checkpoint as ckpt

# After a resume the poses agree to 1 cm, not to the bit: iSAM2 is rebuilt from its factors,
# linearised once at the saved estimate, where the uninterrupted solver kept the linearisation
# points of its history, so later loop updates differ by micrometres (2e-6 m on these runs).
# Every loop decision must be the same.
TOLERANCE = 0.01


def _args(out, cache, *extra):
    return [sys.executable, "-m", "lcr_core.cli", "slam", "aloam_sc_icp", f"output_dir={out}",
            f"dataset.cache_dir={cache}", "dataset.frames=40", "dataset.azimuths=1024", "dataset.progress=false",
            "system.progress=false", "system.checkpoint_every=10", "loop_closing.exclude_recent=8",
            "loop_closing.rate_hz=0", "loop_closing.rho_s=0.6", *extra]


def _decisions(out):
    """query, match, accepted and reason of every loop candidate."""
    lines = (out / "loops.csv").read_text().splitlines()
    return [[row[i] for i in (0, 1, 4, 17)] for row in (line.split(",") for line in lines)]


def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path):
    cache = tmp_path / "sim"
    full = subprocess.run(_args(tmp_path / "full", cache), capture_output=True, text=True, timeout=900)
    assert full.returncode == 0, full.stderr[-2000:]

    out = tmp_path / "killed"
    proc = subprocess.Popen(_args(out, cache), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    checkpoint = out / "state" / "checkpoint.npz"
    deadline = time.time() + 600
    while not checkpoint.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert checkpoint.exists(), "the run ended before its first checkpoint"
    assert not (out / "poses.txt").exists()  # killed before the end: no partial outputs
    leftovers = [p.name for p in out.rglob("*.tmp")]
    assert leftovers == [] or all(p.startswith(".") for p in leftovers)

    resumed = subprocess.run(_args(out, cache, "resume=true"), capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    a = np.loadtxt(tmp_path / "full" / "poses.txt")
    b = np.loadtxt(out / "poses.txt")
    assert a.shape == b.shape == (40, 12)
    assert np.abs(a[:, [3, 7, 11]] - b[:, [3, 7, 11]]).max() < TOLERANCE
    assert _decisions(tmp_path / "full") == _decisions(out)


def test_resume_refuses_a_checkpoint_of_another_config(tmp_path):
    cache = tmp_path / "sim"
    out = tmp_path / "run"
    first = subprocess.run(_args(out, cache, "dataset.frames=25"), capture_output=True, text=True, timeout=900)
    assert first.returncode == 0, first.stderr[-2000:]
    assert (out / "state" / "checkpoint.npz").exists()
    other = subprocess.run(_args(out, cache, "dataset.frames=25", "resume=true", "loop_closing.rho_s=0.5"),
                           capture_output=True, text=True, timeout=900)
    assert other.returncode == 2
    assert "checkpoint was written with another config" in other.stderr and "Traceback" not in other.stderr


@pytest.mark.parametrize("odometry", ["kiss_icp", "aloam", "floam"])
def test_each_odometry_resumes_to_the_uninterrupted_result(tmp_path, odometry):
    """A run leaves its checkpoint at scan 15 behind; resuming from it must give that run's result.
    Loops are accepted before the checkpoint (aloam, floam), so the backend is rebuilt mid-graph."""
    from lcr_core import config
    from lcr_core.slam import run as slam_run

    out = tmp_path / "run"
    common = [f"dataset.cache_dir={tmp_path / 'sim'}", "dataset.frames=30", "dataset.azimuths=512",
              "dataset.progress=false", "system.progress=false", "system.checkpoint_every=15",
              "loop_closing.exclude_recent=8", "loop_closing.rate_hz=0", "loop_closing.rho_s=0.6",
              f"odometry={odometry}", f"output_dir={out}"]
    full = slam_run.run(config.compose("aloam_sc_icp", common))
    poses, decisions = np.loadtxt(out / "poses.txt"), _decisions(out)
    loaded = ckpt.read(out / "state" / "checkpoint.npz")
    assert loaded["document"]["next_index"] == 15
    assert not any("scan" in name and "points" in name for name in loaded["arrays"])  # no keyframe scan
    resumed = slam_run.run(config.compose("aloam_sc_icp", [*common, "resume=true"]))
    assert resumed["keyframes"] == full["keyframes"] and resumed["frames"] == 30
    assert resumed["loops_accepted"] == full["loops_accepted"]
    assert np.abs(np.loadtxt(out / "poses.txt") - poses).max() < TOLERANCE
    assert _decisions(out) == decisions


def _components():
    from lcr_core.registry import load_registry

    reg = load_registry()
    return [(kind, name) for kind in ("odometry", "retrieval", "backend")
            for name in reg.names(kind) if reg.components[kind][name].source == "lcr"]


@pytest.mark.parametrize("kind, name", _components())
def test_builtin_components_survive_a_checkpoint(kind, name, tmp_path):
    """Every built-in component that carries state has state methods, and a fresh one's state goes
    through a checkpoint file into another fresh one unchanged (tests/reliability/test_checkpoint_state.py
    does the same with state in them)."""
    from lcr_core.registry import load_registry

    registry = load_registry()
    component, other = (registry.build(kind, {"name": name}) for _ in range(2))
    assert ckpt.has_state(component), ckpt.stateless_message(kind, component)
    ckpt.save(tmp_path / "c.npz", {}, component.state_dict())
    other.load_state_dict(ckpt.state_of(tmp_path / "c.npz", ckpt.read(tmp_path / "c.npz")))
    assert same_state(component.state_dict(), other.state_dict())


def same_state(a: dict, b: dict) -> bool:
    """Two state trees hold the same JSON values and the same arrays (NaN equal to NaN)."""
    arrays_a, arrays_b = {}, {}
    text_a, text_b = (json.dumps(ckpt.encode(t, arrays), sort_keys=True) for t, arrays in ((a, arrays_a), (b, arrays_b)))
    if text_a != text_b or arrays_a.keys() != arrays_b.keys():
        return False
    return all(arrays_a[k].shape == arrays_b[k].shape and arrays_a[k].dtype == arrays_b[k].dtype
               and np.array_equal(arrays_a[k], arrays_b[k], equal_nan=arrays_a[k].dtype.kind in "fc")
               for k in arrays_a)
