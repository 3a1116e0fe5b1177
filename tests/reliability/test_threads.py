"""Threaded `lcr slam` in a subprocess: a worker's exception ends the run with that error within a
second, never a hang; SIGINT stops it with exit code 130 and keeps config.yaml and the checkpoint.

The failure comes from a third-party-style plugin package (a module and its dist-info with an `lcr`
entry point) put on PYTHONPATH: the real discovery path, no monkeypatching.
"""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from lcr_core import config
from lcr_core.slam import checkpoint as slam_checkpoint

ROOT = Path(__file__).resolve().parents[2]
CACHE = ROOT / "cache" / "sim"
SIM = [f"dataset.cache_dir={CACHE}", "dataset.frames=120", "dataset.azimuths=512", "dataset.progress=false",
       "system.progress=false", "system.mode=threaded"]

PLUGIN = '''
import time
import numpy as np
from lcr_core.hookspecs import hookimpl
from lcr_core.types import RegistrationResult


class Exploding:
    """Retrieval and registration that work `after` times, then raise (stamping the moment first)."""

    def __init__(self, after: int = 2, stamp: str = "") -> None:
        self.after, self.stamp, self.calls, self.keys = after, stamp, 0, []

    def _tick(self):
        self.calls += 1
        if self.calls > self.after:
            with open(self.stamp, "w") as fh:
                fh.write(repr(time.time()))
            raise RuntimeError("exploding plugin: injected failure")

    def describe(self, scan):
        self._tick()
        return np.zeros(4, np.float32)

    def add(self, key, descriptor):
        self.keys.append(key)

    def query(self, descriptor, k=1, exclude_recent=0):
        return []

    def register(self, source, target, initial=None):
        self._tick()
        return RegistrationResult(transform=np.eye(4), score=0.0)


@hookimpl
def register_retrieval(register):
    register("exploding", "lcr_exploding:Exploding")


@hookimpl
def register_registration(register):
    register("exploding", "lcr_exploding:Exploding")
'''


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory):
    site = tmp_path_factory.mktemp("site")
    (site / "lcr_exploding.py").write_text(PLUGIN)
    info = site / "lcr_exploding-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lcr-exploding\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[lcr]\nexploding = lcr_exploding\n")
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))


def _config_file(path: Path, name: str, overrides: list[str], **nodes) -> Path:
    cfg = config.compose(name, [*SIM, *overrides])
    for key, node in nodes.items():
        OmegaConf.update(cfg, key, node, merge=False)
    OmegaConf.save(cfg, path)
    return path


def _wait_exit(proc: subprocess.Popen, limit: float) -> float:
    """Poll until the process ends; the time.time() at which it was seen gone."""
    deadline = time.time() + limit
    while proc.poll() is None:
        if time.time() > deadline:
            proc.kill()
            pytest.fail(f"lcr slam still running after {limit} s: a hang")
        time.sleep(0.01)
    return time.time()


@pytest.mark.parametrize("stage", ["loop_closing", "relocalization"])
def test_a_worker_failure_ends_the_run_within_a_second(tmp_path, plugin_env, stage):
    stamp = tmp_path / "failed_at"
    exploding = {"name": "exploding", "after": 2, "stamp": str(stamp)}
    if stage == "loop_closing":
        path = _config_file(tmp_path / "cfg.yaml", "kiss_icp_sc_icp",
                            [f"output_dir={tmp_path / 'out'}", "system.checkpoint_every=0", "loop_closing.rate_hz=0",
                             "loop_closing.exclude_recent=1", "loop_closing.rho_s=10.0"],
                            registration=exploding)
    else:  # every keyframe degenerate (the flag's threshold above 1/3), so each one is relocalized
        path = _config_file(tmp_path / "cfg.yaml", "kiss_icp_sc_icp",
                            [f"output_dir={tmp_path / 'out'}", "system.checkpoint_every=0", "loop_closing.enabled=false",
                             "relocalization.enabled=true", "relocalization.rate_hz=0",
                             "odometry.degeneracy_threshold=0.5"],
                            **{"relocalization.retrieval": exploding})
    proc = subprocess.Popen([sys.executable, "-m", "lcr_core.cli", "slam", str(path)], cwd=ROOT, env=plugin_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[tuple[float, str]] = []  # stderr lines with the time each arrived
    reader = threading.Thread(target=lambda: lines.extend((time.time(), line) for line in proc.stderr), daemon=True)
    reader.start()
    ended = _wait_exit(proc, 240)
    reader.join(10)
    stderr = "".join(line for _, line in lines)
    assert proc.returncode == 2, stderr[-3000:]
    assert stamp.is_file(), "the plugin never failed: " + stderr[-2000:]
    failed_at = float(stamp.read_text())
    reported = [t for t, line in lines if f"{stage} thread failed" in line]
    # the run ends (error reported, nothing more tracked or written) within a second of the failure;
    # the interpreter's own teardown of the loaded extensions comes after it and takes 0.1-1.5 s on
    # this shared host, so the process exit is only held to "no hang"
    assert reported and reported[0] - failed_at < 1.0, stderr[-2000:]
    assert ended - failed_at < 10.0
    assert f"{stage} thread failed" in stderr and "exploding plugin: injected failure" in stderr
    assert "Traceback" not in stderr
    assert not (tmp_path / "out" / "poses.txt").exists()


def test_sigint_exits_130_and_keeps_config_and_checkpoint(tmp_path):
    out = tmp_path / "out"
    args = [sys.executable, "-m", "lcr_core.cli", "slam", "aloam_sc_icp", *SIM, f"output_dir={out}",
            "system.checkpoint_every=5", "loop_closing.exclude_recent=8", "loop_closing.rate_hz=0"]
    # A shell starts background jobs with SIGINT ignored, and the child would inherit that (Python then
    # installs no KeyboardInterrupt handler): give the run the default disposition, as a terminal would.
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    checkpoint = out / "state" / "checkpoint.npz"
    deadline = time.time() + 240
    while not checkpoint.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before its first checkpoint: " + proc.stderr.read()[-2000:]
    proc.send_signal(signal.SIGINT)
    sent = time.time()
    ended = _wait_exit(proc, 60)
    stderr = proc.stderr.read()
    why = f"exit {proc.returncode} after {ended - sent:.1f} s; stderr: {stderr[-3000:]}"
    assert proc.returncode == 130, why
    assert ended - sent < 20.0, why
    assert "interrupted" in stderr and "Traceback" not in stderr, why
    assert (out / "config.yaml").is_file()
    state = slam_checkpoint.read(checkpoint)["document"]
    assert state["next_index"] % 5 == 0 and state["next_index"] >= 5, state["next_index"]
    assert not (out / "poses.txt").exists()
