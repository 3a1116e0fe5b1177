"""End to end: `lcr slam` frames per second and peak memory of each shipped SLAM config.

Each config runs in its own subprocess (the real command line) on the first `frames` scans of the
64-beam sim-demo sequence, generated here first; peak memory is that process's ru_maxrss. Target:
faster than real time at 10 Hz. The LCR-Net configs need weights/lcrnet_sim.pt; without it they are
skipped with a note. In the first lap there are no revisits, so loop closing costs only its
descriptors there; `<config>_full` rows (aloam_sc_icp, and aloam_lcrnet threaded) run all 390 frames
of both laps, where every revisit is registered (not with --quick).

Run: .venv/bin/python benchmarks/bench_slam.py [--frames 150] [--configs kiss_icp aloam]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

CLASSICAL = ("kiss_icp", "aloam", "floam", "kiss_icp_sc_icp", "aloam_sc_icp", "floam_sc_icp")
LCRNET = ("aloam_lcrnet",)
WEIGHTS = ROOT / "weights" / "lcrnet_sim.pt"
TARGET_HZ = 10.0
PRESET = "sim-demo"

_CHILD = """
import json, resource, sys
from lcr_core.cli import main
rc = main(sys.argv[2:])
json.dump({"rc": rc, "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}, open(sys.argv[1], "w"))
sys.exit(rc)
"""


def _one(config: str, frames: int | None, cache: Path, out: Path, extra: tuple[str, ...] = (),
         timeout: float = 900) -> dict:
    stats = out / "child.json"
    # Checkpoints off: they would measure pickling the state every 200 scans, not SLAM.
    args = [sys.executable, "-c", _CHILD, str(stats), "slam", config, f"output_dir={out}",
            f"dataset.cache_dir={cache}", f"dataset.frames={'null' if frames is None else frames}",
            "dataset.progress=false",
            "system.progress=false", "system.checkpoint_every=0", *extra]
    start = time.perf_counter()
    try:
        proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    wall = time.perf_counter() - start
    if proc.returncode != 0 or not stats.is_file():
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return {"error": f"exit {proc.returncode}: {tail}"}
    summary = json.loads((out / "summary.json").read_text())
    child = json.loads(stats.read_text())
    res = {"hz": summary["hz"], "frames": summary["frames"], "run_s": summary["seconds"],
           "process_wall_s": round(wall, 2), "peak_rss_mb": round(child["maxrss_mb"], 1),
           "keyframes": summary["keyframes"], "loops_accepted": summary["loops_accepted"],
           "relocalizations": summary["relocalizations"],
           "stage_s": summary.get("stage_seconds", {}), "target_hz": TARGET_HZ,
           "meets_target": summary["hz"] >= TARGET_HZ}
    if "ape_rmse" in summary:
        res["ape_rmse"] = summary["ape_rmse"]
    return res


def run(frames: int | None = None, configs: tuple[str, ...] | None = None) -> dict:
    quick = os.environ.get("LCR_BENCH_QUICK", "") == "1"
    frames = frames or (60 if quick else 150)
    cache = ROOT / "cache" / "sim"
    from lcr_core.data.sim.writer import generate

    t = time.perf_counter()
    generate(PRESET, cache / f"{PRESET}-seed7-{frames}f", frames=frames, progress=False)
    result: dict = {"sequence": f"{PRESET} (64 beams), first {frames} frames", "sim_generate_s": time.perf_counter() - t,
                    "configs": {}}
    wanted = configs or (CLASSICAL + LCRNET)
    with tempfile.TemporaryDirectory(prefix="bench_slam_") as tmp:
        for config in wanted:
            if config in LCRNET and not WEIGHTS.is_file():
                result["configs"][config] = {"skipped": f"{WEIGHTS.relative_to(ROOT)} not found (train it with "
                                                        "`lcr train`)", "target_hz": TARGET_HZ}
                continue
            out = Path(tmp) / config
            out.mkdir()
            if config in LCRNET:  # relocalization at 2.5 Hz and loop closing at 1 Hz are the config's own rates
                for mode in ("sync", "threaded"):  # threaded: the paper's three concurrent threads
                    sub = out / mode
                    sub.mkdir()
                    result["configs"][f"{config}_{mode}"] = _one(config, frames, cache, sub, (f"system.mode={mode}",))
            else:
                result["configs"][config] = _one(config, frames, cache, out)
            print(config, json.dumps(result["configs"].get(config, {})), flush=True)
        if not quick and configs is None:  # both laps: loop closing registers every revisit
            generate(PRESET, cache / f"{PRESET}-seed7-all", progress=False)
            for config, mode in (("aloam_sc_icp", "sync"), ("aloam_lcrnet", "threaded")):
                if config in LCRNET and not WEIGHTS.is_file():
                    continue
                out = Path(tmp) / f"{config}_full"
                out.mkdir()
                result["configs"][f"{config}_full"] = _one(config, None, cache, out, (f"system.mode={mode}",))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=None)
    parser.add_argument("--configs", nargs="*", default=None)
    args = parser.parse_args()
    print(json.dumps(run(args.frames, tuple(args.configs) if args.configs else None), indent=2))


if __name__ == "__main__":
    main()
