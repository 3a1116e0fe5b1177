"""Real KITTI 00 loop pairs (shared fixture data): `lcr register` with LCR-Net, and the trained
weights' accuracy (the paper's success criteria: RRE < 5 deg, RTE < 2 m)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lcr_core import cli, config, se3
from plugins.registration.lcrnet import LCRNetLGR, LCRNetRANSAC
from tests import kitti_loops

ROOT = Path(__file__).resolve().parents[3]
DATA = kitti_loops.DATA
WEIGHTS = ROOT / "weights" / "lcrnet_sim.pt"
pytestmark = pytest.mark.skipif(not (DATA / "pairs.txt").exists(), reason=f"{DATA} is absent")


def test_lcr_register_prints_the_contract_json(tiny_checkpoint, capsys):
    source, target, _ = kitti_loops.pairs()[0]
    rc = cli.main(["register", str(DATA / f"{source:06d}.npy"), str(DATA / f"{target:06d}.npy"),
                   "registration=lcrnet_lgr", f"registration.checkpoint={tiny_checkpoint}"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    T = np.array(out["transform"])
    assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
    assert 0.0 <= out["score"] <= 1.0 and out["correspondences"] > 0 and out["seconds"] > 0


_SLAM_REGISTRATION = config.compose("aloam_lcrnet").registration  # the polish the SLAM configs use, as they set it
_ICP = {"icp_refine": list(_SLAM_REGISTRATION.icp_refine), "icp_refine_voxel": float(_SLAM_REGISTRATION.icp_refine_voxel)}


def _cases():
    return [pytest.param(plugin, source, refine)
            for plugin, refine in ((LCRNetLGR, False), (LCRNetRANSAC, False), (LCRNetLGR, True))
            for source in (560, 26, 958)]


@pytest.mark.skipif(not WEIGHTS.exists(), reason=f"{WEIGHTS} does not exist yet (trained by `lcr train`)")
@pytest.mark.parametrize("plugin, source, refine", _cases())
def test_trained_weights_register_the_kitti_loops(plugin, source, refine):
    # max_range as in configs/registration/lcrnet_*.yaml
    reg = plugin(checkpoint=str(WEIGHTS), max_range=50.0, **(_ICP if refine else {}))
    _, target, truth = next(p for p in kitti_loops.pairs() if p[0] == source)
    result = reg.register(kitti_loops.scan(source), kitti_loops.scan(target))
    rre, rte = se3.rotation_error_deg(result.transform, truth), se3.translation_error(result.transform, truth)
    assert rre < 5.0 and rte < 2.0, f"{source}->{target}: RRE {rre:.2f} deg, RTE {rte:.2f} m"
    exact = next(p[2] for p in kitti_loops.pairs("pairs_refined.txt") if p[0] == source)
    rre, rte = se3.rotation_error_deg(result.transform, exact), se3.translation_error(result.transform, exact)
    if refine:  # centimetres, against the ICP-refined ground truth (raw KITTI poses are ~0.5 m off)
        assert rte < 0.1, source
    elif plugin is LCRNetLGR:  # the model card's target for LGR alone
        assert rre <= 1.0 and rte <= 0.2, f"{source}->{target}: RRE {rre:.2f} deg, RTE {rte:.3f} m (refined truth)"
