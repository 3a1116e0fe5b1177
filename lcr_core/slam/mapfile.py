"""Keyframe maps that outlive the run: `lcr slam ... save_map=true` writes one, `lcr relocalize` reads it.

A map is a directory of plain numbers and JSON, never a pickle, so loading one runs no code:
  map.json        format, version, the resolved SLAM config, the cloud voxel size, the frame
  keyframes.npz   ids, scan_index, timestamp, pose (K, 4, 4), degenerate, min_eigenvalue
  descriptors.npz ids (D,) and descriptors (D, ...) of the loop-closing retrieval
  clouds.npz      points (M, 3) float32 and offsets (K + 1,): keyframe i's cloud is
                  points[offsets[i]:offsets[i + 1]], voxelised at the registration's resolution
Poses are LiDAR-frame world poses, anchored as poses.txt is (at the first ground-truth pose when the
dataset has one). The directory is written under a temporary name and renamed into place.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lcr_core import se3
from lcr_core.errors import DataError
from lcr_core.geometry.voxel import voxel_downsample
from lcr_core.io import NpzError, current_umask, load_npz
from lcr_core.types import Scan

FORMAT, VERSION = "lcr-map", 1
# name -> (dtype kind, trailing shape); the first dimension is the keyframe count unless noted.
KEYFRAME_ARRAYS = {"ids": ("i", ()), "scan_index": ("i", ()), "timestamp": ("f", ()), "pose": ("f", (4, 4)),
                   "degenerate": ("b", ()), "min_eigenvalue": ("f", ())}


@dataclass
class SavedMap:
    ids: np.ndarray
    scan_index: np.ndarray
    timestamp: np.ndarray
    pose: np.ndarray
    degenerate: np.ndarray
    min_eigenvalue: np.ndarray
    descriptor_ids: np.ndarray
    descriptors: np.ndarray
    points: np.ndarray
    offsets: np.ndarray
    voxel: float
    config: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.ids)

    def cloud(self, i: int) -> np.ndarray:
        return self.points[self.offsets[i]:self.offsets[i + 1]]

    def position(self, keyframe_id: int) -> int:
        return int(np.searchsorted(self.ids, keyframe_id))


def registration_voxel(registration, default: float = 0.2) -> float:
    """The resolution a registration plugin works at: its voxel size (ICP, or the ICP inside Scan
    Context + ICP), or its network's level-0 voxel (LCR-Net); `default` for others."""
    for obj in (registration, getattr(registration, "icp", None)):
        size = getattr(obj, "voxel_size", None)
        if isinstance(size, int | float) and size > 0:
            return float(size)
    config = getattr(getattr(registration, "model", None), "config", None)
    size = getattr(config, "voxel_size", None)
    return float(size) if isinstance(size, int | float) and size > 0 else default


def collect(kmap, retrieval, voxel: float, anchor: np.ndarray, config: dict) -> SavedMap:
    """A SavedMap of a KeyframeMap after the run: its optimized poses times `anchor`, the descriptors
    `retrieval` gave (None: none), each keyframe's scan voxelised at `voxel`."""
    kfs = list(kmap.keyframes)
    described = kmap.descriptors_of(retrieval) if retrieval is not None else {}
    clouds = [voxel_downsample(np.asarray(kf.scan.points, np.float32), voxel)[0] for kf in kfs]
    offsets = np.concatenate([[0], np.cumsum([len(c) for c in clouds])]).astype(np.int64)
    desc_ids = np.array(sorted(described), dtype=np.int64)
    descs = (np.stack([np.asarray(described[i], np.float32) for i in desc_ids]) if len(desc_ids)
             else np.zeros((0,), np.float32))
    return SavedMap(
        ids=np.array([kf.id for kf in kfs], np.int64), scan_index=np.array([kf.scan_index for kf in kfs], np.int64),
        timestamp=np.array([kf.timestamp for kf in kfs], np.float64),
        pose=np.array([anchor @ kmap.pose(kf.id) for kf in kfs], np.float64).reshape(-1, 4, 4),
        degenerate=np.array([kf.degenerate for kf in kfs], bool),
        min_eigenvalue=np.array([kf.min_eigenvalue for kf in kfs], np.float64),
        descriptor_ids=desc_ids, descriptors=descs,
        points=np.concatenate(clouds).astype(np.float32) if clouds else np.zeros((0, 3), np.float32),
        offsets=offsets, voxel=float(voxel), config=config)


def _savez(path: Path, **arrays) -> None:
    with open(path, "wb") as fh:
        np.savez(fh, **{k: np.asarray(v) for k, v in arrays.items()})


