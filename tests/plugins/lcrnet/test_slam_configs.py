"""The paper's SLAM configs with LCR-Net: they compose, build the right components, and short runs on
the simulator work with a tiny random checkpoint passed by override."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from lcr_core import config
from lcr_core.registry import load_registry
from lcr_core.slam import checkpoint as slam_checkpoint
from lcr_core.slam import run
from lcr_core.slam.settings import SECTIONS
from plugins import lcrnet_common as common
from plugins.registration.lcrnet import LCRNetLGR
from plugins.registration.sc_icp import ScanContextICP
from plugins.retrieval.lcrnet import LCRNetRetrieval
from plugins.retrieval.scan_context import ScanContext

LCRNET = ["aloam_lcrnet", "floam_lcrnet", "kiss_icp_lcrnet", "aloam_reloc_lcrnet"]
ABLATION = "aloam_reloc_lcrnet_lc_sc_icp"


def _checkpoint_overrides(name: str, ckpt: str) -> list[str]:
    prefix = "relocalization." if name == ABLATION else ""
    return [f"{prefix}retrieval.checkpoint={ckpt}", f"{prefix}registration.checkpoint={ckpt}"]


def _short(tmp_path, cache, frames: int = 20) -> list[str]:
    return [f"dataset.frames={frames}", "dataset.azimuths=180", f"dataset.cache_dir={cache}",
            f"output_dir={tmp_path}", "system.progress=false", "dataset.progress=false"]


@pytest.fixture(scope="module")
def sim_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("sim")


@pytest.mark.parametrize("name", [*LCRNET, ABLATION])
def test_config_composes_and_builds(name, tiny_checkpoint):
    cfg = config.compose(name, _checkpoint_overrides(name, tiny_checkpoint))
    config.validate(cfg, sections=SECTIONS)
    assert cfg.relocalization.enabled is True
    assert cfg.odometry.name == name.split("_lcrnet")[0].split("_reloc")[0]
    system, _ = run.build_system(cfg, load_registry())
    reloc = system.relocalizer
    assert isinstance(reloc.registration, LCRNetLGR) and isinstance(reloc.retrieval, LCRNetRetrieval)
    if name == ABLATION:
        assert isinstance(system.loop_closer.retrieval, ScanContext)
        assert isinstance(system.loop_closer.registration, ScanContextICP)
    elif name == "aloam_reloc_lcrnet":  # loop closing only fills the shared database, never registers
        assert cfg.loop_closing.rho_s == 0.0 and system.loop_closer.retrieval is reloc.retrieval
    else:  # one instance serves both threads, and both share one network
        assert system.loop_closer.registration is reloc.registration
        assert system.loop_closer.retrieval.model is reloc.registration.model


def _describing_every_keyframe(tiny_checkpoint, sim_cache, tmp_path, *extra):
    """aloam_lcrnet on a short run where every keyframe is described and every candidate registered."""
    return config.compose("aloam_lcrnet", _checkpoint_overrides("aloam_lcrnet", tiny_checkpoint) + _short(
        tmp_path, sim_cache) + ["loop_closing.exclude_recent=3", "loop_closing.rho_s=4.0", "loop_closing.rate_hz=1.0",
                                "loop_closing.describe_every_keyframe=true", *extra])


def test_paper_system_short_run_encodes_each_keyframe_once(tiny_checkpoint, sim_cache, tmp_path):
    cfg = _describing_every_keyframe(tiny_checkpoint, sim_cache, tmp_path, "system.checkpoint_every=10",
                                     "retrieval.max_range=50.0")
    assert cfg.retrieval.max_range == cfg.registration.max_range  # same crop: both use one cache of encodings
    cache = common.feature_cache(common.load_model(tiny_checkpoint), 0, cfg.retrieval.max_range)
    before = cache.encoded
    summary = run.run(cfg)
    for key in ("frames", "seconds", "hz", "keyframes", "loops_accepted", "relocalizations", "skipped_scans",
                "ape_rmse"):
        assert key in summary
    assert summary["frames"] == 20
    rows = list(csv.DictReader((tmp_path / "loops.csv").open()))
    assert len(rows) == summary["loops_candidates"] > 0
    assert all(0.0 <= float(r["score"]) <= 1.0 and float(r["distance"]) < 4.0 for r in rows)
    # Retrieval described every keyframe and registration re-used those encodings.
    assert cache.encoded - before == summary["keyframes"]
    assert json.loads((tmp_path / "summary.json").read_text())["keyframes"] == summary["keyframes"]
    # The resume checkpoint holds the retrieval's database (keys and index), not the network.
    path = tmp_path / "state" / "checkpoint.npz"
    retrieval = slam_checkpoint.state_of(path, slam_checkpoint.read(path))["components"]["retrieval"]
    assert set(retrieval) == {"keys", "index"} and 0 < len(retrieval["keys"]) <= 10


def test_retrieval_and_registration_crops_keep_their_own_encodings(tiny_checkpoint, sim_cache, tmp_path):
    """The shipped config describes from farther than it registers: each crop has its own cache, the
    retrieval one encodes every keyframe once, the registration one only the scans of registered pairs."""
    cfg = _describing_every_keyframe(tiny_checkpoint, sim_cache, tmp_path)
    assert cfg.retrieval.max_range > cfg.registration.max_range
    model = common.load_model(tiny_checkpoint)
    wide = common.feature_cache(model, 0, cfg.retrieval.max_range)
    near = common.feature_cache(model, 0, cfg.registration.max_range)
    before = wide.encoded, near.encoded
    summary = run.run(cfg)
    registered = summary["loops_candidates"] + summary["relocalization_attempts"]
    assert registered > 0 and wide is not near
    assert wide.encoded - before[0] == summary["keyframes"]
    assert 0 < near.encoded - before[1] <= 2 * registered


def test_relocalization_ablation_short_run(tiny_checkpoint, sim_cache, tmp_path):
    """Degenerated keyframes (a high threshold flags some of them) are relocalized with LCR-Net
    against the latest well-constrained keyframe; loop closing stays Scan Context + ICP."""
    cfg = config.compose(ABLATION, _checkpoint_overrides(ABLATION, tiny_checkpoint) + _short(tmp_path, sim_cache)
                         + ["odometry.degeneracy_threshold=0.05", "relocalization.rate_hz=0"])
    summary = run.run(cfg)
    assert 0 < summary["degenerated_keyframes"] < summary["keyframes"]
    rows = list(csv.DictReader((tmp_path / "relocalizations.csv").open()))
    assert len(rows) == summary["relocalization_attempts"] > 0
    assert all(0.0 <= float(r["score"]) <= 1.0 for r in rows)
    reasons = {"", "observable", "score", "degenerate", "unstable", "unconfirmed", "inconsistent"}
    assert all(r["reason"] in reasons and (r["reason"] in ("", "observable")) == (r["accepted"] == "1") for r in rows)
    assert all(np.isfinite([float(r[f"T{i}{j}"]) for i in range(3) for j in range(4)]).all() for r in rows)
    first = {}
    for r in rows:  # the latest well-constrained keyframe first; retrieval only after it failed
        first.setdefault(r["keyframe"], r["method"])
    assert set(first.values()) == {"recent"} and {r["method"] for r in rows} <= {"recent", "retrieval"}
