"""Long sequences: peak memory, memory per 1,000 keyframes and frames per second of `lcr slam` over a
KITTI-00-length synthetic route, with and without a keyframe memory budget.

sim-long-00 is 4,572 scans of 64 x 1024 rays (3.8 km, a town grid's outer loop both ways, then inner
loops: revisits in both directions). Each config and budget runs in its own subprocess (the real
command line, as bench_slam does); the child samples its resident memory and keyframe count every 50
scans, so the growth per 1,000 keyframes is the slope of RSS over keyframes past the first third of
the run (warm-up: models, caches, the odometry's local map). `budget` "null" keeps every keyframe
scan in memory (the behaviour before the store); with a budget the scans beyond it wait on disk
and the slope is what a keyframe still costs in memory (poses, descriptors, graph). For aloam_lcrnet
the child also reports the LCR-Net feature cache's tensors (bounded by `cache_size` scans).

The full size takes long on two shared cores: measured on 600 and 1,500 frames, aloam runs at
17-26 Hz, aloam_sc_icp at 15-18 Hz and aloam_lcrnet at 6-13 Hz, so the six runs of 4,572 scans take
about 45 minutes (25 of them aloam_lcrnet), plus 4 minutes to generate the sequence. `--frames` sets the size; `make bench` runs 600 frames, --quick 200 of aloam.

Run: .venv/bin/python benchmarks/bench_long.py [--frames 4572] [--configs aloam] [--budgets null 128MB]
     [--modes sync threaded]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PRESET = "sim-long-00"
AZIMUTHS = 1024
CONFIGS = ("aloam", "aloam_sc_icp", "aloam_lcrnet")
BUDGETS = ("null", "128MB")
WEIGHTS = ROOT / "weights" / "lcrnet_sim.pt"

_CHILD = r"""
import json, os, resource, sys
from lcr_core.slam import system as system_mod

samples, page = [], os.sysconf("SC_PAGE_SIZE")
track = system_mod.SlamSystem.track


def sampled(self, scan, prepared=None):
    record = track(self, scan, prepared)
    if len(self.scans) % 50 == 0:
        with open("/proc/self/statm") as fh:
            rss = int(fh.read().split()[1]) * page
        samples.append((len(self.scans), len(self.kmap.keyframes), rss / 2**20))
    return record


system_mod.SlamSystem.track = sampled
from lcr_core.cli import main

rc = main(sys.argv[2:])
cache = {"entries": 0, "tensor_mb": 0.0}
if "plugins.lcrnet_common" in sys.modules:
    import torch
    common = sys.modules["plugins.lcrnet_common"]
    for fc in list(common._FEATURES.values()):
        for ref, entry in list(fc._items.values()):
            cache["entries"] += 1
            for value in vars(entry.features).values():
                if isinstance(value, torch.Tensor):
                    cache["tensor_mb"] += value.element_size() * value.nelement() / 2**20
usage = resource.getrusage(resource.RUSAGE_SELF)
json.dump({"rc": rc, "maxrss_mb": usage.ru_maxrss / 1024.0, "cpu_s": usage.ru_utime + usage.ru_stime,
           "samples": samples, "feature_cache": cache}, open(sys.argv[1], "w"))
