"""The `lcr` command line. Our own errors become one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from lcr_core.errors import ConfigError, LCRError

DEFAULT_SLAM = "default"


def cmd_plugins(args) -> int:
    from lcr_core.registry import load_registry

    registry = load_registry()
    for kind, comps in registry.components.items():
        for name in sorted(comps):
            print(f"{kind} {name} {comps[name].source}")
    return 0


def _compose(args, group: str = "slam"):
    from lcr_core import config

    return config.compose(args.config, args.overrides, group=group)


def cmd_config(args) -> int:
    from omegaconf import OmegaConf

    from lcr_core import config
    from lcr_core.slam.settings import SECTIONS

    cfg = _compose(args)
    config.validate(cfg, sections=SECTIONS)
    print(OmegaConf.to_yaml(cfg, resolve=True), end="")
    return 0


def cmd_slam(args) -> int:
    from lcr_core.slam import run

    cfg = _compose(args)
    summary = run.run(cfg)
    print(f"lcr slam: wrote {cfg.output_dir}: {run.summary_line(summary)}")
    return 0


def cmd_train(args) -> int:
    from lcr_core.lcrnet import train

    cfg = _compose(args, group="train")
    summary = train.train(cfg)
    best = ", ".join(f"{k} {v:.3f}" for k, v in (summary["best_metrics"] or {}).items() if isinstance(v, float))
    print(f"lcr train: wrote {summary['output_dir']}: {summary['epochs']} epochs, {summary['steps']} steps, "
          f"{summary['seconds']:.0f} s; best epoch {summary['best_epoch']}" + (f" ({best})" if best else ""))
    return 0


def cmd_register(args) -> int:
    import numpy as np

    from lcr_core.data.io import read_scan_file
    from lcr_core.registry import load_registry
    from lcr_core.types import Scan

    cfg = _compose(args)
    registry = load_registry()
    registration = registry.build("registration", cfg.registration, where="registration")
    scans = []
    for i, path in enumerate((args.source, args.target)):
        points, intensity = read_scan_file(path)
        scans.append(Scan(points, intensity, index=i))
    start = time.perf_counter()
    result = registration.register(scans[0], scans[1], None)
    seconds = time.perf_counter() - start
    print(json.dumps({"transform": np.asarray(result.transform).tolist(), "score": float(result.score),
                      "correspondences": int(result.correspondences), "seconds": round(seconds, 4)}))
    return 0


def cmd_relocalize(args) -> int:
    from lcr_core.data.io import read_scan_file
    from lcr_core.slam import mapfile
    from lcr_core.types import Scan

    points, intensity = read_scan_file(args.scan)
    result = mapfile.relocalize(args.map, Scan(points, intensity), args.overrides, args.top_k,
                                 workers=args.workers, exhaustive=args.exhaustive)
    print(json.dumps(result))
    return 0 if result["localized"] else 1


def cmd_calibrate(args) -> int:
    from lcr_core.slam import calibrate

    cfg = _compose(args)
    settings = calibrate.CalibrationSettings(
        spacing=args.spacing, exclude_recent=args.exclude_recent, revisit_distance=args.revisit_distance,
        top_k=args.top_k, max_pairs=args.max_pairs, precision=args.precision,
        retrieval_precision=args.retrieval_precision, stage=args.stage, max_degeneracy=args.max_degeneracy)
    presets = [p for p in (args.presets or "").split(",") if p.strip()]
    calibrate.run(cfg, settings, presets)
    return 0


CHECKPOINT_OPTIONS = ("pairs", "out", "kitti", "threads")


def cmd_eval(args) -> int:
    if args.kind == "checkpoint":
        return cmd_eval_checkpoint(args)
    given = [f"--{name}" for name in CHECKPOINT_OPTIONS if getattr(args, name) is not None]
    if given:
        raise ConfigError(f"lcr eval {args.kind}: {', '.join(given)} only apply to `lcr eval checkpoint`")
    from lcr_core.eval import runner

    if args.recompute:
        metrics = runner.recompute(args.recompute)
        print(json.dumps(metrics, indent=2, sort_keys=True))
        return 0
    cfg = runner.compose(args.kind, args.config or f"{args.kind}_sim", args.overrides)
    runner.evaluate(args.kind, cfg)
    print((Path(str(cfg.output_dir)) / "table.md").read_text(), end="")
    print(f"lcr eval: wrote {cfg.output_dir}/metrics.json")
    return 0


def cmd_eval_checkpoint(args) -> int:
    from lcr_core.lcrnet import evaluate

    if args.config is None:
        raise ConfigError("lcr eval checkpoint: give the checkpoint file, e.g. lcr eval checkpoint weights/lcrnet_sim.pt")
    if args.overrides or args.recompute:
        extra = " ".join(args.overrides) if args.overrides else "--recompute"
        raise ConfigError(f"lcr eval checkpoint: takes one checkpoint file and --pairs/--out/--kitti/--threads, "
                          f"not {extra}")
    report = evaluate.evaluate(args.config, 12 if args.pairs is None else args.pairs,
                               1 if args.threads is None else args.threads, kitti=args.kitti)
    if args.out:
        from lcr_core.io import atomic_write_json

        atomic_write_json(args.out, report)
        print(f"lcr eval: wrote {args.out}")
    return 0


def cmd_sweep(args) -> int:
    from lcr_core.experiments import sweep

    result = sweep.run_matrix(args.matrix, args.overrides)
    print(result.markdown, end="")
    failed = [c for c in result.rows if c.get("error")]
    print(f"lcr sweep: {len(result.rows)} cells ({len(failed)} failed); wrote {result.output_dir}/results.md and "
          "results.csv")
    return 1 if failed and args.strict else 0


def _add_config_args(p: argparse.ArgumentParser, default: str | None = DEFAULT_SLAM) -> None:
    p.add_argument("config", nargs="?" if default else None, default=default,
                   help="a config name in configs/slam/ or a YAML file")
    p.add_argument("overrides", nargs="*", help="group=option or a.b=value")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lcr", description="LiDAR loop closing and relocalization")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("plugins", help="list components: KIND NAME SOURCE").set_defaults(func=cmd_plugins)
    p = sub.add_parser("config", help="print the resolved config")
    _add_config_args(p)
    p.set_defaults(func=cmd_config)
    p = sub.add_parser("slam", help="run the SLAM system on a dataset")
    _add_config_args(p)
    p.set_defaults(func=cmd_slam)
    p = sub.add_parser("train", help="train LCR-Net (configs/train/: registration, linear_probe, fine_tune, "
                       "end_to_end, sim_small)")
    p.add_argument("config", help="a config name in configs/train/ or a YAML file")
    p.add_argument("overrides", nargs="*", help="group=option or a.b=value, e.g. model=tiny epochs=2 resume=true")
    p.set_defaults(func=cmd_train)
    p = sub.add_parser("register", help="register two scan files and print JSON")
    p.add_argument("source")
    p.add_argument("target")
    p.add_argument("overrides", nargs="*", help="e.g. registration=fpfh_ransac")
    p.set_defaults(func=cmd_register, config=DEFAULT_SLAM)
    p = sub.add_parser("relocalize", help="localize one scan file in a saved map (lcr slam ... save_map=true) "
                       "and print JSON; exit 1 when no candidate is verified")
    p.add_argument("map", help="a map directory, e.g. outputs/default/map")
    p.add_argument("scan", help="a scan file (.bin, .npy, .pcd, .ply)")
    p.add_argument("overrides", nargs="*", help="keys of the map's config, e.g. loop_closing.min_score=0.5")
    p.add_argument("--top-k", type=int, default=None, help="candidates registered (default: max(top_k, 3))")
    p.add_argument("--workers", type=int, default=1, help="candidates registered at a time (default 1)")
    p.add_argument("--exhaustive", action="store_true", help="register every candidate (default: stop after the "
                   "first verified one, in retrieval order)")
    p.set_defaults(func=cmd_relocalize)
    p = sub.add_parser("calibrate", help="choose rho_s and rho_r on sequences with ground truth; writes "
                       "calibration.json to output_dir")
    _add_config_args(p)
    p.add_argument("--presets", default="", help="comma-separated simulator presets (dataset=sim), pooled; "
                   "default: the config's dataset")
    p.add_argument("--spacing", type=float, default=2.0, help="metres of true path between keyframes")
    p.add_argument("--exclude-recent", type=int, default=None,
                   help="latest keyframes a query skips (default: loop_closing.exclude_recent)")
    p.add_argument("--revisit-distance", type=float, default=5.0, help="metres: a true revisit")
    p.add_argument("--top-k", type=int, default=1)
    p.add_argument("--max-pairs", type=int, default=200, help="registrations per sequence at most")
    p.add_argument("--precision", type=float, default=0.99, help="registration precision above rho_r")
    p.add_argument("--retrieval-precision", type=float, default=0.0,
                   help="0: rho_s at the best F1; >0: the loosest rho_s keeping this precision")
    p.add_argument("--stage", choices=("loop_closing", "relocalization"), default="loop_closing",
                   help="calibrate the components of this stage")
    p.add_argument("--max-degeneracy", type=float, default=None,
                   help="registrations with lambda_min below are never accepted (default: the stage's setting)")
    p.set_defaults(func=cmd_calibrate)
    p = sub.add_parser("eval", help="evaluate retrieval, registration or SLAM (writes metrics.json), or a "
                       "trained LCR-Net checkpoint on held-out data (eval checkpoint CHECKPOINT)")
    p.add_argument("kind", choices=("retrieval", "registration", "slam", "checkpoint"))
    p.add_argument("config", nargs="?", default=None,
                   help="a config name in configs/eval/ (default: KIND_sim) or a YAML file; "
                   "for checkpoint: the checkpoint file")
    p.add_argument("overrides", nargs="*", help="group=option or a.b=value, e.g. protocol=loop_overlap")
    p.add_argument("--recompute", metavar="DIR", help="recompute the metrics of a finished run from its files")
    p.add_argument("--pairs", type=int, default=None, metavar="N",
                   help="checkpoint: pairs per sequence and protocol (default 12)")
    p.add_argument("--out", default=None, metavar="FILE.json", help="checkpoint: write the report as JSON here")
    p.add_argument("--kitti", default=None, metavar="DIR",
                   help="checkpoint: a folder of KITTI loop pairs (pairs.txt, pairs_refined.txt, NNNNNN.npy); "
                   "without it those rows are skipped")
    p.add_argument("--threads", type=int, default=None, help="checkpoint: torch threads (default 1)")
    p.set_defaults(func=cmd_eval)
    p = sub.add_parser("sweep", help="run an experiment matrix (configs/experiment/) and tabulate it")
    p.add_argument("matrix", help="a matrix name in configs/experiment/ or a YAML file")
    p.add_argument("overrides", nargs="*", help="executor=local|ray, workers=N, output_dir=DIR, "
                   "or +base.KEY=VALUE applied to every cell")
    p.add_argument("--strict", action="store_true", help="exit 1 when a cell failed")
    p.set_defaults(func=cmd_sweep)
    try:
        from lcr_core.data.sim import cli as sim_cli
    except ImportError:
        sim_cli = None
    if sim_cli is not None:
        p = sub.add_parser("sim", help="generate a synthetic LiDAR sequence in KITTI layout")
        sim_cli.add_arguments(p)
        p.set_defaults(func=sim_cli.run)
    return parser


def _interrupted(exc: BaseException | None) -> bool:
    """Whether Ctrl-C is behind exc. A KeyboardInterrupt can also arrive wrapped: Numba returns arrays
    to Python through a Python call, and a signal handled there leaves a SystemError caused by it."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BaseException as exc:
        if _interrupted(exc):
            print("lcr: interrupted; outputs written so far are kept", file=sys.stderr)
            return 130
        if isinstance(exc, LCRError) and not args.debug:
            print(f"lcr: error: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())


