"""Keyframe scans within a memory budget: the recently used ones in memory, the others on disk.

A keyframe scan (about 1 MB at 64 x 1024 rays) is only needed again when relocalization or loop
closing registers against it, so the map keeps its poses, descriptors and metadata in memory and
its points in an LRU bounded by bytes. An evicted scan is written once, as one `.npy` file renamed
into place, and read back with `np.load` as the same arrays, so results do not depend on the budget.
"""

from __future__ import annotations

import io
import re
import shutil
import tempfile
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lcr_core.errors import ConfigError, DataError
from lcr_core.io import atomic_write_bytes
from lcr_core.types import Keyframe, Scan

_UNITS = {"": 1, "b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12,
          "kib": 2**10, "mib": 2**20, "gib": 2**30, "tib": 2**40}
_SIZE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:e[+-]?[0-9]+)?)\s*([a-z]*)\s*$", re.IGNORECASE)


def parse_size(value, key: str) -> int | None:
    """Bytes of a size such as "1.5GB", "512MiB" or 2000000 (decimal and binary units); None or
    "none": no limit. Anything else is a ConfigError naming `key` and the value."""
    if value is None or (isinstance(value, str) and value.strip().lower() in ("none", "null", "")):
        return None
    if isinstance(value, bool):
        raise ConfigError(f"{key}={value!r}: expected a size such as '1.5GB' or '512MiB', or null")
    match = _SIZE.match(str(value))
    unit = match.group(2).lower() if match else None
    if match is None or unit not in _UNITS:
        raise ConfigError(f"{key}={value!r}: expected a size such as '1.5GB' or '512MiB' "
                          f"(units: {', '.join(u for u in _UNITS if u)}), or null for no limit")
    size = int(float(match.group(1)) * _UNITS[unit])
    if size <= 0:
        raise ConfigError(f"{key}={value!r}: a memory budget must be positive (null: no limit)")
    return size


M_MMAP_THRESHOLD = -3  # glibc's mallopt parameter


def set_mmap_threshold(value, key: str = "system.mmap_threshold") -> bool:
    """Allocations of at least `value` bytes get their own pages, returned to the system when freed
    (glibc's mallopt; None: glibc's default). By default glibc raises that threshold to the largest
    block freed so far, up to 32 MB, so the network's tensors of many sizes end up on the heap, which
    keeps freed memory: on a long LCR-Net run memory then grows by ~150 kB per keyframe that no array
    holds (1 MiB: 92 kB, for 11 % more CPU time in page faults; 128 KiB: 21 kB, for 40 %). The
    setting is process-wide. Returns whether the C library took it (False off glibc)."""
    size = parse_size(value, key)
    if size is None:
        return False
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return bool(libc.mallopt(M_MMAP_THRESHOLD, ctypes.c_int(min(size, 2**31 - 1))))
    except (OSError, AttributeError):  # not glibc (macOS, musl without mallopt)
        return False


def format_size(size: int) -> str:
    for unit, factor in (("GB", 10**9), ("MB", 10**6), ("kB", 10**3)):
        if size >= factor:
            return f"{size / factor:.3g} {unit}"
    return f"{size} B"


@dataclass(frozen=True)
class _Meta:
    """What a spilled scan keeps in memory: the fields that are not arrays."""

    timestamp: float
    index: int
    has_intensity: bool
    nbytes: int


def scan_bytes(scan: Scan) -> int:
    return scan.points.nbytes + (scan.intensity.nbytes if scan.intensity is not None else 0)


