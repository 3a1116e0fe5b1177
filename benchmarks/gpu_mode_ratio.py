"""The LCR-Net mode ratio on an accelerator, where the paper measured it (50 ms retrieval vs 293 ms
registration on a GPU): bench_lcrnet's paired rounds, timed with the device synchronised, for the
shipped checkpoint and for the paper's sizes (configs/model/full.yaml, random weights).

Not a `make bench` module (its name has no bench_ prefix): the CPU machines measure bench_lcrnet. A
session lent a GPU runs this in one device call. It needs torch, numpy, numba, scipy and PyYAML
(the GPU image has them), and two scans in KITTI .bin (or .npy) form carried along, e.g.:

  mkdir -p .gpu && cp cache/sim/sim-demo-seed7-all/sequences/00/velodyne/00001[05].bin .gpu/
  python benchmarks/gpu_mode_ratio.py .gpu/000010.bin .gpu/000015.bin --out $OUT/gpu_ratio.json

Each round is a retrieval then a pair from scratch; `ratio` is the median of the rounds, `ratio_with_pyramids`
the same with the pyramids built inside the timing (as the plugins do, on the CPU with the compiled
search). Check it here first with `--device cpu --rounds 3`.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_lcrnet as bl  # noqa: E402


def read_scan(path: str) -> np.ndarray:
    if path.endswith(".npy"):
        return np.load(path)[:, :3].astype(np.float32)
    return np.fromfile(path, dtype=np.float32).reshape(-1, 4)[:, :3]


def measure(model, a: np.ndarray, b: np.ndarray, device: torch.device, rounds: int, warmup: int = 3) -> dict:
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    model = model.to(device)
    with torch.no_grad():
        pa, pb = model.pyramid(a), model.pyramid(b)
        bl.mode_ratio_rounds(model, pa, pb, warmup, sync)  # kernels, allocator, autotuning
        ratios = bl.mode_ratio_rounds(model, pa, pb, rounds, sync)
        with_pyramids = bl.paired_rounds(lambda: model.describe(model.pyramid(a)),
                                         lambda: model.match(model.encode(model.pyramid(a)),
                                                             model.encode(model.pyramid(b))), rounds, sync)
    return {"ratio": statistics.median(ratios), "rounds": ratios,
            "ratio_with_pyramids": statistics.median(pair / retrieval for retrieval, pair in with_pyramids),
            "retrieval_ms_with_pyramid": statistics.median(retrieval for retrieval, _ in with_pyramids) * 1e3,
            "pair_ms_with_pyramids": statistics.median(pair for _, pair in with_pyramids) * 1e3}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scans", nargs=2, help="two scans, KITTI .bin or .npy")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--rounds", type=int, default=bl.RATIO_ROUNDS)
    parser.add_argument("--out", default=None, help="also write the result here (JSON)")
    args = parser.parse_args()
    device = torch.device(args.device)
    a, b = (read_scan(p) for p in args.scans)
    result: dict = {"device": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
                    "torch": torch.__version__, "scans": args.scans, "points": [len(a), len(b)]}
    small, weights = bl.benchmarked_model(bl.load_config("small"))
    result["small"] = {"weights": weights, **measure(small, a, b, device, args.rounds)}
    torch.manual_seed(0)
    result["full"] = {"weights": "random (seed 0)",
                      **measure(bl.LCRNet(bl.load_config("full")).eval(), a, b, device, args.rounds)}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
