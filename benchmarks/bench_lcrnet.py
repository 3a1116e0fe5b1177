"""Speed of LCR-Net on the CPU: parameters, per-block forward time for one ~15k-point pair,
retrieval-mode descriptor time vs. registration-mode time per scan.

Run: .venv/bin/python benchmarks/bench_lcrnet.py [--config small] [--repeats 3]
Uses two real KITTI scans from ../shared/data/kitti00_loops when present (0.3 m voxels, 14.5-17.9k
points), else a dense synthetic street pair. Weights are random: this measures cost, not accuracy.

The per-keyframe stage (pyramid + KPEncoder) is also timed with KPConv on its tensor path
(`kpconv_kernels.disabled()`, the code before issue 8's compiled kernels), alternating with the
default path in the same process, so `encoder_compiled_speedup` compares like with like.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/_timing.py (a site package is named "benchmarks")
from _timing import median_time  # noqa: E402

from lcr_core.lcrnet.model import LCRNet, ModelConfig  # noqa: E402
from lcr_core.lcrnet.preprocess import calibrate_neighbor_limits  # noqa: E402
from lcr_core.nn import kpconv_kernels  # noqa: E402

KITTI = ROOT.parent / "shared" / "data" / "kitti00_loops"


def _pair() -> tuple[str, np.ndarray, np.ndarray]:
    if (KITTI / "000560.npy").is_file():
        a = np.load(KITTI / "000560.npy")[:, :3]
        b = np.load(KITTI / "003528.npy")[:, :3]
        return "kitti00 560->3528", a, b
    from tests.synthetic import pose_xy_yaw, scan_at, street_scene

    scene = street_scene(0)
    a = scan_at(scene, pose_xy_yaw(0, 0, 0), beams=128, azimuths=2048).points
    b = scan_at(scene, pose_xy_yaw(2, 0.3, 0.05), beams=128, azimuths=2048).points
    return "synthetic street", a, b




def load_config(config: str) -> ModelConfig:
    path = Path(config)
    if not path.is_file():
        path = ROOT / "configs" / "model" / f"{config}.yaml"
    return ModelConfig.from_dict(yaml.safe_load(path.read_text()))


@torch.no_grad()
def run(config: str = "small", repeats: int = 3, threads: int | None = None, calibrate: bool = True) -> dict:
    if threads:
        torch.set_num_threads(threads)
    cfg = load_config(config)
    torch.manual_seed(0)
    model = LCRNet(cfg).eval()
    source, a, b = _pair()
    result: dict = {"config": config, "data": source, "threads": torch.get_num_threads(),
                    "parameters": sum(p.numel() for p in model.parameters())}
    result["parameters_per_block"] = {name: sum(p.numel() for p in m.parameters())
                                      for name, m in model.named_children()}
    if calibrate:
        result["calibrated_neighbor_limits_80pct"] = calibrate_neighbor_limits([a, b], cfg.voxel_size, cfg.num_levels,
                                                                               cfg.radius_factor)
    t_pyr, (pa, pb) = median_time(lambda: (model.pyramid(a), model.pyramid(b)), repeats)
    result["points"] = [[len(p) for p in pa.points], [len(p) for p in pb.points]]
    result["pyramid_s_per_scan"] = t_pyr / 2
    t_enc, levels = median_time(lambda: model.encoder(pa), repeats)
    result["kpconv_kernels"] = "numba" if kpconv_kernels.available() else "tensor (numba not installed)"
    fast, tensor = [], []
    for _ in range(repeats):  # alternating, so machine load hits both alike
        fast.append(median_time(lambda: model.encoder(pa), 1)[0])
        with kpconv_kernels.disabled():
            tensor.append(median_time(lambda: model.encoder(pa), 1)[0])
    result["encoder_s_per_scan"] = statistics.median(fast)
    result["encoder_tensor_path_s_per_scan"] = statistics.median(tensor)
    result["encoder_compiled_speedup"] = statistics.median(tensor) / statistics.median(fast)
    result["pyramid_plus_encoder_s_per_scan"] = result["pyramid_s_per_scan"] + statistics.median(fast)
    t_glob, _ = median_time(lambda: model.global_head(levels[-1]), repeats)
    t_dec, _ = median_time(lambda: model.decoder(pa, levels), repeats)
    t_describe, _ = median_time(lambda: model.describe(pa), repeats)
    t_encode_full, _ = median_time(lambda: model.encode(pa), repeats)
    fa, fb = model.encode(pa), model.encode(pb)
    blocks: dict[str, list[float]] = {}
    t_match = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = model.match(fa, fb)
        t_match.append(time.perf_counter() - t)
        for k, v in out["timings"].items():
            blocks.setdefault(k, []).append(v)
    per_block = {"encoder": t_enc, "global_head": t_glob, "decoder": t_dec}
    per_block.update({k: statistics.median(v) for k, v in blocks.items() if k != "decoder"})
    result["per_block_s"] = per_block
    result["retrieval_s_per_scan"] = t_describe  # encoder + NetVLAD
    result["registration_encode_s_per_scan"] = t_encode_full  # encoder + NetVLAD + decoder
    result["match_cached_s_per_pair"] = statistics.median(t_match)  # RoFormer .. solver, features cached
    result["pair_from_scratch_s"] = 2 * t_encode_full + statistics.median(t_match)
    result["nodes"] = [len(out["nodes_a"]), len(out["nodes_b"])]
    result["correspondences"] = len(out["corr_a"])
    cached = sum(x.numel() * x.element_size() for x in (fa.points, fa.coarse_points, fa.coarse_feats, fa.dense))
    result["cached_feature_mb_per_scan"] = cached / 2**20
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="small")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    print(json.dumps(run(args.config, args.repeats, args.threads), indent=2))


if __name__ == "__main__":
    main()
