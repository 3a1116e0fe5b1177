"""`lcr slam`: build the configured components, run the system over a dataset, write the outputs."""

from __future__ import annotations

import time
import warnings
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from lcr_core import config as config_mod
from lcr_core.errors import ConfigError, DataError
from lcr_core.registry import Registry, load_registry
from lcr_core.slam import checkpoint, outputs
from lcr_core.slam.settings import SECTIONS
from lcr_core.slam.store import set_mmap_threshold
from lcr_core.slam.system import SlamSystem

REQUIRED = ("dataset", "odometry", "backend", "output_dir")


def build_system(cfg: DictConfig, registry: Registry, scan_dir: Path | None = None) -> tuple[SlamSystem, object]:
    """`scan_dir`: where keyframe scans beyond `system.memory_budget` go (None: a temporary directory)."""
    for key in REQUIRED:
        if key not in cfg or cfg[key] is None:
            raise ConfigError(f"SLAM config needs {key!r}; top-level keys: {', '.join(map(str, cfg.keys()))}")
    sections = {name: config_mod.check_section(cfg.get(name, {}) or {}, schema, name)
                for name, schema in SECTIONS.items()}
    set_mmap_threshold(sections["system"].mmap_threshold)  # before the components allocate
    dataset = registry.build("dataset", cfg.dataset)
    odometry = registry.build("odometry", cfg.odometry)
    backend = registry.build("backend", cfg.backend)
    built: dict[str, object] = {}

    def component(kind: str, node, where: str):
        if node is None:
            return None
        key = OmegaConf.to_yaml(node) if OmegaConf.is_config(node) else repr(node)
        if (kind, key) not in built:  # one instance when relocalization and loop closing agree
            built[(kind, key)] = registry.build(kind, node, where=where)
        return built[(kind, key)]

    loop_retrieval = component("retrieval", cfg.get("retrieval"), "retrieval")
    loop_registration = component("registration", cfg.get("registration"), "registration")
    reloc = sections["relocalization"]
    reloc_retrieval = component("retrieval", cfg.relocalization.get("retrieval") if "relocalization" in cfg
                                and cfg.relocalization.get("retrieval") is not None else cfg.get("retrieval"),
                                "relocalization.retrieval")
    reloc_registration = component("registration", cfg.relocalization.get("registration")
                                   if "relocalization" in cfg and cfg.relocalization.get("registration") is not None
                                   else cfg.get("registration"), "relocalization.registration")
    system = SlamSystem(odometry, backend, loop_retrieval=loop_retrieval, loop_registration=loop_registration,
                        reloc_retrieval=reloc_retrieval, reloc_registration=reloc_registration,
                        tracking=sections["tracking"], relocalization=reloc,
                        loop_closing=sections["loop_closing"], system=sections["system"], scan_dir=scan_dir)
    return system, dataset