sys.exit(rc)
"""


def growth_per_1000(samples: list[tuple[int, int, float]]) -> float | None:
    """MB of resident memory per 1,000 keyframes: the least-squares slope past the first third."""
    if len(samples) < 4:
        return None
    kf = np.array([s[1] for s in samples], float)
    rss = np.array([s[2] for s in samples], float)
    late = kf >= kf.max() / 3
    if late.sum() < 3 or np.ptp(kf[late]) == 0:
        return None
    return float(np.polyfit(kf[late], rss[late], 1)[0] * 1000)


def _one(config: str, frames: int, budget: str, cache: Path, out: Path, timeout: float, mode: str = "sync") -> dict:
    stats = out / "child.json"
    args = [sys.executable, "-c", _CHILD, str(stats), "slam", config, f"output_dir={out}",
            f"dataset.preset={PRESET}", f"dataset.azimuths={AZIMUTHS}", f"dataset.cache_dir={cache}",
            f"dataset.frames={frames}", "dataset.progress=false", "system.progress=false",
            "system.checkpoint_every=0", f"system.memory_budget={budget}", f"system.mode={mode}"]
    start = time.perf_counter()
    try:
        proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    if proc.returncode != 0 or not stats.is_file():
        return {"error": f"exit {proc.returncode}: {(proc.stderr.strip().splitlines() or ['?'])[-1]}"}
    summary = json.loads((out / "summary.json").read_text())
    child = json.loads(stats.read_text())
    # scans per CPU-second of the whole process (every thread, imports and model loading included): a
    # floor of the rate on an idle machine, where the second core works in parallel instead of in turn
    res = {"hz": summary["hz"], "frames": summary["frames"], "run_s": summary["seconds"],
           "hz_per_cpu_second": round(summary["frames"] / max(child["cpu_s"], 1e-9), 2),
           "load_average": round(os.getloadavg()[0], 2),
           "process_wall_s": round(time.perf_counter() - start, 1), "keyframes": summary["keyframes"],
           "peak_rss_mb": round(child["maxrss_mb"], 1), "mb_per_1000_keyframes": growth_per_1000(child["samples"]),
           "loops_accepted": summary["loops_accepted"], "keyframe_scans": summary.get("keyframe_scans"),
           "rss_samples": child["samples"][::4]}
    if child["feature_cache"]["entries"]:
        res["lcrnet_feature_cache"] = child["feature_cache"]
    if "ape_rmse" in summary:
        res["ape_rmse"] = summary["ape_rmse"]
    with open(out / "loops.csv") as fh:  # which loops entered the graph, to compare across budgets
        rows = list(csv.DictReader(fh))
    res["accepted_loops"] = [[int(r["query"]), int(r["match"])] for r in rows if r["accepted"] == "1"]
    return res


def run(frames: int | None = None, configs: tuple[str, ...] | None = None,
        budgets: tuple[str, ...] | None = None, timeout: float = 3600.0, modes: tuple[str, ...] = ("sync",)) -> dict:
    from lcr_core.data.sim.sequences import get_spec
    from lcr_core.data.sim.writer import generate

    quick = os.environ.get("LCR_BENCH_QUICK", "") == "1"
    frames = frames or (300 if quick else 4572)
    cache = ROOT / "cache" / "sim"
    t = time.perf_counter()  # generated here, where the sim dataset looks for it, so runs time SLAM alone
    generate(PRESET, cache / f"{PRESET}-seed{get_spec(PRESET).seed}-{frames}f-{AZIMUTHS}az", frames=frames,
             azimuths=AZIMUTHS, progress=False)
    result: dict = {"sequence": f"{PRESET}, first {frames} frames, 64 x {AZIMUTHS}",
                    "sim_generate_s": round(time.perf_counter() - t, 1), "configs": {}}
    with tempfile.TemporaryDirectory(prefix="bench_long_") as tmp:
        runs = [(c, m, b) for c in configs or CONFIGS for m in modes for b in budgets or BUDGETS]
        for config, mode, budget in runs:
            name = f"{config}_budget_{budget}" + ("" if mode == "sync" else f"_{mode}")
            if "lcrnet" in config and not WEIGHTS.is_file():
                result["configs"][name] = {"skipped": f"{WEIGHTS.relative_to(ROOT)} not found"}
                continue
            out = Path(tmp) / name
            out.mkdir()
            res = result["configs"][name] = _one(config, frames, budget, cache, out, timeout, mode)
            res["mode"] = mode
            free = result["configs"].get(name.replace(f"_budget_{budget}", "_budget_null"), {})
            if budget != "null" and "ape_rmse" in res and "ape_rmse" in free:
                res["ape_change_m"] = round(abs(res["ape_rmse"] - free["ape_rmse"]), 4)
                res["same_loops_as_unbudgeted"] = res["accepted_loops"] == free["accepted_loops"]
            shown = {k: v for k, v in res.items() if k not in ("rss_samples", "accepted_loops")}
            print(name, json.dumps(shown), flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=None)
    parser.add_argument("--configs", nargs="*", default=None)
    parser.add_argument("--budgets", nargs="*", default=None, help="system.memory_budget values; null: none")
    parser.add_argument("--modes", nargs="*", default=["sync"], choices=["sync", "threaded"],
                        help="system.mode values (threaded: loop closing on the second core)")
    args = parser.parse_args()
    print(json.dumps(run(args.frames, tuple(args.configs) if args.configs else None,
                         tuple(args.budgets) if args.budgets else None, modes=tuple(args.modes)), indent=2))


if __name__ == "__main__":
    main()
