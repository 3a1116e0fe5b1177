"""A third-party plugin package, pip-installed into this venv, found and selected through config."""

import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _install_example():
    """An editable install of this checkout's example (once per venv and checkout)."""
    source = ROOT / "examples" / "plugin_example"
    check = "import lcr_example_plugin, sys; print(lcr_example_plugin.__file__)"
    found = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True)
    if found.returncode != 0 or not Path(found.stdout.strip()).resolve().is_relative_to(source.resolve()):
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "-e",
                        str(source)], check=True, timeout=300)


SELECT = """
import numpy as np
from lcr_core import config
from lcr_core.registry import load_registry
from tests.plugins.odometry.scenes import furnished_street
from tests.synthetic import pose_xy_yaw, scan_at

cfg = config.compose("kiss_icp", ["odometry={name: p2p_icp, voxel_size: 0.4}"])
odometry = load_registry().build("odometry", cfg.odometry)
scene = furnished_street(seed=3)
poses = [odometry.register_frame(scan_at(scene, pose_xy_yaw(0.8 * i, 0.0), index=i)).pose for i in range(4)]
twin = load_registry().build("odometry", cfg.odometry)  # resumed from the first one's state
twin.load_state_dict(odometry.state_dict())
after = scan_at(scene, pose_xy_yaw(3.2, 0.0), index=4)
resumed = np.abs(odometry.register_frame(after).pose - twin.register_frame(after).pose).max()
print(type(odometry).__module__, *poses[-1][:3, 3], resumed)
"""


def test_example_plugin_is_listed_and_selectable():
    _install_example()
    # New processes: an editable install is only on the import path of interpreters started after it.
    out = subprocess.run([sys.executable, "-m", "lcr_core.cli", "plugins"], capture_output=True, text=True,
                         check=True, timeout=120)
    assert "odometry p2p_icp lcr-example-plugin" in out.stdout.splitlines()
    run = subprocess.run([sys.executable, "-c", SELECT], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert run.returncode == 0, run.stderr[-2000:]
    module, *xyz, resumed = run.stdout.split()
    assert module == "lcr_example_plugin.odometry" and float(resumed) < 1e-9
    assert np.linalg.norm(np.array(xyz, dtype=float) - [2.4, 0, 0]) < 0.3