def _progress(enabled: bool, total: int):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(TextColumn("[bold]slam"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
                    TimeRemainingColumn(), disable=not enabled, transient=False)


# 2: keyframe map keeps the odometry chain's covariance; 3: keyframe scan store, KeyIndex in scan_context;
# 4: arrays and JSON (checkpoint.npz), no pickle
CHECKPOINT_VERSION = checkpoint.VERSION
CHECKPOINT = Path("state") / "checkpoint.npz"
LEGACY_CHECKPOINT = Path("state") / "checkpoint.pkl"


def _identity(cfg: DictConfig) -> str:
    """What must match for a checkpoint to be resumed: the config minus run-control keys."""
    plain = OmegaConf.to_container(cfg, resolve=True)
    plain.pop("resume", None)
    plain.pop("save_map", None)
    plain.get("system", {}).pop("progress", None)
    plain.get("system", {}).pop("memory_budget", None)  # where scans wait changes no result
    plain.get("system", {}).pop("mmap_threshold", None)  # nor how the allocator gives memory back
    return OmegaConf.to_yaml(OmegaConf.create(plain))


def save_checkpoint(path: Path, cfg: DictConfig, system: SlamSystem, next_index: int, elapsed: float) -> None:
    meta = {"config": _identity(cfg), "next_index": int(next_index), "elapsed": float(elapsed)}
    checkpoint.save(path, meta, system.state_dict())


def load_checkpoint(path: Path, cfg: DictConfig, system: SlamSystem) -> tuple[int, float]:
    """Load `path` into `system`, built from `cfg`; returns (next scan index, seconds elapsed)."""
    stateless = system.stateless()
    if stateless:
        raise ConfigError(f"{path}: cannot resume: {stateless[0]}; run without resume=true")
    loaded = checkpoint.read(path)
    document = loaded["document"]
    if document.get("version") != CHECKPOINT_VERSION:
        raise DataError(f"{path}: checkpoint of another format version; delete it to start over")
    if document.get("config") != _identity(cfg):
        raise ConfigError(f"{path}: checkpoint was written with another config; use another output_dir "
                          "or delete the checkpoint")
    try:
        system.load_state_dict(checkpoint.state_of(path, loaded))
        return int(document["next_index"]), float(document["elapsed"])
    except (KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
        raise DataError(f"{path}: corrupt checkpoint ({type(exc).__name__}: {exc}); delete it to start over") from None


# Scans read and prepared ahead of tracking, by mode. In sync mode a loop closure or relocalization
# runs in the tracking thread (up to ~0.8 s) and the preparation keeps going meanwhile instead of idling
# after one scan; in threaded mode those threads use the second core then, and running further ahead
# only leaves them more to finish at the end. Measured on aloam_lcrnet, 150 frames, two A/B rounds:
# sync 10.5 / 11.2 Hz at 1 ahead, 12.2 / 12.8 at 4; threaded 12.2 / 13.1 at 1, 11.1 / 12.5 at 4.
PREFETCH = {"sync": 4, "threaded": 1}


def _prefetched(system: SlamSystem, dataset, first: int, n: int, depth: int):
    """(i, scan, prepared) for i in [first, n): the next `depth` scans are read and prepared, in
    order, on a second thread while scan i is tracked (A-LOAM's feature extraction is a node of its
    own). numpy, scipy and Open3D release the GIL in their loops, so on two cores this hides most
    of the preparation."""
    def load(i: int):
        scan = dataset[i]
        return scan, system.prepare(scan)

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="lcr-prefetch") as pool:
        ahead = deque(pool.submit(load, j) for j in range(first, min(first + depth, n)))
        for i in range(first, n):
            scan, prepared = ahead.popleft().result()
            if i + depth < n:
                ahead.append(pool.submit(load, i + depth))
            try:
                yield i, scan, prepared
            except GeneratorExit:
                for future in ahead:
                    future.cancel()
                raise


def run(cfg: DictConfig, registry: Registry | None = None) -> dict:
    registry = registry or load_registry()
    config_mod.validate(cfg, registry)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    config_mod.save(cfg, out / "config.yaml")
    system, dataset = build_system(cfg, registry, scan_dir=out / "state" / "keyframes")
    path, first, elapsed = out / CHECKPOINT, 0, 0.0
    if cfg.get("resume", False):
        if not path.is_file():
            legacy = out / LEGACY_CHECKPOINT
            if legacy.is_file():
                raise DataError(f"{legacy}: a checkpoint of an older lcr (a pickle, which this one does not "
                                "load: loading it could run code); delete it and run without resume=true")
            raise DataError(f"{path}: no checkpoint to resume (resume=true); run without resume=true "
                            "to start afresh")
        first, elapsed = load_checkpoint(path, cfg, system)
        system.restore_scans(dataset)
    every, stateless = system.system_settings.checkpoint_every, system.stateless()
    if every > 0 and stateless:
        # Warned, not refused: the run's results lose nothing, and a refusal would stop every run of
        # such a plugin under the default checkpoint_every.
        warnings.warn(f"{stateless[0]}: this run writes no checkpoint for resume=true "
                      "(system.checkpoint_every=0 says so without this warning)", stacklevel=2)
        every = 0
    n = len(dataset)
    settings = system.system_settings
    if settings.max_frames > 0:
        n = min(n, settings.max_frames)
    start = time.perf_counter() - elapsed
    try:
        with _progress(settings.progress, n) as progress:
            task = progress.add_task("slam", total=n, completed=first, info="")
            for i, scan, prepared in _prefetched(system, dataset, first, n, PREFETCH[settings.mode]):
                system.track(scan, prepared)
                if every > 0 and (i + 1) % every == 0 and i + 1 < n:
                    save_checkpoint(path, cfg, system, i + 1, time.perf_counter() - start)
                if i % 10 == 0 or i == n - 1:
                    hz = (i + 1) / max(time.perf_counter() - start, 1e-9)
                    progress.update(task, completed=i + 1, info=(
                        f"{hz:5.1f} Hz  kf {len(system.kmap.keyframes)}  "
                        f"loops {sum(r.accepted for r in system.loops)}  "
                        f"reloc {sum(r.accepted for r in system.relocalizations)}"))
        system.finish()
    finally:
        system.close()
    seconds = time.perf_counter() - start
    summary = write_outputs(cfg, system, dataset, out, seconds)
    if cfg.get("save_map", False):
        save_map(cfg, system, dataset, out / "map")
    system.release_scans()
    return summary


def save_map(cfg: DictConfig, system: SlamSystem, dataset, directory: Path) -> Path:
    """The keyframe map of a finished run (mapfile.py): loop closing's descriptors, clouds at its
    registration's resolution, poses anchored as poses.txt is."""
    import numpy as np

    from lcr_core.slam import mapfile

    closer, reloc = system.loop_closer, system.relocalizer
    registration = closer.registration if closer else (reloc.registration if reloc else None)
    gt = dataset.ground_truth()
    anchor = np.asarray(gt[0], np.float64) if gt is not None and len(gt) else np.eye(4)
    saved = mapfile.collect(system.kmap, closer.retrieval if closer else None,
                            mapfile.registration_voxel(registration), anchor,
                            OmegaConf.to_container(cfg, resolve=True))
    return mapfile.save_map(directory, saved)


def write_outputs(cfg: DictConfig, system: SlamSystem, dataset, out: Path, seconds: float) -> dict:
    import numpy as np

    from lcr_core import trajectory as traj_eval

    est = system.trajectory()
    gt_all = dataset.ground_truth()
    gt = gt_all[: len(est)] if gt_all is not None else None
    if gt is not None:
        est = gt[0] @ est  # anchor at the first ground-truth pose, so files compare without alignment
    outputs.write_poses(out / "poses.txt", dataset.to_output_convention(est))
    outputs.write_loops(out / "loops.csv", system.loops)
    outputs.write_relocalizations(out / "relocalizations.csv", system.relocalizations)
    position = {rec.index: i for i, rec in enumerate(system.scans)}
    loops_plot, false_loops = [], 0
    for r in system.loops:
        if not r.accepted:
            continue
        ok = None
        if gt is not None:
            ok = traj_eval.loop_is_true(gt, position[r.query], position[r.match], r.transform,
                                        system.system_settings.false_loop_translation,
                                        system.system_settings.false_loop_rotation_deg)
            false_loops += not ok
        loops_plot.append((position[r.query], position[r.match], ok))
    summary = {
        "frames": len(est),
        "seconds": round(seconds, 3),
        "hz": round(len(est) / max(seconds, 1e-9), 3),
        "keyframes": len(system.kmap.keyframes),
        "degenerated_keyframes": int(sum(system.scans[position[kf.scan_index]].degenerate
                                         for kf in system.kmap.keyframes)),
        "loops_candidates": len(system.loops),
        "loops_accepted": int(sum(r.accepted for r in system.loops)),
        "loops_inconsistent": int(sum(r.reason == "inconsistent" for r in system.loops)),
        "relocalizations": int(sum(r.accepted for r in system.relocalizations)),
        "relocalization_attempts": len(system.relocalizations),
        "skipped_scans": system.stats.skipped_scans,
        "cleaned_scans": system.stats.cleaned_scans,
        "stage_seconds": {k: round(v, 3) for k, v in system.stats.seconds.items()},
        "keyframe_scans": system.kmap.store.stats(),
    }
    errors = None
    if gt is not None:
        result = traj_eval.ape(gt, est, align=True)
        errors = result.pop("errors")
        summary.update(ape_rmse=round(result["rmse"], 4), ape_max=round(result["max"], 4),
                       ape_rmse_unaligned=round(traj_eval.ape(gt, est, align=False)["rmse"], 4),
                       loops_false=false_loops)
        # the front-end's own chain, before any loop or relocalization: what loop closing improves on
        odometry = np.stack([r.odom_pose for r in system.scans])
        summary["odometry_ape_rmse"] = round(traj_eval.ape(gt, gt[0] @ odometry, align=True)["rmse"], 4)
    degenerate = [position[kf.scan_index] for kf in system.kmap.keyframes
                  if system.scans[position[kf.scan_index]].degenerate]
    outputs.plot_trajectory(out / "trajectory.png", est, gt, errors, loops_plot, degenerate,
                            title=f"{Path(str(cfg.output_dir)).name}: APE "
                                  + (f"{summary['ape_rmse']:.2f} m" if "ape_rmse" in summary else "n/a"))
    outputs.write_summary(out / "summary.json", summary)
    return summary


def summary_line(summary: dict) -> str:
    parts = [f"{k}={summary[k]}" for k in ("frames", "hz", "keyframes", "loops_accepted", "relocalizations",
                                           "skipped_scans", "ape_rmse") if k in summary]
    return " ".join(parts)
