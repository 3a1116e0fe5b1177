"""Scan Context place recognition (Kim & Kim, IROS 2018).

A scan becomes a rings x sectors image of the highest point per polar bin (heights shifted by the
sensor height so that they are positive; empty bins are 0). The ring key (row-wise mean) is
rotation invariant and is searched with FAISS; the few nearest ring keys are then compared with the
column-shift distance, which also estimates the relative yaw.

Yaw convention (used by `RetrievalHit.yaw` and `column_shift_distance`): the returned yaw is the
rotation about z that takes the *query* scan's points into the *match* scan's frame, i.e. the yaw
of T_match_query = inv(T_match) @ T_query. A query taken at the match's place but turned by +30°
gets yaw ≈ +30° (quantised to one sector, 360° / num_sectors).
"""

from __future__ import annotations

import numpy as np

from lcr_core.errors import ConfigError, DataError
from lcr_core.types import RetrievalHit, Scan
from plugins.retrieval.key_index import KeyIndex


def scan_context(points: np.ndarray, num_rings: int = 20, num_sectors: int = 60, max_range: float = 80.0,
                 sensor_height: float = 2.0) -> np.ndarray:
    """The (num_rings, num_sectors) float32 descriptor of an (N, 3) cloud in its sensor frame."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise DataError(f"scan_context: points must have shape (N, 3), got {pts.shape}")
    x, y = pts[:, 0], pts[:, 1]
    z = np.maximum(pts[:, 2] + sensor_height, 0.0)
    r = np.hypot(x, y)
    keep = (r < max_range) & (r > 0.0) & np.isfinite(z)
    ring = np.minimum((r[keep] / max_range * num_rings).astype(np.int64), num_rings - 1)
    # Sector 0 starts at azimuth -pi; the sector index grows counter-clockwise like the azimuth.
    azimuth = np.arctan2(y[keep], x[keep]) + np.pi
    sector = np.minimum((azimuth / (2 * np.pi) * num_sectors).astype(np.int64), num_sectors - 1)
    desc = np.zeros(num_rings * num_sectors)
    np.maximum.at(desc, ring * num_sectors + sector, z[keep])
    return desc.reshape(num_rings, num_sectors).astype(np.float32)


def ring_key(descriptor: np.ndarray) -> np.ndarray:
    return np.asarray(descriptor, dtype=np.float32).mean(axis=1)


def sector_key(descriptor: np.ndarray) -> np.ndarray:
    return np.asarray(descriptor, dtype=np.float32).mean(axis=0)


def _unit_columns(desc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Columns scaled to unit length (empty columns stay zero) and the mask of non-empty columns."""
    norms = np.linalg.norm(desc, axis=-2, keepdims=True)
    valid = norms > 0
    return np.where(valid, desc / np.where(valid, norms, 1.0), 0.0), valid[..., 0, :]


def _shift_similarity(q_unit: np.ndarray, q_valid: np.ndarray, c_unit: np.ndarray, c_valid: np.ndarray,
                      shifts: np.ndarray) -> np.ndarray:
    """Mean column cosine similarity of query vs. candidates rolled right by each shift.

    q_unit (R, S); c_unit (K, R, S); shifts (K, H) -> (K, H). Rolling a candidate right by s puts its
    column (j - s) under the query's column j.
    """
    S = q_unit.shape[-1]
    cos = np.einsum("rj,krm->kjm", q_unit, c_unit)  # (K, S, S): query column j vs. candidate column m
    cols = np.arange(S)
    src = (cols[None, None, :] - shifts[:, :, None]) % S  # (K, H, S)
    k = np.arange(len(c_unit))[:, None, None]
    sim = cos[k, cols[None, None, :], src].sum(-1)
    count = (q_valid[None, None, :] & c_valid[k, src]).sum(-1)
    return np.where(count > 0, sim / np.maximum(count, 1), 0.0)


def _shift_candidates(q_sector: np.ndarray, c_sector: np.ndarray, search_ratio: float) -> np.ndarray:
    """Shifts to try per candidate: all of them, or a window around the sector-key alignment."""
    K, S = c_sector.shape
    if search_ratio >= 1.0:
        return np.broadcast_to(np.arange(S), (K, S))
    radius = max(int(round(0.5 * search_ratio * S)), 0)
    shifts = np.arange(S)
    rolled = c_sector[:, (np.arange(S)[None, :] - shifts[:, None]) % S]  # (K, S shifts, S)
    best = np.argmin(((rolled - q_sector[None, None, :]) ** 2).sum(-1), axis=1)  # (K,)
    window = np.arange(-radius, radius + 1)
    return (best[:, None] + window[None, :]) % S


def _shift_to_yaw(shift: np.ndarray, num_sectors: int) -> np.ndarray:
    # Query column j matches candidate column j - s: query azimuth a is match azimuth a - s * step,
    # so the rotation taking query points into the match frame is -s * step.
    angle = -np.asarray(shift, dtype=float) * (2 * np.pi / num_sectors)
    return np.arctan2(np.sin(angle), np.cos(angle))


def column_shift_distance(query: np.ndarray, candidate: np.ndarray, search_ratio: float = 1.0
                          ) -> tuple[float, float]:
    """Scan Context distance in [0, 1] (1 - mean column cosine at the best shift) and the yaw
    (radians) taking the query's points into the candidate's frame."""
    q, c = np.asarray(query, dtype=np.float64), np.asarray(candidate, dtype=np.float64)
    if q.shape != c.shape or q.ndim != 2:
        raise DataError(f"column_shift_distance: descriptors must share one 2-D shape, got {q.shape} and {c.shape}")
    d, yaw = _batch_distance(q, c[None], search_ratio)
    return float(d[0]), float(yaw[0])