def save_map(directory: str | Path, saved: SavedMap) -> Path:
    """Write `saved` to `directory` (replacing an older map there) through a temporary sibling."""
    directory = Path(directory)
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".tmp", dir=directory.parent))
    try:
        _savez(tmp / "keyframes.npz", **{name: getattr(saved, name) for name in KEYFRAME_ARRAYS})
        _savez(tmp / "descriptors.npz", ids=saved.descriptor_ids, descriptors=saved.descriptors)
        _savez(tmp / "clouds.npz", points=saved.points, offsets=saved.offsets)
        meta = {"format": FORMAT, "version": VERSION, "keyframes": len(saved), "voxel": saved.voxel,
                "frame": "lidar", "config": saved.config}
        (tmp / "map.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")
        os.chmod(tmp, 0o777 & ~current_umask())
        old = None
        if directory.exists():  # a directory cannot be renamed over a full one: move the old aside first
            old = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".old", dir=directory.parent))
            os.replace(directory, old / directory.name)
        os.replace(tmp, directory)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def _arrays(path: Path, names: dict[str, tuple[str, tuple]]) -> dict[str, np.ndarray]:
    """The named arrays of one npz, every one read and checked; any fault is a DataError naming it."""
    if not path.is_file():
        raise DataError(f"{path}: missing from the map")
    try:
        out = load_npz(path)
    except NpzError as exc:
        if exc.kind == "pickle":
            raise DataError(f"{path}: holds an object array (a pickle); a map holds plain numbers only, "
                            "and loading one runs no code") from None
        raise DataError(f"{path}: truncated or corrupt ({exc.detail})") from None
    for name, (kind, _) in names.items():
        if name not in out:
            raise DataError(f"{path}: no array {name!r}")
        arr = out[name]
        if arr.dtype.kind not in (kind if kind != "i" else "iu") and not (kind == "f" and arr.dtype.kind in "iu"):
            raise DataError(f"{path}: array {name!r} has dtype {arr.dtype}, expected numbers of kind {kind!r}")
    return out


def _expect(path: Path, name: str, arr: np.ndarray, shape: tuple) -> None:
    if arr.shape != shape:
        raise DataError(f"{path}: array {name!r} has shape {arr.shape}, expected {shape}")


def load_map(directory: str | Path) -> SavedMap:
    """Read and check a map written by save_map. Only np.load(allow_pickle=False) and json."""
    directory = Path(directory)
    meta_path = directory / "map.json"
    if not directory.is_dir():
        raise DataError(f"{directory}: no map directory (write one with lcr slam ... save_map=true)")
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise DataError(f"{meta_path}: missing from the map") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{meta_path}: truncated or corrupt ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise DataError(f"{meta_path}: not an {FORMAT} file")
    if meta.get("version") != VERSION:
        raise DataError(f"{meta_path}: map format version {meta.get('version')!r}; this lcr reads {VERSION}")
    kf_path, desc_path, cloud_path = (directory / n for n in ("keyframes.npz", "descriptors.npz", "clouds.npz"))
    k = meta.get("keyframes")
    if not isinstance(k, int) or k < 0:
        raise DataError(f"{meta_path}: 'keyframes' must be a count, got {k!r}")
    kfs = _arrays(kf_path, KEYFRAME_ARRAYS)
    for name, (_, tail) in KEYFRAME_ARRAYS.items():
        _expect(kf_path, name, kfs[name], (k, *tail))
    if k > 1 and not (np.diff(kfs["ids"]) > 0).all():
        raise DataError(f"{kf_path}: keyframe ids are not increasing")
    descs = _arrays(desc_path, {"ids": ("i", ()), "descriptors": ("f", ())})
    if len(descs["ids"]) and (len(descs["descriptors"]) != len(descs["ids"])
                              or not np.isin(descs["ids"], kfs["ids"]).all()):
        raise DataError(f"{desc_path}: descriptors do not match the keyframes' ids")
    clouds = _arrays(cloud_path, {"points": ("f", ()), "offsets": ("i", ())})
    offsets = clouds["offsets"]
    _expect(cloud_path, "offsets", offsets, (k + 1,))
    _expect(cloud_path, "points", clouds["points"], (int(offsets[-1]), 3))
    if offsets[0] != 0 or (np.diff(offsets) < 0).any():
        raise DataError(f"{cloud_path}: offsets are not increasing from 0")
    return SavedMap(ids=kfs["ids"].astype(np.int64), scan_index=kfs["scan_index"].astype(np.int64),
                    timestamp=kfs["timestamp"].astype(np.float64), pose=kfs["pose"].astype(np.float64),
                    degenerate=kfs["degenerate"].astype(bool), min_eigenvalue=kfs["min_eigenvalue"].astype(np.float64),
                    descriptor_ids=descs["ids"].astype(np.int64), descriptors=descs["descriptors"],
                    points=clouds["points"].astype(np.float32), offsets=offsets.astype(np.int64),
                    voxel=float(meta.get("voxel", 0.0)), config=meta.get("config") or {})


