"""Training data for LCR-Net: sequences (simulated or KITTI layout) subsampled and cached once,
registration pairs and retrieval positives / negatives mined from their ground truth.

A source entry of the config is one of
  {preset: sim-town-00, seed: 100, stride: 5}         a built-in simulated sequence
  {preset: sim-town-00, seed: 100, sensor: hdl32}      the same world and route seen by another LiDAR
  {kitti: /data/kitti, sequence: "00", stride: 2}      a folder in KITTI odometry layout
  {preset: rand-train-0..63, stride: 6}                 one entry per preset rand-train-0 ... rand-train-63
Only every `stride`-th frame is kept (for the simulator only those frames are rendered), cropped
to `max_range` and voxelised at `store_voxel`, under `cache_dir`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io as _io
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from lcr_core import se3
from lcr_core.data import groundtruth
from lcr_core.errors import ConfigError, DataError
from lcr_core.io import atomic_write_bytes, atomic_write_json
from lcr_core.nn import ops

CACHE_VERSION = 1


@dataclass
class DataSettings:
    train: list = field(default_factory=list)
    val: list = field(default_factory=list)
    # Evaluated with every validation and written beside it (`report_*` columns), never used to
    # choose best.pt: the place for held-out sequences.
    report: list = field(default_factory=list)
    cache_dir: str = "cache/train"
    stride: int = 5  # default per source
    max_range: float | None = None
    store_voxel: float = 0.1
    azimuths: int | None = None  # simulator columns per turn (None: the sensor's own)
    # registration pairs (the paper's mix)
    continuous: list[float] = field(default_factory=lambda: [1.0, 15.0])
    max_time_gap: float = 20.0
    loop_distance: float = 10.0
    min_time_gap: float = 50.0
    loop_fraction: float | None = 0.5  # share of loop pairs per epoch; None: as mined
    val_pairs: int = 16
    report_pairs: int = 16
    # retrieval
    overlap_radius: float = 30.0
    positive_overlap: float = 0.3
    negative_distance: float = 50.0
    val_scans: int | None = None  # retrieval validation: at most this many evenly spaced scans per sequence (None: all)
    num_workers: int = 0


@dataclass
class SequenceData:
    """Kept frames of one sequence: LiDAR-frame poses (N, 4, 4) relative to the first kept frame."""

    name: str
    root: Path
    poses: np.ndarray
    times: np.ndarray
    source_index: np.ndarray  # frame numbers in the original sequence

    def __len__(self) -> int:
        return len(self.poses)

    def points(self, i: int) -> np.ndarray:
        return np.load(self.root / "frames" / f"{int(i):06d}.npy")

    def relative(self, i: int, j: int) -> np.ndarray:
        """Transform taking frame i's points into frame j's frame."""
        return se3.invert(self.poses[j]) @ self.poses[i]


_PRESET_RANGE = re.compile(r"^(?P<stem>.*-)(?P<first>\d+)\.\.(?P<last>\d+)$")


def expand_sources(entries, where: str = "data") -> list[dict]:
    """The source entries with every preset range `<name>-<first>..<last>` (both ends included)
    replaced by one entry per number, in order, each with the range entry's other keys."""
    out = []
    for k, raw in enumerate(entries or []):
        entry = _plain(raw)
        match = _PRESET_RANGE.match(str(entry.get("preset", "")))
        if match is None:
            out.append(entry)
            continue
        first, last = int(match["first"]), int(match["last"])
        if first > last:
            raise ConfigError(f"{where}[{k}] {entry}: the preset range {entry['preset']!r} runs backwards "
                              f"({first} > {last})")
        out.extend({**entry, "preset": f"{match['stem']}{n}"} for n in range(first, last + 1))
    return out


def _plain(raw) -> dict:
    """A source entry as a plain dict (a config node resolved)."""
    from omegaconf import DictConfig, OmegaConf

    return OmegaConf.to_container(raw, resolve=True) if isinstance(raw, DictConfig) else dict(raw)


def _entry(raw) -> dict:
    entry = _plain(raw)
    if ("preset" in entry) == ("kitti" in entry):
        raise ConfigError(f"data source {entry}: give either 'preset' (a simulated sequence) or 'kitti' (a folder)")
    allowed = {"preset", "seed", "stride", "kitti", "sequence", "azimuths", "sensor"}
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise ConfigError(f"data source {entry}: unknown key(s) {', '.join(unknown)}; keys: {', '.join(sorted(allowed))}")
    if "sensor" in entry:
        from lcr_core.data.sim.sensors import sensor

        if "preset" not in entry:
            raise ConfigError(f"data source {entry}: 'sensor' needs a simulated sequence ('preset')")
        try:
            sensor(str(entry["sensor"]))
        except ConfigError as exc:
            raise ConfigError(f"data source {entry}: {exc}") from None
    return entry


