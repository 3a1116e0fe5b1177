"""`make bench`: run every benchmark module's `run()`, write bench.json, print the figures and a
markdown table of the project's speed and memory targets next to the measured values.

Each `benchmarks/bench_*.py` exposes `run() -> dict` of named figures. Every module runs in its own
subprocess with a time limit (a slow or hanging module is reported, the others still run) and its
own torch/BLAS state. Ratios are measured side by side inside one module run, because these
machines are noisy. `--quick` shrinks the largest workloads (for a smoke run; the targets table
says which figures then differ from the targets' sizes). `--markdown FILE` also writes the table to
FILE, between its BEGIN / END marker lines when it has them (docs/benchmarks.md), else as the whole file.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

# Module-specific keyword arguments: runs that also report torch with one and two threads (on a
# loaded 2-core machine one thread is often faster), and smaller workloads for --quick.
# bench_lcrnet_plugins' own 1M-key index run does not fit the time on two cores: bench_index does it.
VARIANTS: dict[str, list[tuple[str, dict]]] = {
    "bench_solvers": [("", {"threads": 1}), ("_torch2", {"threads": 2})],
    "bench_lcrnet_plugins": [("", {"large": 0})],
    "bench_lcrnet": [("", {"threads": 1})],  # as the plugins run: 2 threads on 2 loaded cores spin-wait
    # The whole 4,572 scans take about 45 min for the six runs on two cores: `python benchmarks/bench_long.py`.
    "bench_long": [("", {"frames": 600})],
}
QUICK: dict[str, dict] = {
    "bench_classic": {"keys": 2000, "nodes": 2000},
    "bench_odometry": {"repeats": 1},
    "bench_sim": {"repeats": 3},
    "bench_lcrnet": {"repeats": 1, "paper_size": False},
    "bench_long": {"frames": 200, "configs": ("aloam",), "budgets": ("null", "32MB")},
}


# ---- child: run one module ----------------------------------------------------------------------------
def _child(path: Path, out: Path, kwargs: dict) -> int:
    import importlib.util

    sys.path.insert(0, str(ROOT))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    import inspect

    accepted = inspect.signature(module.run).parameters
    result = module.run(**{k: v for k, v in kwargs.items() if k in accepted})
    out.write_text(json.dumps(result, default=_plain))
    return 0


def _plain(value):
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def _run_module(path: Path, kwargs: dict, limit: float, quick: bool) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_") as tmp:
        out = Path(tmp) / "result.json"
        env = dict(os.environ, LCR_BENCH_QUICK="1" if quick else "0")
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(path), "--child-out", str(out),
               "--child-kwargs", json.dumps(kwargs)]
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, start_new_session=True)
        try:
            rc = proc.wait(timeout=limit)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return {"error": f"time limit of {limit:.0f} s reached"}
        except KeyboardInterrupt:
            os.killpg(proc.pid, signal.SIGKILL)
            raise
        if rc != 0 or not out.is_file():
            return {"error": f"exit code {rc} (traceback above)"}
        return json.loads(out.read_text())


# ---- targets ------------------------------------------------------------------------------------------
@dataclass
class Target:
    figure: str
    value: Callable[[dict], Any]  # from the whole results dict; KeyError/TypeError: not measured
    target: str
    check: Callable[[float], bool] | None = None  # None: reported, no pass/fail
    unit: str = ""


def _get(results: dict, *path):
    node = results
    for key in path:
        if isinstance(node, dict) and ("error" in node or "skipped" in node):
            raise KeyError(node.get("error") or "skipped, " + node["skipped"])
        if not isinstance(node, dict) or key not in node:
            raise KeyError(f"{key} missing")
        node = node[key]
    return node


def _slam_targets(results: dict) -> list[Target]:
    configs = results.get("bench_slam", {}).get("configs", {})
    out = []
    for name in configs or ("kiss_icp", "aloam", "floam", "kiss_icp_sc_icp", "aloam_sc_icp", "floam_sc_icp",
                             "aloam_lcrnet"):
        extra = " (relocalization 2.5 Hz, loop closing 1 Hz)" if "lcrnet" in name else ""
        extra += ", both laps of sim-demo, threaded" if name == "aloam_lcrnet_full" else ""
        extra += ", both laps of sim-demo" if name == "aloam_sc_icp_full" else ""
        out.append(Target(f"lcr slam {name}: frames per second", lambda r, n=name: _get(r, "bench_slam", "configs", n,
                          "hz"), f">= 10 Hz (real time at 10 Hz){extra}", lambda v: v >= 10.0, "Hz"))
        out.append(Target(f"lcr slam {name}: peak memory", lambda r, n=name: _get(r, "bench_slam", "configs", n,
                          "peak_rss_mb"), "reported", None, "MB"))
    return out


def _long(results: dict, name: str, key: str):
    return _get(results, "bench_long", "configs", name, key)


def _growth_rule(bounded: bool, keyframes) -> tuple[str, Callable[[float], bool] | None]:
    """The growth target holds for runs of at least 1,000 keyframes: in a shorter one the budget fills
    only part-way through (about 130 keyframes at 128 MB), so the slope still holds the filling."""
    if not bounded:
        return "reported (no budget)", None
    if not keyframes or keyframes < 1000:
        return f"reported ({keyframes or 0} keyframes; judged on runs of 1,000 or more: <= 100 MB)", None
    return "<= 100 MB", lambda v: v <= 100.0


def _long_targets(results: dict) -> list[Target]:
    """bench_long's rows: the targets hold for the whole 4,572-scan sequence; make bench runs its first
    600 scans (the `sequence` row says which), `python benchmarks/bench_long.py` the whole of it."""
    long = results.get("bench_long", {})
    configs = long.get("configs", {})
    out = [Target("long sequence (bench_long)", lambda r: _get(r, "bench_long", "sequence"), "4,572 scans, 64 x 1024",
                  None, "")] if configs else []
    for name in configs:
        config, rest = name.split("_budget_")
        budget, _, mode = rest.partition("_")  # a mode other than sync is a suffix: _threaded
        bounded = budget != "null"
        where = f"{config}, memory_budget={budget}" + (f", {mode}" if mode else "")
        peak = 1500.0 if "lcrnet" in config else 1000.0
        out += [Target(f"{where}: frames per second", lambda r, n=name: _long(r, n, "hz"), ">= 10 Hz",
                       lambda v: v >= 10.0, "Hz"),
                Target(f"{where}: scans per CPU-second", lambda r, n=name: _long(r, n, "hz_per_cpu_second"),
                       "reported (a floor of the rate on an idle machine)", None, "Hz"),
                Target(f"{where}: peak memory", lambda r, n=name: _long(r, n, "peak_rss_mb"),
                       f"<= {peak:.0f} MB" if bounded else "reported (no budget)",
                       (lambda v, p=peak: v <= p) if bounded else None, "MB"),
                Target(f"{where}: growth per 1,000 keyframes", lambda r, n=name: _long(r, n, "mb_per_1000_keyframes"),
                       *_growth_rule(bounded, configs[name].get("keyframes")), "MB")]
        if bounded:
            out += [Target(f"{where}: APE change from no budget", lambda r, n=name: _long(r, n, "ape_change_m"),
                           "<= 0.01 m", lambda v: v <= 0.01, "m"),
                    Target(f"{where}: the same accepted loops as no budget",
                           lambda r, n=name: int(_long(r, n, "same_loops_as_unbudgeted")), "1 (yes)",
                           lambda v: v == 1, "")]
    return out


TARGETS = [
    Target("kiss_icp plugin (plane_refine off) overhead vs kiss-icp direct (64 x 1024, 65k points)",
           lambda r: _get(r, "bench_odometry", "kiss_plugin_overhead_pct_wall"), "<= 10 %", lambda v: v <= 10.0, "%"),
    Target("kiss_icp plugin (plane_refine off) overhead vs kiss-icp direct (64 x 2048, KITTI density)",
           lambda r: _get(r, "bench_odometry", "dense_64x2048", "kiss_plugin_overhead_pct_wall"), "<= 10 %",
           lambda v: v <= 10.0, "%"),
    Target("kiss_icp plugin CPU-time overhead (64 x 1024)",
           lambda r: _get(r, "bench_odometry", "kiss_plugin_overhead_pct_cpu"), "reported", None, "%"),
    Target("odometry kiss_icp per scan (plane_refine full, the configs' setting)",
           lambda r: _get(r, "bench_odometry", "kiss_icp plugin, plane_refine full", "ms_per_scan"),
           "<= 100 ms (10 Hz)", lambda v: v <= 100.0, "ms"),
    Target("odometry kiss_icp per scan, plane_refine off",
           lambda r: _get(r, "bench_odometry", "kiss_icp plugin", "ms_per_scan"), "reported", None, "ms"),
    Target("odometry aloam per scan", lambda r: _get(r, "bench_odometry", "aloam", "ms_per_scan"),
           "<= 100 ms (10 Hz)", lambda v: v <= 100.0, "ms"),
    Target("odometry floam per scan", lambda r: _get(r, "bench_odometry", "floam", "ms_per_scan"),
           "<= 100 ms (10 Hz)", lambda v: v <= 100.0, "ms"),
    Target("LCR-Net registration mode / retrieval mode (plugins)",
           lambda r: _get(r, "bench_lcrnet_plugins", "registration_vs_retrieval_ratio"), ">= 6x (median of paired rounds)",
           lambda v: v >= 6.0, "x"),
    Target("LCR-Net retrieval mode per scan (plugins)",
           lambda r: _get(r, "bench_lcrnet_plugins", "retrieval_mode_ms_per_scan"), "reported (paper: 50 ms, GPU)",
           None, "ms"),
    Target("LCR-Net one pair from scratch / retrieval per scan (model, shipped weights, 1 torch thread)",
           lambda r: _get(r, "bench_lcrnet", "pair_from_scratch_vs_retrieval_ratio"), ">= 6x (median of paired rounds)",
           lambda v: v >= 6.0, "x"),
    Target("the same at the paper's sizes (configs/model/full.yaml, random weights)",
           lambda r: _get(r, "bench_lcrnet", "paper_size_pair_from_scratch_vs_retrieval", "ratio"),
           "reported (is the ratio the model's or the CPU's?)", None, "x"),
    Target("LGR vs RANSAC, same matches (solvers, 1 torch thread)",
           lambda r: _get(r, "bench_solvers", "lgr_speedup"),
           ">= 20x", lambda v: v >= 20.0, "x"),
    Target("LGR vs RANSAC, same matches (solvers, 2 torch threads)",
           lambda r: _get(r, "bench_solvers_torch2", "lgr_speedup"), ">= 20x", lambda v: v >= 20.0, "x"),
    Target("LGR vs RANSAC, network's correspondences (plugins)",
           lambda r: _get(r, "bench_lcrnet_plugins", "ransac_vs_lgr_ratio"), ">= 20x", lambda v: v >= 20.0, "x"),
    Target("Open3D FPFH+RANSAC per pair / LGR", lambda r: _get(r, "bench_classic", "fpfh_ransac_ms") / (
        1e3 * _get(r, "bench_solvers", "lgr_s")), "reported (LGR should be far faster)", None, "x"),
    Target("Open3D point-to-plane ICP per pair / LGR", lambda r: _get(r, "bench_classic", "icp_ms") / (
        1e3 * _get(r, "bench_solvers", "lgr_s")), "reported", None, "x"),
    Target("numpy brute force / FAISS flat, 5k keys",
           lambda r: _get(r, "bench_lcrnet_plugins", "numpy_vs_faiss_ratio_5k"), "reported", None, "x"),
    Target("numpy brute force / FAISS flat, 1M keys (quick: 100k)",
           lambda r: _get(r, "bench_index", "numpy_vs_faiss_flat_ratio"),
           "reported", None, "x"),
    Target("FAISS flat query, 1M keys (quick: 100k)",
           lambda r: _get(r, "bench_index", "flat_ms"), "reported", None, "ms"),
    Target("FAISS IVF recall@1, 1M keys (quick: 100k)",
           lambda r: _get(r, "bench_index", "ivf", "recall_at_1"), ">= 0.9 (ours)",
           lambda v: v >= 0.9),
    Target("FAISS IVF query, 1M keys (quick: 100k)",
           lambda r: _get(r, "bench_index", "ivf", "query_ms"), "reported", None, "ms"),
    Target("FAISS HNSW recall@1 (keys: bench_index.hnsw.keys)",
           lambda r: _get(r, "bench_index", "hnsw", "recall_at_1"),
           ">= 0.9 (ours), at 1M keys", lambda v: v >= 0.9),
    Target("FAISS HNSW query (keys: bench_index.hnsw.keys)",
           lambda r: _get(r, "bench_index", "hnsw", "query_ms"),
           "reported", None, "ms"),
    Target("iSAM2 update with a loop, 5,000-node graph (quick: 2,000)",
           lambda r: _get(r, "bench_classic", "isam2_loop_ms"),
           "reported (in the loop-closing thread; tracking does not wait for it)", None, "ms"),
    Target("tracking stall while that update runs (a keyframe added meanwhile)",
           lambda r: _get(r, "bench_classic", "isam2_tracking_stall_ms"),
           "<= 100 ms (one 10 Hz frame)", lambda v: v <= 100.0, "ms"),
    Target("iSAM2 nodes in that graph",
           lambda r: _get(r, "bench_classic", "isam2_nodes"), "5000", lambda v: v >= 5000),
    Target("simulator: one 64 x 2048 scan", lambda r: _get(r, "bench_sim", "scan_ms"), "<= 50 ms",
           lambda v: v <= 50.0, "ms"),
]


def evaluate_targets(results: dict) -> dict:
    table = {}
    for t in TARGETS + _slam_targets(results) + _long_targets(results):
        try:
            value = t.value(results)
        except (KeyError, TypeError, ZeroDivisionError) as exc:
            missing = exc.args[0] if exc.args else exc
            table[t.figure] = {"value": None, "target": t.target, "met": None, "note": f"not measured: {missing}"}
            continue
        met = None if t.check is None or not isinstance(value, (int, float)) else bool(t.check(value))
        table[t.figure] = {"value": value, "unit": t.unit, "target": t.target, "met": met}
    return table


def markdown(table: dict) -> str:
    lines = ["| figure | measured | target | met |", "| --- | --- | --- | --- |"]
    for figure, row in table.items():
        v = row["value"]
        unit = row.get("unit", "")
        if v is None:
            shown = row.get("note", "n/a")
        elif isinstance(v, float):
            shown = (f"{v:.3g} {unit}" if abs(v) < 1000 else f"{v:.0f} {unit}").strip()
        else:
            shown = f"{v} {unit}"
        met = {True: "yes", False: "**no**", None: "-"}[row["met"]]
        lines.append(f"| {figure} | {shown} | {row['target']} | {met} |")
    return "\n".join(lines) + "\n"


BEGIN, END = "<!-- make bench: begin -->", "<!-- make bench: end -->"


def splice_markdown(existing: str | None, table: str, meta: dict) -> str:
    """`existing` with the text between its BEGIN and END lines replaced by the run's line and `table`;
    the two alone when `existing` is None or lacks either marker."""
    stolen = f", {meta['cpu_steal_s']:.0f} s of CPU stolen by the host" if meta.get("cpu_steal_s") else ""
    load = meta.get("load_average") or [float("nan")]
    block = (f"{BEGIN}\n`make bench` on {meta['date']}, {meta['cpus']} CPUs, {meta['total_seconds']:.0f} s, "
             f"load average {load[0]:.1f}{stolen}{' (--quick)' if meta.get('quick') else ''}:\n\n{table}{END}")
    if existing is None or BEGIN not in existing or END not in existing.split(BEGIN, 1)[1]:
        return block + "\n"
    head, rest = existing.split(BEGIN, 1)
    return head + block + rest.split(END, 1)[1]


def _flatten(prefix: str, obj, out: dict) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = obj


def cpu_steal_s() -> float | None:
    """Seconds of CPU time the hypervisor gave other guests (all cores), from /proc/stat; None where
    the kernel does not say. On a shared host a module that lost much of it ran slow for that reason."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _since(before: float | None) -> float | None:
    now = cpu_steal_s()
    return None if before is None or now is None else round(now - before, 2)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default="bench.json")
    parser.add_argument("--only", nargs="*", help="module names, e.g. bench_sim")
    parser.add_argument("--quick", action="store_true", help="smaller workloads (a smoke run)")
    parser.add_argument("--limit", type=float, default=360.0, help="seconds per module run")
    parser.add_argument("--markdown", default=None, help="also write the targets table to this file")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--child-out", help=argparse.SUPPRESS)
    parser.add_argument("--child-kwargs", default="{}", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return _child(Path(args.child), Path(args.child_out), json.loads(args.child_kwargs))

    results: dict = {}
    failed = []
    total, steal = time.perf_counter(), cpu_steal_s()
    for path in sorted(HERE.glob("bench_*.py")):
        if args.only and path.stem not in args.only:
            continue
        for suffix, kwargs in VARIANTS.get(path.stem, [("", {})]):
            name = path.stem + suffix
            kwargs = {**kwargs, **(QUICK.get(path.stem, {}) if args.quick else {})}
            print(f"== {name} {json.dumps(kwargs) if kwargs else ''}", flush=True)
            start, module_steal = time.perf_counter(), cpu_steal_s()
            results[name] = _run_module(path, kwargs, args.limit, args.quick)
            results[name]["_seconds"] = round(time.perf_counter() - start, 1)
            results[name]["_cpu_steal_s"] = _since(module_steal)
            if "error" in results[name]:
                failed.append(name)
                print(f"   {name}: {results[name]['error']}", flush=True)
    table = evaluate_targets(results)
    meta = {"quick": args.quick, "total_seconds": round(time.perf_counter() - total, 1),
            "date": time.strftime("%Y-%m-%d"),
            "cpus": os.cpu_count(), "load_average": list(os.getloadavg()), "cpu_steal_s": _since(steal)}
    sys.path.insert(0, str(ROOT))
    from lcr_core.io import atomic_write_text  # no half-written bench.json after a kill

    atomic_write_text(args.out, json.dumps({**results, "targets": table, "_meta": meta}, indent=2, sort_keys=True,
                                           default=_plain) + "\n")
    flat: dict = {}
    _flatten("", results, flat)
    width = max(map(len, flat), default=10)
    print(f"\n{'figure':<{width}}  value")
    for key, value in flat.items():
        shown = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {shown}")
    md = markdown(table)
    print("\n" + md)
    if args.markdown:
        path = Path(args.markdown)
        atomic_write_text(path, splice_markdown(path.read_text() if path.is_file() else None, md, meta))
    stolen = f", {meta['cpu_steal_s']:.0f} s of CPU stolen by the host" if meta["cpu_steal_s"] else ""
    print(f"wrote {args.out} in {meta['total_seconds']:.0f} s{stolen}" + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
