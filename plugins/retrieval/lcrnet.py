"""LCR-Net place recognition: KPEncoder + NetVLAD global descriptor (retrieval mode), searched with FAISS.

Descriptors are unit vectors; distances are squared L2 as in the paper (in [0, 4]). The index is
exact (`flat`) by default; `ivf` and `hnsw` trade exactness for speed in maps of millions of keys, and
`auto` switches from exact to one of them at `switch_at` keys (key_index.py).
"""

from __future__ import annotations

import numpy as np

from lcr_core.errors import DataError
from lcr_core.types import RetrievalHit, Scan
from plugins import lcrnet_common as common
from plugins.retrieval.key_index import INDEXES, KeyIndex

__all__ = ["INDEXES", "KeyIndex", "LCRNetRetrieval"]  # KeyIndex lived here first


class LCRNetRetrieval:
    """Retrieval plugin `lcrnet`.

    checkpoint: a file written by `lcr train` (it carries its model config). index: flat (exact) |
    ivf (nlist lists, nprobe searched; trained after train_size keys, default 40 x nlist) | hnsw
    (hnsw_m links, ef_search) | auto (flat until switch_at keys, then switch_to: ivf or hnsw).
    max_range: metres, points farther away horizontally are dropped before encoding (match what the weights were trained on; null: keep all). cache_size: encoder outputs of the latest scans kept for the
    registration plugin to reuse (shared by every LCR-Net plugin of the same model).
    """

    def __init__(self, checkpoint: str = "weights/lcrnet_sim.pt", device: str = "cpu", threads: int = 1,
                 index: str = "flat", nlist: int = 1024, nprobe: int = 16, hnsw_m: int = 32, ef_search: int = 64,
                 train_size: int = 0, num_candidates: int = 0, max_range: float | None = None,
                 cache_size: int = 2, switch_at: int = 50000, switch_to: str = "ivf") -> None:
        common.set_threads(threads)
        self.max_range = common.check_max_range(max_range)
        self.checkpoint, self.device, self.threads = checkpoint, device, threads
        self.num_candidates, self.cache_size = num_candidates, cache_size
        self._model = common.load_model(checkpoint, device)
        self.dim = int(self._model.config.global_dim)
        self._index = KeyIndex(self.dim, index, nlist, nprobe, hnsw_m, ef_search, train_size=train_size,
                               threads=threads, switch_at=switch_at, switch_to=switch_to)
        self._keys: list[int] = []

    @property
    def model(self):
        if self._model is None:
            common.set_threads(self.threads)
            self._model = common.load_model(self.checkpoint, self.device)
        return self._model

    def features(self, scan: Scan):
        """The scan's (shared, cached) encoder output."""
        cache = common.feature_cache(self.model, self.cache_size, self.max_range)
        return cache.get(self.model, scan).features

    def describe(self, scan: Scan) -> np.ndarray:
        return common.descriptor_array(self.features(scan))

    def _check(self, descriptor: np.ndarray) -> np.ndarray:
        desc = np.asarray(descriptor, dtype=np.float32).reshape(-1)
        if desc.shape != (self.dim,) or not np.all(np.isfinite(desc)):
            raise DataError(f"lcrnet: descriptor must be {self.dim} finite values, got shape {np.shape(descriptor)}")
        return desc

    def add(self, key: int, descriptor: np.ndarray) -> None:
        self._index.add(self._check(descriptor)[None])
        self._keys.append(int(key))

    def __len__(self) -> int:
        return len(self._keys)

    @staticmethod
    def distance(a: np.ndarray, b: np.ndarray) -> float:
        """Squared L2 distance of two descriptors (what `query` reports)."""
        d = np.asarray(a, dtype=np.float64).reshape(-1) - np.asarray(b, dtype=np.float64).reshape(-1)
        return float(d @ d)

    def query(self, descriptor: np.ndarray, k: int = 1, exclude_recent: int = 0) -> list[RetrievalHit]:
        desc = self._check(descriptor)
        allowed = len(self._keys) - max(int(exclude_recent), 0)
        if allowed <= 0 or k <= 0:
            return []
        n = min(max(k, self.num_candidates), allowed)
        dist, ids = self._index.search(desc[None], n, allowed)
        hits = [RetrievalHit(key=self._keys[i], distance=float(d)) for d, i in zip(dist[0], ids[0]) if i >= 0]
        return sorted(hits, key=lambda h: h.distance)[:k]

    def state_dict(self) -> dict:
        """The database (for resume=true); the network comes from `checkpoint` again."""
        return {"keys": np.array(self._keys, np.int64), "index": self._index.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        keys = np.asarray(state["keys"], np.int64).reshape(-1)
        self._index.load_state_dict(state["index"])
        if len(self._index) != len(keys):
            raise ValueError(f"lcrnet: {len(self._index)} indexed descriptors for {len(keys)} keys")
        self._keys = [int(k) for k in keys]

    # A pickled copy keeps the index and keys and reloads the network.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_model"] = None
        return state
