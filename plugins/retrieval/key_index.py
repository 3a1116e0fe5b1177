"""The FAISS index behind the retrieval plugins' descriptor search, exact or approximate.

`auto` searches exactly (flat) while the map is small and moves the keys into an approximate index
(`switch_to`: ivf or hnsw) once `switch_at` keys have arrived: a flat query costs about 1 ms per
20,000 256-d keys on this CPU, so past 50,000 keyframes (50 km at a keyframe per metre) it would
eat the loop-closing thread's budget. IVF is the default target: in benchmarks/bench_index.py it
keeps recall@1 at 1.0 on 1M clustered keys (nprobe 16 of 1024 lists) where HNSW (m 32, ef 64)
reaches 0.92 and takes minutes to build.
"""

from __future__ import annotations

import faiss
import numpy as np

from lcr_core.errors import ConfigError

INDEXES = ("flat", "ivf", "hnsw", "auto")


class KeyIndex:
    """A FAISS index over descriptors with ids in insertion order, so "all but the most recent"
    is an id range (IDSelectorRange). IVF is trained once `train_size` vectors have arrived; until
    then the vectors live in an exact index that is moved into the trained one. `auto` does the same
    at `switch_at` keys, into `switch_to` (for IVF, with at most switch_at / 40 lists). `name` is
    the plugin's, for errors."""

    def __init__(self, dim: int, index: str = "flat", nlist: int = 1024, nprobe: int = 16, hnsw_m: int = 32,
                 ef_search: int = 64, ef_construction: int = 40, train_size: int = 0, threads: int = 1,
                 switch_at: int = 50000, switch_to: str = "ivf", name: str = "lcrnet") -> None:
        if index not in INDEXES:
            raise ConfigError(f"{name}.index={index!r}; choices: {', '.join(INDEXES)}")
        if nlist < 1 or nprobe < 1 or hnsw_m < 2 or ef_search < 1:
            raise ConfigError(f"{name}: nlist ({nlist}), nprobe ({nprobe}), ef_search ({ef_search}) must be >= 1 "
                              f"and hnsw_m ({hnsw_m}) >= 2")
        if index == "auto" and switch_to not in ("ivf", "hnsw"):
            raise ConfigError(f"{name}.switch_to={switch_to!r}; choices: ivf, hnsw")
        if index == "auto" and switch_at < 2:
            raise ConfigError(f"{name}.switch_at={switch_at}: must be >= 2 keys")
        self.dim, self.kind, self.nlist, self.nprobe = dim, index, nlist, nprobe
        self.hnsw_m, self.ef_search, self.ef_construction, self.threads = hnsw_m, ef_search, ef_construction, threads
        self.target = switch_to if index == "auto" else index  # the index the keys end up in
        if index == "auto":
            self.train_size = switch_at
            self.nlist = min(nlist, max(1, switch_at // 40))  # FAISS wants >= 39 training keys per list
        else:
            self.train_size = train_size if train_size > 0 else 40 * nlist
        if index == "hnsw":
            self.index = self._hnsw()
        else:
            self.index = faiss.IndexFlatL2(dim)
        self.trained = index in ("flat", "hnsw")  # False: still exact, the switch is ahead

    def _hnsw(self):
        index = faiss.IndexHNSWFlat(self.dim, self.hnsw_m)
        index.hnsw.efConstruction = self.ef_construction
        return index

    def __len__(self) -> int:
        return self.index.ntotal

    def add(self, vectors: np.ndarray) -> None:
        x = np.ascontiguousarray(vectors, dtype=np.float32).reshape(-1, self.dim)
        self._with_threads(self.index.add, x)
        if not self.trained and self.index.ntotal >= self.train_size:
            self._switch()

    def _switch(self) -> None:
        data = self.index.reconstruct_n(0, self.index.ntotal)
        self.index.reset()  # one copy of the keys at a time (1M x 256-d is 1 GB)
        try:
            if self.target == "hnsw":
                index = self._hnsw()
            else:
                index = faiss.IndexIVFFlat(faiss.IndexFlatL2(self.dim), self.dim, self.nlist, faiss.METRIC_L2)
                index.cp.seed = 0
                self._with_threads(index.train, data)
            self._with_threads(index.add, data)
        except BaseException:
            self.index.add(data)  # keep the keys searchable exactly
            raise
        self.index, self.trained = index, True

    def search(self, x: np.ndarray, k: int, allowed: int) -> tuple[np.ndarray, np.ndarray]:
        """(distances, ids) of the k nearest among ids [0, allowed); -1 ids pad missing results."""
        sel = faiss.IDSelectorRange(0, allowed)
        if isinstance(self.index, faiss.IndexIVF):
            params = faiss.SearchParametersIVF(sel=sel, nprobe=self.nprobe)
        elif isinstance(self.index, faiss.IndexHNSW):
            params = faiss.SearchParametersHNSW(sel=sel, efSearch=max(self.ef_search, k))
        else:
            params = faiss.SearchParameters(sel=sel)
        q = np.ascontiguousarray(x, dtype=np.float32).reshape(-1, self.dim)
        return self._with_threads(lambda: self.index.search(q, k, params=params))

    def _with_threads(self, fn, *args):
        if self.threads <= 0:
            return fn(*args)
        before = faiss.omp_get_max_threads()
        faiss.omp_set_num_threads(self.threads)
        try:
            return fn(*args)
        finally:
            faiss.omp_set_num_threads(before)

    def state_dict(self) -> dict:
        """The keys' vectors in id order (every index here stores them exactly), rebuilt on load."""
        vectors = self.index.reconstruct_n(0, self.index.ntotal) if self.index.ntotal else np.zeros((0, self.dim))
        return {"vectors": np.asarray(vectors, np.float32).reshape(-1, self.dim), "trained": self.trained}

    def load_state_dict(self, state: dict) -> None:
        """Into a fresh index, added as they came: the keys before the switch in one batch, so that IVF
        trains on the same ones; HNSW one at a time, as its graph was built (a batch inserts in parallel)."""
        vectors = np.ascontiguousarray(state["vectors"], dtype=np.float32)
        if vectors.ndim != 2 or vectors.shape[1] != self.dim:
            raise ValueError(f"key index: vectors of shape {vectors.shape}, expected (N, {self.dim})")
        self.index = self._hnsw() if self.kind == "hnsw" else faiss.IndexFlatL2(self.dim)
        self.trained = self.kind in ("flat", "hnsw")
        head = 0 if self.trained else min(self.train_size, len(vectors))
        if head:
            self.add(vectors[:head])
        if isinstance(self.index, faiss.IndexHNSW):
            for row in vectors[head:]:
                self.add(row[None])
        elif head < len(vectors):
            self.add(vectors[head:])
        if self.trained != bool(state["trained"]):
            raise ValueError(f"key index: rebuilt {'with' if self.trained else 'without'} its switch, "
                             f"saved {'with' if state['trained'] else 'without'} it")

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["index"] = faiss.serialize_index(self.index)
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        state["index"] = faiss.deserialize_index(state["index"])
        state.setdefault("target", state.get("kind"))  # checkpoints written before `auto`
        state.setdefault("hnsw_m", 32)
        state.setdefault("ef_construction", 40)
        self.__dict__.update(state)