class ScanStore:
    """Scans by key; at most `budget` bytes of them in memory (None: no limit, nothing spilled).
    Spilled scans go to `directory` (None: a temporary directory, made on the first spill).
    `label` names the budget in errors. Thread-safe: tracking puts, the workers get."""

    def __init__(self, *, budget: int | None = None, directory: str | Path | None = None,
                 label: str = "memory_budget") -> None:
        self.budget, self.label = budget, label
        self.directory = Path(directory) if directory is not None else None
        self._lock = threading.Lock()
        self._memory: OrderedDict[int, Scan] = OrderedDict()
        self._meta: dict[int, _Meta] = {}
        self._on_disk: set[int] = set()
        self._bytes = 0
        self._temporary: tempfile.TemporaryDirectory | None = None
        self._prepared = False
        self.spilled = 0  # scans written (benchmarks and tests read these)
        self.loaded = 0  # scans read back

    # ---- what is where --------------------------------------------------------------------------
    def __contains__(self, key: int) -> bool:
        return key in self._meta

    def __len__(self) -> int:
        return len(self._meta)

    @property
    def bytes_in_memory(self) -> int:
        return self._bytes

    @property
    def count_in_memory(self) -> int:
        return len(self._memory)

    def stats(self) -> dict:
        """For summary.json: the budget, what is in memory now, and the traffic to and from disk."""
        return {"budget_bytes": self.budget, "in_memory": self.count_in_memory,
                "in_memory_bytes": self.bytes_in_memory, "spilled": self.spilled, "loaded": self.loaded}

    def in_memory(self, key: int) -> bool:
        return key in self._memory

    def path(self, key: int) -> Path:
        return self._dir() / f"kf_{key:06d}.npy"

    def _dir(self) -> Path:
        if self.directory is None:
            self._temporary = self._temporary or tempfile.TemporaryDirectory(prefix="lcr-keyframes-")
            return Path(self._temporary.name)
        if not self._prepared:  # files of an earlier run in the same output_dir are not ours
            self.directory.mkdir(parents=True, exist_ok=True)
            for stale in self.directory.glob("kf_*.npy"):
                stale.unlink()
            self._prepared = True
        return self.directory

    # ---- put / get ------------------------------------------------------------------------------
    def put(self, key: int, scan: Scan) -> None:
        size = scan_bytes(scan)
        if self.budget is not None and size > self.budget:
            raise ConfigError(f"{self.label}={format_size(self.budget)} is smaller than one keyframe scan "
                              f"({format_size(size)}, {len(scan)} points); raise it, or null for no limit")
        with self._lock:
            if key in self._memory:
                self._bytes -= scan_bytes(self._memory.pop(key))
            self._on_disk.discard(key)  # a new scan under an old key: its file is stale
            self._meta[key] = _Meta(float(scan.timestamp), int(scan.index), scan.intensity is not None, size)
            self._keep(key, scan)

    def get(self, key: int) -> Scan:
        with self._lock:
            scan = self._memory.get(key)
            if scan is not None:
                self._memory.move_to_end(key)
                return scan
            if key not in self._meta:
                raise KeyError(key)
            scan = self._read(key)
            self._keep(key, scan)
            return scan

    def _keep(self, key: int, scan: Scan) -> None:
        self._memory[key] = scan
        self._bytes += self._meta[key].nbytes
        if self.budget is None:
            return
        while self._bytes > self.budget and len(self._memory) > 1:
            old, old_scan = self._memory.popitem(last=False)
            if old not in self._on_disk:
                self._write(old, old_scan)
            self._bytes -= self._meta[old].nbytes

    def _write(self, key: int, scan: Scan) -> None:
        arr = scan.points if scan.intensity is None else np.column_stack([scan.points, scan.intensity])
        path, buf = self.path(key), io.BytesIO()
        np.save(buf, np.ascontiguousarray(arr, dtype=np.float32), allow_pickle=False)
        try:  # scratch: removed at the end of the run, so no fsync on the tracking thread's path
            atomic_write_bytes(path, buf.getvalue(), durable=False)
        except OSError as exc:  # a full disk, most likely
            raise DataError(f"{path}: cannot spill a keyframe scan ({exc}); free disk space or raise "
                            f"{self.label}") from None
        self._on_disk.add(key)
        self.spilled += 1

    def _read(self, key: int) -> Scan:
        meta, path = self._meta[key], self.path(key)
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise DataError(f"{path}: cannot read a spilled keyframe scan ({exc})") from None
        width = 4 if meta.has_intensity else 3
        if arr.ndim != 2 or arr.shape[1] != width or arr.dtype != np.float32:
            raise DataError(f"{path}: spilled keyframe scan has shape {arr.shape} {arr.dtype}, "
                            f"expected (N, {width}) float32")
        intensity = np.ascontiguousarray(arr[:, 3]) if meta.has_intensity else None
        self.loaded += 1
        return Scan(arr[:, :3], intensity, meta.timestamp, meta.index)

    def close(self) -> None:
        """Remove the spilled files (the run is over; resume=true reads scans from the dataset)."""
        with self._lock:
            for key in self._on_disk:
                self.path(key).unlink(missing_ok=True)
            self._on_disk.clear()
            if self._temporary is not None:
                shutil.rmtree(self._temporary.name, ignore_errors=True)


class StoredKeyframe(Keyframe):
    """A Keyframe whose scan lives in a ScanStore: `kf.scan` reads it back when it was evicted. A caller
    holds the Scan it got while it registers, so an eviction meanwhile frees nothing it uses."""

    def __init__(self, *args, store: ScanStore, **kwargs) -> None:
        self.__dict__["_store"] = store
        super().__init__(*args, **kwargs)

    @property
    def scan(self) -> Scan | None:
        store = self.__dict__.get("_store")
        return store.get(self.id) if store is not None and self.id in store else None

    @scan.setter
    def scan(self, value: Scan | None) -> None:
        if value is not None:
            self.__dict__["_store"].put(self.id, value)
