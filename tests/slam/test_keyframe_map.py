"""The keyframe map's two locks: tracking adds keyframes while a loop update runs, without waiting."""

import threading
import time

import numpy as np

from lcr_core import se3
from lcr_core.registry import load_registry
from lcr_core.slam.keyframe_map import KeyframeMap
from lcr_core.types import Keyframe, Scan


def _keyframe(i):
    return Keyframe(i, i, Scan(np.zeros((1, 3)), index=i), se3.make(translation=(i, 0, 0)), timestamp=float(i))


def test_a_keyframe_added_during_a_loop_update_does_not_wait_and_follows_the_correction():
    backend = load_registry().build("backend", {"name": "isam2"})
    kmap = KeyframeMap(backend)
    step = se3.make(translation=(1.0, 0, 0))
    for i in range(6):
        kmap.add(_keyframe(i), None if i == 0 else step, None)
    started, release = threading.Event(), threading.Event()
    optimize = backend.optimize

    def slow_optimize():  # the real update, held until the test lets it go (a large graph's half second)
        started.set()
        release.wait(10)
        optimize()

    backend.optimize = slow_optimize
    # A loop that says keyframe 5 is 0.5 m short of where the odometry put it.
    loop = threading.Thread(target=kmap.add_constraint, args=(0, 5, se3.make(translation=(5.5, 0, 0)),
                                                              np.eye(6) * 1e4))
    loop.start()
    assert started.wait(10) and kmap.updating
    t0 = time.perf_counter()
    pose = kmap.add(_keyframe(6), step, None)  # tracking, meanwhile
    waited = time.perf_counter() - t0
    assert waited < 0.5 and loop.is_alive()
    assert np.allclose(pose[:3, 3], (6, 0, 0)) and np.allclose(kmap.pose(6), pose)
    release.set()
    loop.join(10)
    assert not loop.is_alive() and not kmap.updating
    # The loop moved keyframe 5; the keyframe added meanwhile moved with it, and reaches the backend next time.
    moved = kmap.pose(5)[0, 3]
    assert moved > 5.1 and np.isclose(kmap.pose(6)[0, 3], moved + 1.0)
    assert 6 not in backend.poses()
    kmap.optimize()
    assert 6 in backend.poses() and np.isclose(kmap.pose(6)[0, 3], moved + 1.0, atol=0.05)
