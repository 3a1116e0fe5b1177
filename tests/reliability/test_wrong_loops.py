"""False loop candidates at a 20% rate must not wreck the trajectory: APE within 10% of a clean run.

sim-demo (two laps, ~170 keyframes a lap at 1 m spacing) with a known-drift odometry, Scan Context +
ICP loop closing and the iSAM2 back-end. Every fifth loop query gets a wrong old keyframe, and its
registration a wrong transform (metres, degrees) with score 0.9 and a well-constrained alignment:
score and degeneracy checks cannot see these. What stops them: the consistency test of loop closing
(the loop against the odometry chain's covariance plus a drift allowance) and, for those it lets
through or with that test off, the Cauchy kernel on loop edges against the true loops around them.
"""

import warnings
from pathlib import Path

import numpy as np
import pytest

from lcr_core import config
from lcr_core import trajectory as traj_eval
from lcr_core.registry import load_registry
from lcr_core.slam import run as slam_run
from tests.reliability.faults import DriftingOdometry, FalseLoops, FaultyRegistration, FaultyRetrieval

CACHE = Path(__file__).resolve().parents[2] / "cache" / "sim"
OVERRIDES = [f"dataset.cache_dir={CACHE}", "dataset.azimuths=512", "dataset.progress=false", "system.progress=false",
             "system.checkpoint_every=0", "loop_closing.rate_hz=2.0",
             "system.mode=sync"]  # the faults replace the loop closer's parts between keyframes, in one thread


def _run(tmp_path, faults: FalseLoops | None, extra: tuple[str, ...] = ()) -> tuple[float, object, np.ndarray]:
    cfg = config.compose("kiss_icp_sc_icp", [*OVERRIDES, *extra, f"output_dir={tmp_path}"])
    system, dataset = slam_run.build_system(cfg, load_registry())
    gt = dataset.ground_truth()
    system.odometry = DriftingOdometry(gt, yaw_deg_per_m=0.1, scale=1.02)
    closer = system.loop_closer
    if faults is not None:
        faults.kmap = system.kmap
        closer.retrieval = FaultyRetrieval(closer.retrieval, faults, distance=0.5 * closer.settings.rho_s)
        closer.registration = FaultyRegistration(closer.registration, faults)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for i in range(len(dataset)):
            system.track(dataset[i])
        system.finish()
    est = gt[0] @ system.trajectory()
    return traj_eval.ape(gt, est)["rmse"], system, gt


@pytest.mark.parametrize("consistency", [True, False], ids=["consistency-test", "kernel-only"])
def test_false_loops_at_20_percent_keep_ape_within_10_percent(tmp_path, consistency):
    extra = () if consistency else ("loop_closing.max_discrepancy_sigmas=0",)
    clean_ape, clean, gt = _run(tmp_path / "clean", None, extra)
    assert sum(r.accepted for r in clean.loops) >= 20, "the clean run must close real loops for this to mean much"
    faults = FalseLoops(rate=0.2, seed=0, forge=True)
    faulty_ape, faulty, _ = _run(tmp_path / "faulty", faults, extra)
    forged = faults.forged_pairs()
    forged_records = [r for r in faulty.loops if (r.query, r.match) in forged]
    accepted_forged = [r for r in forged_records if r.accepted]
    share = len(faults.injected) / faults.queries
    print(f"clean APE {clean_ape:.3f} m ({sum(r.accepted for r in clean.loops)} loops); with {len(forged)} false "
          f"candidates in {faults.queries} queries ({share:.0%}): APE {faulty_ape:.3f} m, "
          f"{len(accepted_forged)} of them accepted, "
          f"{sum(r.reason == 'inconsistent' for r in forged_records)} rejected as inconsistent")
    assert 0.18 <= share <= 0.22 and len(forged) >= 5
    # The forged pairs are wrong (ground truth) and, by construction, pass score and degeneracy checks:
    assert all(not traj_eval.loop_is_true(gt, r.query, r.match, r.transform) for r in forged_records)
    assert all(r.reason in ("accepted", "inconsistent") for r in forged_records)
    if not consistency:  # then everything rests on the kernel
        assert len(accepted_forged) >= 0.8 * len(forged)
    else:
        assert len(accepted_forged) < len(forged)
    assert faulty_ape <= 1.10 * clean_ape