def _batch_distance(q: np.ndarray, cands: np.ndarray, search_ratio: float) -> tuple[np.ndarray, np.ndarray]:
    q_unit, q_valid = _unit_columns(q)
    c_unit, c_valid = _unit_columns(cands)
    shifts = _shift_candidates(sector_key(q), cands.mean(axis=1), search_ratio)
    sim = _shift_similarity(q_unit, q_valid, c_unit, c_valid, shifts)
    best = np.argmax(sim, axis=1)
    k = np.arange(len(cands))
    dist = np.clip(1.0 - sim[k, best], 0.0, 1.0)
    return dist, _shift_to_yaw(shifts[k, best], q.shape[1])


class ScanContext:
    """Retrieval plugin `scan_context`. Descriptors are (num_rings, num_sectors) float32 arrays.

    search_ratio: 1.0 tries every column shift; below 1 the shifts are a window of
    search_ratio * num_sectors columns around the sector-key pre-alignment (the original code's 0.1).
    index: the ring-key index, flat (exact) | auto (flat until switch_at keys, then switch_to: ivf
    with nlist lists, nprobe searched, or hnsw); only the num_candidates it returns are compared.
    """

    def __init__(self, num_rings: int = 20, num_sectors: int = 60, max_range: float = 80.0,
                 sensor_height: float = 2.0, num_candidates: int = 10, search_ratio: float = 1.0,
                 index: str = "flat", switch_at: int = 50000, switch_to: str = "ivf", nlist: int = 1024,
                 nprobe: int = 16, hnsw_m: int = 32, ef_search: int = 64) -> None:
        if num_rings < 1 or num_sectors < 1:
            raise ConfigError(f"scan_context: num_rings and num_sectors must be >= 1, got {num_rings}, {num_sectors}")
        if max_range <= 0:
            raise ConfigError(f"scan_context.max_range must be > 0, got {max_range}")
        if num_candidates < 1:
            raise ConfigError(f"scan_context.num_candidates must be >= 1, got {num_candidates}")
        if not 0.0 < search_ratio <= 1.0:
            raise ConfigError(f"scan_context.search_ratio must be in (0, 1], got {search_ratio}")
        self.num_rings, self.num_sectors = num_rings, num_sectors
        self.max_range, self.sensor_height = max_range, sensor_height
        self.num_candidates, self.search_ratio = num_candidates, search_ratio
        if index not in ("flat", "auto"):
            raise ConfigError(f"scan_context.index={index!r}; choices: flat, auto")
        self._index = KeyIndex(num_rings, index, nlist, nprobe, hnsw_m, ef_search, threads=0,
                               switch_at=switch_at, switch_to=switch_to, name="scan_context")
        self._keys: list[int] = []
        self._descriptors: list[np.ndarray] = []

    def describe(self, scan: Scan) -> np.ndarray:
        return scan_context(scan.points, self.num_rings, self.num_sectors, self.max_range, self.sensor_height)

    def _check(self, descriptor: np.ndarray) -> np.ndarray:
        desc = np.asarray(descriptor, dtype=np.float32)
        if desc.shape != (self.num_rings, self.num_sectors):
            raise DataError(f"scan_context: descriptor has shape {desc.shape}, expected "
                            f"({self.num_rings}, {self.num_sectors})")
        return desc

    def add(self, key: int, descriptor: np.ndarray) -> None:
        desc = self._check(descriptor)
        self._index.add(ring_key(desc)[None])
        self._keys.append(int(key))
        self._descriptors.append(desc)

    def __len__(self) -> int:
        return len(self._keys)

    def state_dict(self) -> dict:
        descs = np.array(self._descriptors, np.float32).reshape(-1, self.num_rings, self.num_sectors)
        return {"keys": np.array(self._keys, np.int64), "descriptors": descs, "index": self._index.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        keys, descs = np.asarray(state["keys"], np.int64), np.asarray(state["descriptors"], np.float32)
        if descs.shape != (len(keys), self.num_rings, self.num_sectors):
            raise ValueError(f"scan_context: {descs.shape} descriptors for {len(keys)} keys")
        self._index.load_state_dict(state["index"])
        if len(self._index) != len(keys):
            raise ValueError(f"scan_context: {len(self._index)} ring keys for {len(keys)} keys")
        self._keys, self._descriptors = [int(k) for k in keys], list(descs)

    def distance(self, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
        """Column-shift distance and yaw taking `a`'s points into `b`'s frame."""
        return column_shift_distance(self._check(a), self._check(b), self.search_ratio)

    def query(self, descriptor: np.ndarray, k: int = 1, exclude_recent: int = 0) -> list[RetrievalHit]:
        desc = self._check(descriptor)
        allowed = len(self._keys) - max(int(exclude_recent), 0)
        if allowed <= 0 or k <= 0:
            return []
        n = min(max(self.num_candidates, k), allowed)
        # Entries are stored in insertion order, so "all but the most recent" is an id range.
        _, ids = self._index.search(ring_key(desc)[None], n, allowed)
        ids = ids[0][ids[0] >= 0]
        if len(ids) == 0:
            return []
        cands = np.stack([self._descriptors[i] for i in ids]).astype(np.float64)
        dist, yaw = _batch_distance(desc.astype(np.float64), cands, self.search_ratio)
        order = np.argsort(dist, kind="stable")[:k]
        return [RetrievalHit(key=self._keys[ids[i]], distance=float(dist[i]), yaw=float(yaw[i])) for i in order]
