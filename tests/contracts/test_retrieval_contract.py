"""What every retrieval component must do (parametrized over all registered ones, plugins included)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from lcr_core.interfaces import Retrieval
from lcr_core.registry import load_registry
from tests.synthetic import pose_xy_yaw, scan_at, street_scene

KIND = "retrieval"
CONFIGS = Path(__file__).resolve().parents[2] / "configs" / KIND
NAMES = load_registry().names(KIND)
PLACES = [0.0, 20.0, 40.0, 60.0, 80.0]  # database scans along the street, keys 0..4


def build(name: str):
    path = CONFIGS / f"{name}.yaml"
    node = OmegaConf.load(path) if path.exists() else {"name": name}
    return load_registry().build(KIND, node if node.get("name") == name else {"name": name})


@pytest.fixture(scope="module")
def scans():
    scene = street_scene(seed=3)
    db = [scan_at(scene, pose_xy_yaw(x, 0.0, 0.0), index=i, noise=0.02, seed=i) for i, x in enumerate(PLACES)]
    # Revisit of place 1 (x = 20) from 1.5 m along and 1 m across the street, turned by 8 degrees.
    revisit = scan_at(scene, pose_xy_yaw(21.5, 1.0, np.radians(8.0)), index=9, noise=0.02, seed=9)
    return db, revisit


@pytest.fixture(scope="module", params=NAMES)
def filled(request, scans):
    component = build(request.param)
    db, revisit = scans
    descriptors = [component.describe(s) for s in db]
    for key, d in enumerate(descriptors):
        component.add(key, d)
    return component, descriptors, component.describe(revisit)


def test_is_a_retrieval(filled):
    component, descriptors, _ = filled
    assert isinstance(component, Retrieval)
    assert all(isinstance(d, np.ndarray) and np.all(np.isfinite(d)) for d in descriptors)


def test_own_descriptor_is_nearest(filled):
    component, descriptors, _ = filled
    for key, d in enumerate(descriptors):
        hits = component.query(d, k=3)
        assert hits[0].key == key
        assert [h.distance for h in hits] == sorted(h.distance for h in hits)
        assert hits[0].distance <= hits[1].distance


def test_exclude_recent_is_honoured(filled):
    component, descriptors, _ = filled
    n = len(descriptors)
    hits = component.query(descriptors[-1], k=n, exclude_recent=2)
    assert {h.key for h in hits} == set(range(n - 2))  # only the older keys, all of them
    assert component.query(descriptors[-1], k=1, exclude_recent=1)[0].key != n - 1
    assert component.query(descriptors[0], k=3, exclude_recent=n) == []


# The shipped LCR-Net global head (simulator-trained linear probe, issue 6) is no longer collapsed
# (distances 0.11-0.18 here instead of ~1e-5), but on this synthetic street the revisit of place 1
# still ranks 2nd of 5, behind place 0: a known miss. Strict, so a better checkpoint turns this red
# until the entry is removed.
# Components whose shipped weights miss this case, as strict xfails (the session-3 global head passes).
KNOWN_MISSES: dict[str, str] = {}


def test_revisit_beats_distant_places(filled, request):
    name = request.node.callspec.params["filled"]
    if name in KNOWN_MISSES:
        request.applymarker(pytest.mark.xfail(strict=True, reason=KNOWN_MISSES[name]))
    component, _, revisit = filled
    hits = component.query(revisit, k=len(PLACES))
    assert hits[0].key == 1
    assert hits[0].distance < min(h.distance for h in hits[1:])