def localize(saved: SavedMap, scan: Scan, retrieval, registration, verify, *, top_k: int = 3,
             rho_s: float = float("inf"), initial_guess: str = "none", workers: int = 1,
             exhaustive: bool = False) -> dict:
    """Where `scan` is in the map: the `top_k` keyframes retrieval finds closer than `rho_s` are
    registered against (their clouds, global registration as in loop closing, or Scan Context's yaw
    with initial_guess=yaw) and `verify(result)` decides, as loop closing's verification does; the
    best verified score wins. Candidates are registered in retrieval order, `workers` at a time (the
    plugins' work releases the GIL), and the search stops after the first round that verifies one;
    `exhaustive` registers every candidate. Returns the JSON object `lcr relocalize` prints."""
    start = time.perf_counter()
    if len(saved.descriptor_ids) == 0:
        raise DataError("the map has no descriptors (it was made without loop closing); save one from a "
                        "config with a retrieval plugin")
    for key, desc in zip(saved.descriptor_ids, saved.descriptors, strict=True):
        retrieval.add(int(key), desc)
    hits = retrieval.query(retrieval.describe(scan), k=top_k)
    candidates, tried = [], []
    for hit in hits:
        i = saved.position(hit.key)
        row = {"keyframe": int(hit.key), "scan_index": int(saved.scan_index[i]), "distance": float(hit.distance)}
        candidates.append(row)
        if hit.distance < rho_s:
            tried.append((i, hit, row))
        else:
            row["reason"] = "distance"

    def attempt(item):
        i, hit, _ = item
        initial = se3.make(se3.rot_z(hit.yaw)) if initial_guess == "yaw" and hit.yaw is not None else None
        target = Scan(saved.cloud(i), timestamp=float(saved.timestamp[i]), index=int(saved.scan_index[i]))
        return registration.register(scan, target, initial)

    best, step = None, max(1, workers)
    with ThreadPoolExecutor(step, thread_name_prefix="lcr-relocalize") as pool:
        for first in range(0, len(tried), step):
            batch = tried[first:first + step]
            for (i, hit, row), result in zip(batch, pool.map(attempt, batch), strict=True):
                row.update(score=float(result.score), accepted=bool(verify(result)))
                if row["accepted"] and (best is None or result.score > best[1].score):
                    best = (i, result, hit)
            if best is not None and not exhaustive:
                for _, _, row in tried[first + step:]:
                    row["reason"] = "not tried: an earlier candidate was verified"
                break
    out = {"localized": best is not None, "pose": None, "keyframe": None, "scan_index": None, "score": None,
           "distance": None, "candidates": candidates}
    if best is not None:
        i, result, hit = best
        out.update(pose=(saved.pose[i] @ np.asarray(result.transform, np.float64)).tolist(),
                   keyframe=int(saved.ids[i]), scan_index=int(saved.scan_index[i]), score=float(result.score),
                   distance=float(hit.distance))
    out["seconds"] = round(time.perf_counter() - start, 4)
    return out


def relocalize(map_dir: str | Path, scan: Scan, overrides=(), top_k: int | None = None,
               workers: int = 1, exhaustive: bool = False) -> dict:
    """`lcr relocalize`: load the map, build its config's loop-closing retrieval and registration
    (`overrides` as on the command line, e.g. registration=icp) and localize `scan` in it."""
    from omegaconf import OmegaConf

    from lcr_core import config
    from lcr_core.registry import load_registry
    from lcr_core.slam.loop_closing import LoopCloser
    from lcr_core.slam.settings import LoopClosingSettings, TrackingSettings
    from lcr_core.slam.tracking import clean_points

    start = time.perf_counter()
    saved = load_map(map_dir)
    cfg = OmegaConf.create(saved.config)
    for override in overrides:
        config.apply_override(cfg, override)
    for key in ("retrieval", "registration"):
        if cfg.get(key) is None:
            raise DataError(f"{Path(map_dir) / 'map.json'}: its config has no {key}; give one, e.g. {key}=...")
    registry = load_registry()
    retrieval = registry.build("retrieval", cfg.retrieval, where="retrieval")
    registration = registry.build("registration", cfg.registration, where="registration")
    settings = config.check_section(cfg.get("loop_closing", {}) or {}, LoopClosingSettings, "loop_closing")
    tracking = config.check_section(cfg.get("tracking", {}) or {}, TrackingSettings, "tracking")
    cleaned = clean_points(scan, tracking.scan_filter)  # as tracking cleaned the map's scans
    if cleaned.scan is None:
        raise DataError(f"the scan cannot be localized: {cleaned.reason}")
    verify = LoopCloser(settings, retrieval, registration, kmap=None).verify
    loaded = time.perf_counter() - start
    out = localize(saved, cleaned.scan, retrieval, registration, verify, top_k=top_k or max(settings.top_k, 3),
                  rho_s=settings.rho_s, initial_guess=settings.initial_guess, workers=workers,
                   exhaustive=exhaustive)
    out["load_seconds"] = round(loaded, 4)
    return out
