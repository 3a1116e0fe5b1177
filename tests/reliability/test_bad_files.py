"""Bad files through the real command line: one `lcr: error:` line naming the file and the problem,
a non-zero exit code, no traceback; `--debug` shows the traceback.

Tests run as root, so an unreadable file is a directory or a broken symlink where a scan should be.
"""

import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def lcr(*args, debug: bool = False):
    argv = [sys.executable, "-m", "lcr_core.cli", *(["--debug"] if debug else []), *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=ROOT)


def assert_one_line_error(out, *needles):
    assert out.returncode != 0
    assert "Traceback" not in out.stderr, out.stderr[-3000:]
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("lcr: error: ")]
    assert len(errors) == 1, out.stderr[-3000:]
    for needle in needles:
        assert str(needle) in errors[0], errors[0]


def _box_scan(seed: int) -> np.ndarray:
    """Points on the floor and walls of a 20 m box: enough structure for any reader or filter."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-10, 10, (3000, 3))
    pts[:1000, 2] = -1.5
    pts[1000:2000, 0] = 10.0
    pts[2000:, 1] = -10.0
    return np.hstack([pts, np.zeros((len(pts), 1))]).astype(np.float32)


def _kitti(root: Path, scans: int = 3) -> Path:
    velodyne = root / "sequences" / "00" / "velodyne"
    velodyne.mkdir(parents=True)
    for i in range(scans):
        _box_scan(i).tofile(velodyne / f"{i:06d}.bin")
    return velodyne


def _slam_kitti(root: Path, out: Path, *extra: str, debug: bool = False):
    return lcr("slam", "kiss_icp", "dataset=kitti", f"dataset.root={root}", "dataset.sequence=00",
               f"output_dir={out}", "system.progress=false", "system.checkpoint_every=0", *extra, debug=debug)


def test_truncated_bin_in_kitti_folder(tmp_path):
    velodyne = _kitti(tmp_path / "kitti")
    bad = velodyne / "000000.bin"
    bad.write_bytes(bad.read_bytes()[:-6])
    out = _slam_kitti(tmp_path / "kitti", tmp_path / "out")
    assert_one_line_error(out, bad, "not a multiple of 16")
    assert out.returncode == 2


def test_truncated_bin_with_debug_shows_the_traceback(tmp_path):
    velodyne = _kitti(tmp_path / "kitti")
    bad = velodyne / "000000.bin"
    bad.write_bytes(bad.read_bytes()[:-6])
    out = _slam_kitti(tmp_path / "kitti", tmp_path / "out", debug=True)
    assert out.returncode != 0
    assert "Traceback" in out.stderr and "DataError" in out.stderr


@pytest.mark.parametrize("kind", ["directory", "broken_symlink"])
def test_unreadable_scan(tmp_path, kind):
    velodyne = _kitti(tmp_path / "kitti")
    bad = velodyne / "000000.bin"
    bad.unlink()
    if kind == "directory":
        bad.mkdir()
    else:
        os.symlink(tmp_path / "nowhere.bin", bad)
    out = _slam_kitti(tmp_path / "kitti", tmp_path / "out")
    assert_one_line_error(out, bad)


@pytest.mark.parametrize("content, problem", [
    ("1 0 0 0 0 1 0 0 0 0 1\n" * 3, "poses.txt"),  # 11 columns
    ("1 0 0 0 0 1 0 0 0 0 1 0\n" * 2, "2 poses for 3 scans"),
])
def test_bad_poses_file(tmp_path, content, problem):
    _kitti(tmp_path / "kitti")
    poses = tmp_path / "kitti" / "sequences" / "00" / "poses.txt"
    poses.write_text(content)
    out = _slam_kitti(tmp_path / "kitti", tmp_path / "out")
    assert_one_line_error(out, poses, problem)


def test_corrupt_slam_checkpoint(tmp_path):
    _kitti(tmp_path / "kitti")
    checkpoint = tmp_path / "out" / "state" / "checkpoint.npz"
    checkpoint.parent.mkdir(parents=True)
    buf = io.BytesIO()
    np.savez(buf, poses=np.eye(4))
    checkpoint.write_bytes(buf.getvalue()[:-40] + b"garbage")  # a zip cut short
    out = _slam_kitti(tmp_path / "kitti", tmp_path / "out", "resume=true")
    assert_one_line_error(out, checkpoint, "corrupt checkpoint")
    assert not (tmp_path / "out" / "poses.txt").exists()


def test_missing_slam_checkpoint_with_resume(tmp_path):
    _kitti(tmp_path / "kitti")
    out = _slam_kitti(tmp_path / "kitti", tmp_path / "out", "resume=true")
    assert_one_line_error(out, tmp_path / "out" / "state" / "checkpoint.npz", "no checkpoint")


# ---- model checkpoints (lcr register ... registration=lcrnet_lgr registration.checkpoint=...) -------------------
@pytest.fixture(scope="module")
def scan_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scans")
    for name, seed in (("a.bin", 0), ("b.bin", 1)):
        _box_scan(seed).tofile(folder / name)
    return folder / "a.bin", folder / "b.bin"


def _register(scan_files, checkpoint: Path, debug: bool = False):
    a, b = scan_files
    return lcr("register", str(a), str(b), "registration=lcrnet_lgr", f"registration.checkpoint={checkpoint}",
               debug=debug)


def test_missing_model_checkpoint(tmp_path, scan_files):
    out = _register(scan_files, tmp_path / "none.pt")
    assert_one_line_error(out, tmp_path / "none.pt", "no such file")


def test_corrupt_model_checkpoint(tmp_path, scan_files):
    path = tmp_path / "corrupt.pt"
    path.write_bytes(b"PK\x03\x04 this is not a torch file" * 10)
    out = _register(scan_files, path)
    assert_one_line_error(out, path, "not a readable torch checkpoint")


def _tiny_config() -> dict:
    import yaml

    return yaml.safe_load((ROOT / "configs" / "model" / "tiny.yaml").read_text())


def test_checkpoint_whose_weights_belong_to_another_model_config(tmp_path, scan_files):
    """The plugin trusts the config stored in a checkpoint; weights of another shape must be caught."""
    import torch

    from lcr_core.lcrnet import checkpoint
    from lcr_core.lcrnet.model import LCRNet, ModelConfig

    other = _tiny_config()
    other["widths"] = [8, 16, 32, 32]
    path = checkpoint.save(tmp_path / "other.pt", LCRNet(ModelConfig.from_dict(other)))
    ckpt = torch.load(path, weights_only=True)
    ckpt["config"] = ModelConfig.from_dict(_tiny_config()).to_dict()  # claims the tiny shape
    torch.save(ckpt, path)
    out = _register(scan_files, path)
    assert_one_line_error(out, path)


def test_checkpoint_load_with_another_model_config_names_the_keys(tmp_path):
    from lcr_core.errors import ConfigError
    from lcr_core.lcrnet import checkpoint
    from lcr_core.lcrnet.model import LCRNet, ModelConfig

    path = checkpoint.save(tmp_path / "tiny.pt", LCRNet(ModelConfig.from_dict(_tiny_config())))
    expected = _tiny_config() | {"d_model": 64, "heads": 4}
    with pytest.raises(ConfigError) as info:
        checkpoint.load(path, config=expected)
    message = str(info.value)
    assert str(path) in message and "d_model" in message and "heads" in message and "\n" not in message