def source_name(entry: dict) -> str:
    if "preset" in entry:
        sensor = f"-{entry['sensor']}" if "sensor" in entry else ""
        return f"{entry['preset']}-seed{entry.get('seed', 'default')}{sensor}"
    return f"kitti-{Path(str(entry['kitti'])).name}-{entry.get('sequence', '00')}"


def _voxel(points: np.ndarray, voxel: float) -> np.ndarray:
    if voxel <= 0:
        return points.astype(np.float32)
    pts, _ = ops.grid_subsample(torch.from_numpy(np.ascontiguousarray(points, np.float32)),
                                torch.tensor([len(points)]), voxel)
    return pts.numpy()


def _reduce(points: np.ndarray, max_range: float | None, voxel: float) -> np.ndarray:
    points = np.asarray(points, np.float32)[:, :3]
    if max_range:
        points = points[np.linalg.norm(points[:, :2], axis=1) < max_range]
    return _voxel(points, voxel)


def _save_npy(path: Path, array: np.ndarray) -> None:
    buf = _io.BytesIO()
    np.save(buf, array)
    atomic_write_bytes(path, buf.getvalue())


def cache_root(entry: dict, stride: int, settings: DataSettings) -> tuple[Path, dict]:
    """The cache folder of one source, named by everything that shapes its frames, and those params.
    A randomized sequence adds its spec's digest: its name alone does not pin what the generator
    draws for it."""
    params = {"entry": entry, "stride": stride, "max_range": settings.max_range, "voxel": settings.store_voxel,
              "azimuths": entry.get("azimuths", settings.azimuths), "version": CACHE_VERSION}
    if "preset" in entry:
        from lcr_core.data.sim.randomized import is_randomized
        from lcr_core.data.sim.sequences import SIM_VERSION, get_spec

        params["sim_version"] = SIM_VERSION
        if is_randomized(str(entry["preset"])):
            spec = get_spec(str(entry["preset"]))
            params["spec"] = spec.digest(spec.seed, None)
    digest = hashlib.sha1(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return Path(settings.cache_dir) / f"{source_name(entry)}-s{stride}-{digest}", params


def prepare(raw_entry, settings: DataSettings, progress: Callable[[str], None] | None = None) -> SequenceData:
    """Render / read the kept frames of one source into the cache (once) and return it."""
    entry = _entry(raw_entry)
    stride = int(entry.get("stride", settings.stride))
    if stride < 1:
        raise ConfigError(f"data source {entry}: stride must be >= 1")
    root, params = cache_root(entry, stride, settings)
    name = source_name(entry)
    meta = root / "meta.npz"
    if meta.is_file():
        with np.load(meta) as m:
            return SequenceData(name, root, m["poses"], m["times"], m["source_index"])
    if "preset" in entry:
        poses, times, index, get = _sim_source(entry, stride, params["azimuths"])
    else:
        poses, times, index, get = _kitti_source(entry, stride)
    frames = root / "frames"
    frames.mkdir(parents=True, exist_ok=True)
    for k, src in enumerate(index):
        path = frames / f"{k:06d}.npy"
        if not path.is_file():  # a cache interrupted half-way resumes here
            _save_npy(path, _reduce(get(int(src)), settings.max_range, settings.store_voxel))
        if progress and (k % 50 == 49 or k == len(index) - 1):
            progress(f"data: {name}: {k + 1}/{len(index)} frames")
    rel = se3.invert(poses[index[0]])[None] @ poses[index]
    buf = _io.BytesIO()
    np.savez(buf, poses=rel, times=times[index], source_index=index)
    atomic_write_bytes(meta, buf.getvalue())  # written last: it marks the cache complete
    atomic_write_json(root / "source.json", {"name": name, **params})
    return SequenceData(name, root, rel, times[index], index)


def _sim_source(entry: dict, stride: int, azimuths: int | None):
    from lcr_core.data.sim.sequences import Simulation, get_spec

    spec = get_spec(str(entry["preset"]))
    if "sensor" in entry:
        spec = dataclasses.replace(spec, sensor=str(entry["sensor"]))
    sim = Simulation(spec, entry.get("seed"), azimuths, threads=1)
    index = np.arange(0, len(sim), stride)
    return sim.lidar_poses(), np.asarray(sim.times, float), index, lambda i: sim.render(i)[0]


def _kitti_source(entry: dict, stride: int):
    from lcr_core.data.kitti import KittiDataset

    ds = KittiDataset(str(entry["kitti"]), str(entry.get("sequence", "00")))
    poses = ds.ground_truth()
    if poses is None:
        raise DataError(f"data source {entry}: no ground-truth poses for training")
    index = np.arange(0, len(ds), stride)
    return poses, ds.timestamps, index, lambda i: ds[i].points


def prepare_all(entries, settings: DataSettings, progress=None) -> list[SequenceData]:
    return [prepare(e, settings, progress) for e in entries or []]


# ---- registration pairs ---------------------------------------------------------------------
@dataclass
class PairSet:
    """(sequence, source frame a, target frame b, is_loop) rows; T_ab = seq.relative(a, b)."""

    rows: np.ndarray  # (M, 3) int: sequence index, a, b
    is_loop: np.ndarray  # (M,) bool

    def __len__(self) -> int:
        return len(self.rows)


def registration_pairs(sequences: list[SequenceData], settings: DataSettings) -> PairSet:
    rows, loops = [], []
    for s, seq in enumerate(sequences):
        pairs, is_loop = groundtruth.training_pairs(
            seq.poses, seq.times, tuple(settings.continuous), settings.loop_distance, settings.min_time_gap,
            settings.max_time_gap, cache_dir=seq.root)
        if len(pairs):
            rows.append(np.c_[np.full(len(pairs), s), pairs])
            loops.append(is_loop)
    if not rows:
        return PairSet(np.zeros((0, 3), np.int64), np.zeros(0, bool))
    return PairSet(np.vstack(rows).astype(np.int64), np.concatenate(loops))


def epoch_order(pairs: PairSet, epoch: int, seed: int, count: int | None, loop_fraction: float | None) -> np.ndarray:
    """Row indices of one epoch: shuffled, with `loop_fraction` of loop pairs when both kinds exist
    (drawn with replacement from the smaller kind when it runs short)."""
    rng = np.random.default_rng([seed, 11, epoch + 1])
    n = len(pairs) if count is None else int(count)
    loop_idx, cont_idx = np.flatnonzero(pairs.is_loop), np.flatnonzero(~pairs.is_loop)
    if loop_fraction is None or not len(loop_idx) or not len(cont_idx):
        order = rng.permutation(len(pairs))
        return np.resize(order, n) if n > len(order) else order[:n]
    n_loop = int(round(n * loop_fraction))
    pick = lambda idx, k: rng.choice(idx, k, replace=k > len(idx))  # noqa: E731
    order = np.r_[pick(loop_idx, n_loop), pick(cont_idx, n - n_loop)]
    return order[rng.permutation(len(order))]


def fixed_subset(pairs: PairSet, count: int, seed: int) -> np.ndarray:
    """A fixed validation subset, half loop pairs where there are any."""
    return epoch_order(pairs, -1, seed, min(count, len(pairs)), 0.5)


# ---- retrieval --------------------------------------------------------------------------------
@dataclass
class PlaceIndex:
    """Retrieval ground truth over several sequences: global scan ids (seq, frame), positives per id
    (overlap > threshold within one sequence) and a negative pool rule (another sequence, or the same
    one farther than `negative_distance`)."""

    scans: np.ndarray  # (S, 2) sequence index, frame
    positives: list[np.ndarray]  # per scan: global ids
    sequences: list[SequenceData]
    negative_distance: float
    overlap_pairs: list[np.ndarray] = field(default_factory=list)  # per sequence: (M, 2) frames, overlap > thr

    def anchors(self) -> np.ndarray:
        return np.array([i for i, p in enumerate(self.positives) if len(p)], np.int64)

    def sample_negatives(self, anchor: int, count: int, rng: np.random.Generator,
                         pool: np.ndarray | None = None) -> np.ndarray:
        pool = np.arange(len(self.scans)) if pool is None else pool
        s, f = self.scans[anchor]
        same = self.scans[pool, 0] == s
        pos = self.sequences[s].poses[:, :3, 3]
        far = np.ones(len(pool), bool)
        far[same] = np.linalg.norm(pos[self.scans[pool[same], 1]] - pos[f], axis=1) > self.negative_distance
        cands = pool[far]
        if not len(cands):
            raise DataError("retrieval training: no negative farther than data.negative_distance "
                            f"({self.negative_distance} m) from a scan of {self.sequences[s].name}")
        return rng.choice(cands, count, replace=count > len(cands))


def place_index(sequences: list[SequenceData], settings: DataSettings) -> PlaceIndex:
    scans, offsets = [], []
    for s, seq in enumerate(sequences):
        offsets.append(sum(len(x) for x in scans))
        scans.append(np.c_[np.full(len(seq), s), np.arange(len(seq))])
    all_scans = np.vstack(scans).astype(np.int64) if scans else np.zeros((0, 2), np.int64)
    positives: list[list[int]] = [[] for _ in range(len(all_scans))]
    per_seq = []
    for s, seq in enumerate(sequences):
        table = groundtruth.sequence_overlaps(seq.points, seq.poses, radius=settings.overlap_radius,
                                              cache_dir=seq.root, key=seq.name)
        pairs = groundtruth.retrieval_positives(table, settings.positive_overlap)
        per_seq.append(pairs)
        for i, j in pairs:
            positives[offsets[s] + int(i)].append(offsets[s] + int(j))
            positives[offsets[s] + int(j)].append(offsets[s] + int(i))
    return PlaceIndex(all_scans, [np.array(p, np.int64) for p in positives], sequences,
                      settings.negative_distance, per_seq)


__all__ = ["DataSettings", "SequenceData", "prepare", "prepare_all", "PairSet", "registration_pairs",
           "epoch_order", "fixed_subset", "PlaceIndex", "place_index", "source_name"]
