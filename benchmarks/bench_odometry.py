"""Per-scan time of the odometry plugins: kiss_icp (plugin vs kiss-icp called directly), aloam, floam.

The overhead compares the plugin with `plane_refine: off` (kiss-icp's own poses, so the same work plus
the plugin's degeneracy and bookkeeping) with kiss-icp direct; `kiss_icp plugin, plane_refine full` is
the plugin as the configs run it, whose point-to-plane refinement is extra work, timed on its own row.

Usage: python benchmarks/bench_odometry.py [--beams 64] [--azimuths 1024] [--scans 20] [--repeats 12]
`run(scans=None) -> dict` is what `make bench` calls; without scans it ray-casts a drive through
tests/synthetic.py's street (with street furniture). Times are medians over interleaved repeats of the mean
per-scan wall time, and process CPU time next to it (the machines are shared and noisy), after one
warm-up round; the kiss_icp overhead is the median of the rounds' plugin/direct ratios. The rounds
alternate which case runs first, and an even number of them (the default) runs each order equally
often: on this host the case that opens a round ran about 2.5 % slower (paired ratios 1.09 with
kiss-icp first, 1.14 with the plugin first, in one 12-round run), so an odd count biased the median.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def make_scans(n: int = 20, beams: int = 64, azimuths: int = 1024, seed: int = 0):
    from tests.plugins.odometry.scenes import furnished_street
    from tests.synthetic import pose_xy_yaw, scan_at

    scene = furnished_street(seed=seed)
    return [scan_at(scene, pose_xy_yaw(1.0 * i, 0.3 * np.sin(i / 6.0), 0.01 * i), beams=beams,
                    azimuths=azimuths, index=i, noise=0.02, seed=i) for i in range(n)]


# Each case builds its odometry outside the timed loop (loading the registry and constructing a
# component are start-up costs, not per-scan ones) and returns the per-scan call.
def _kiss_direct():
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

    config = KISSConfig()
    config.data.deskew = False
    config.mapping.voxel_size = 1.0
    kiss = KissICP(config)
    return lambda s: kiss.register_frame(s.points.astype(np.float64), np.zeros(0))


def _plugin(name, **settings):
    def build():
        from lcr_core.registry import load_registry

        return load_registry().build("odometry", {"name": name, **settings}).register_frame
    return build


def run(scans=None, repeats: int = 12, dense: bool = True) -> dict:
    """`dense`: also compare kiss_icp plugin and direct on 64 x 2048 scans (KITTI's density, about
    120k points): the plugin's degeneracy costs about 0.5 ms a scan whatever the scan's size."""
    out = _run(scans if scans is not None else make_scans(), repeats)
    if dense:
        out["dense_64x2048"] = _run(make_scans(azimuths=2048), repeats, kiss_only=True)
    return out


def _run(scans, repeats: int, kiss_only: bool = False) -> dict:
    cases = {"kiss-icp direct": _kiss_direct, "kiss_icp plugin": _plugin("kiss_icp", plane_refine="off")}
    if not kiss_only:
        cases.update({"kiss_icp plugin, plane_refine full": _plugin("kiss_icp", plane_refine="full"),
                      "aloam": _plugin("aloam"), "floam": _plugin("floam")})
    out = {"scans": len(scans), "points_mean": float(np.mean([len(s) for s in scans]))}
    walls: dict[str, list[float]] = {name: [] for name in cases}
    cpus: dict[str, list[float]] = {name: [] for name in cases}
    names = list(cases)
    for r in range(repeats + 1):  # interleaved, so a burst of load on the machine hits every case alike
        order = names if r % 2 else names[::-1]  # alternating, so neither kiss case always runs first
        for name in order:
            step = cases[name]()
            w0, c0 = time.perf_counter(), time.process_time()
            for scan in scans:
                step(scan)
            if r:  # the first round warms up (kernel caches, registry imports, allocator)
                walls[name].append((time.perf_counter() - w0) / len(scans))
                cpus[name].append((time.process_time() - c0) / len(scans))
    for name in cases:
        out[name] = {"ms_per_scan": 1e3 * float(np.median(walls[name])),
                     "cpu_ms_per_scan": 1e3 * float(np.median(cpus[name])),
                     "hz": 1.0 / float(np.median(walls[name]))}
    # The overhead from the runs side by side: the median of the per-round ratios, so a slow round
    # (load from elsewhere) cancels instead of landing on one case's median.
    for kind, times in (("wall", walls), ("cpu", cpus)):
        ratios = np.array(times["kiss_icp plugin"]) / np.array(times["kiss-icp direct"])
        out[f"kiss_plugin_overhead_pct_{kind}"] = float(100 * (np.median(ratios) - 1))
    print(f"odometry on {len(scans)} scans of {out['points_mean']:.0f} points (median of {repeats} runs)")
    print(f"{'':36s} {'ms/scan':>9s} {'cpu ms':>8s} {'Hz':>6s}")
    for name in cases:
        r = out[name]
        print(f"{name:36s} {r['ms_per_scan']:9.1f} {r['cpu_ms_per_scan']:8.1f} {r['hz']:6.1f}")
    print(f"kiss_icp plugin (plane_refine off) overhead: {out['kiss_plugin_overhead_pct_wall']:.1f} % wall, "
          f"{out['kiss_plugin_overhead_pct_cpu']:.1f} % cpu (median of paired rounds)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--beams", type=int, default=64)
    ap.add_argument("--azimuths", type=int, default=1024)
    ap.add_argument("--scans", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=12)
    a = ap.parse_args()
    run(make_scans(a.scans, a.beams, a.azimuths), repeats=a.repeats)


if __name__ == "__main__":
    main()
