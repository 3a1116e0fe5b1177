"""The SLAM system: tracking in the caller's thread, relocalization and loop closing as workers.

In `sync` mode the workers run inline after each keyframe (deterministic, the default for tests);
in `threaded` mode they are threads fed by queues. A worker's exception stops the run with that
error; nothing waits forever.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lcr_core import se3
from lcr_core.errors import LCRError
from lcr_core.interfaces import Backend, Odometry, Registration, Retrieval
from lcr_core.slam import checkpoint
from lcr_core.slam.keyframe_map import KeyframeMap
from lcr_core.slam.loop_closing import LoopCloser, LoopRecord
from lcr_core.slam.relocalization import RelocalizationRecord, Relocalizer
from lcr_core.slam.settings import (
    LoopClosingSettings,
    RelocalizationSettings,
    SystemSettings,
    TrackingSettings,
)
from lcr_core.slam.store import ScanStore, parse_size
from lcr_core.slam.tracking import (
    CleanedScan,
    KeyframeSelector,
    clean_points,
    clean_scan,
    fix_timestamp,
    odometry_information,
)
from lcr_core.types import Keyframe, Scan


class WorkerError(LCRError):
    """A relocalization or loop-closing worker failed; the original exception is its cause."""


@dataclass
class ScanRecord:
    index: int
    keyframe: int  # the keyframe whose correction this scan follows (-1: before the first)
    odom_pose: np.ndarray
    degenerate: bool = False
    min_eigenvalue: float = float("nan")
    skipped: str = ""


@dataclass
class Stats:
    skipped_scans: int = 0
    cleaned_scans: int = 0
    # preparation: cleaning + the odometry's prepare (run ahead of tracking, on another thread, by run.py)
    seconds: dict = field(default_factory=lambda: {"preparation": 0.0, "tracking": 0.0, "relocalization": 0.0,
                                                   "loop_closing": 0.0})


@dataclass
class Prepared:
    """A scan made ready for tracking without any tracking state (SlamSystem.prepare)."""

    index: int
    cleaned: CleanedScan
    odometry: object | None  # the odometry's prepare(scan), when it has one
    seconds: float


class _Worker:
    """A thread that applies `fn` to queued keyframes; remembers the first exception."""

    def __init__(self, name: str, fn, on_records) -> None:
        self.name, self.fn, self.on_records = name, fn, on_records
        self.queue: queue.Queue = queue.Queue()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        while True:
            item = self.queue.get()
            if item is None or self.error is not None:
                return
            try:
                self.on_records(self.fn(item))
            except BaseException as exc:  # noqa: BLE001 - handed to the main thread
                self.error = exc
                return
            finally:
                self.queue.task_done()

    def drain(self) -> None:
        """Wait until every queued keyframe is processed (or the worker failed)."""
        while self.queue.unfinished_tasks and self.error is None and self.thread.is_alive():
            time.sleep(0.005)

    def stop(self) -> None:
        """Process what is queued, then end. No time limit: a loop closer behind by minutes at the end
        of a long run still owes those keyframes their loops (a failure ends it at once)."""
        self.queue.put(None)  # after the queued keyframes; a failed worker has returned already
        self.thread.join()


class SlamSystem:
    def __init__(self, odometry: Odometry, backend: Backend, *, loop_retrieval: Retrieval | None,
                 loop_registration: Registration | None, reloc_retrieval: Retrieval | None,
                 reloc_registration: Registration | None, tracking: TrackingSettings,
                 relocalization: RelocalizationSettings, loop_closing: LoopClosingSettings,
                 system: SystemSettings, scan_dir: str | Path | None = None) -> None:
        """`scan_dir`: where keyframe scans beyond `system.memory_budget` go (None: a temporary one)."""
        self.odometry = odometry
        self.tracking_settings, self.system_settings = tracking, system
        store = ScanStore(budget=parse_size(system.memory_budget, "system.memory_budget"), directory=scan_dir,
                          label="system.memory_budget")
        self.kmap = KeyframeMap(backend, store)
        self.select_keyframe = KeyframeSelector(tracking.keyframe)
        self.relocalizer = (Relocalizer(relocalization, reloc_registration, reloc_retrieval, self.kmap)
                            if relocalization.enabled and reloc_registration is not None else None)
        self.loop_closer = (LoopCloser(loop_closing, loop_retrieval, loop_registration, self.kmap)
                            if loop_closing.enabled and loop_retrieval is not None and loop_registration is not None
                            else None)
        if self.relocalizer is not None and reloc_retrieval is not None:
            self.relocalizer.owns_index = self.loop_closer is None or reloc_retrieval is not loop_retrieval
        self.scans: list[ScanRecord] = []
        self.loops: list[LoopRecord] = []
        self.relocalizations: list[RelocalizationRecord] = []
        self.stats = Stats()
        self._last_timestamp: float | None = None
        self._stamps: dict[int, float] = {}  # cleaned timestamps, to re-clean scans after a resume
        self._last_kf_odom: np.ndarray | None = None
        self._workers: dict[str, _Worker] = {}
        self._records_lock = threading.Lock()
        if system.mode not in ("sync", "threaded"):
            raise ValueError(f"system.mode must be 'sync' or 'threaded', got {system.mode!r}")
        if system.mode == "threaded":
            if self.relocalizer:
                self._workers["relocalization"] = _Worker("relocalization", self._timed("relocalization",
                                                          self.relocalizer), self._keep_relocs)
            if self.loop_closer:
                self._workers["loop_closing"] = _Worker("loop_closing", self._timed("loop_closing",
                                                        self.loop_closer), self._keep_loops)

    # ---- record keeping -----------------------------------------------------------------------
    def _timed(self, stage, fn):
        def run(kf):
            start = time.perf_counter()
            try:
                return fn(kf)
            finally:
                self.stats.seconds[stage] += time.perf_counter() - start
        return run

    def _keep_loops(self, records):
        with self._records_lock:
            self.loops.extend(records)

    def _keep_relocs(self, records):
        with self._records_lock:
            self.relocalizations.extend(records)

    def check_workers(self) -> None:
        for name, worker in self._workers.items():
            if worker.error is not None:
                raise WorkerError(f"{name} thread failed: {worker.error!r}") from worker.error

    # ---- tracking -----------------------------------------------------------------------------
    def prepare(self, scan: Scan) -> Prepared:
        """What tracking needs of a scan that depends on nothing but the scan: its cleaned points and
        the odometry's `prepare` (feature extraction). Thread-safe: run.py runs it one scan ahead."""
        start = time.perf_counter()
        cleaned = clean_points(scan, self.tracking_settings.scan_filter)
        ready = None
        if cleaned.scan is not None and hasattr(self.odometry, "prepare"):
            ready = self.odometry.prepare(cleaned.scan)
        return Prepared(scan.index, cleaned, ready, time.perf_counter() - start)

    def track(self, scan: Scan, prepared: Prepared | None = None) -> ScanRecord:
        """Odometry for one scan; a keyframe goes to relocalization (if degenerated) and loop closing."""
        self.check_workers()
        if prepared is None or prepared.index != scan.index:
            prepared = self.prepare(scan)
        start = time.perf_counter()
        self.stats.seconds["preparation"] += prepared.seconds
        cleaned = fix_timestamp(prepared.cleaned, self._last_timestamp)
        if cleaned.scan is None:
            self.stats.skipped_scans += 1
            warnings.warn(f"scan {scan.index}: skipped ({cleaned.reason})", stacklevel=2)
            prev = self.scans[-1] if self.scans else ScanRecord(scan.index, -1, np.eye(4))
            record = ScanRecord(scan.index, prev.keyframe, prev.odom_pose, prev.degenerate, skipped=cleaned.reason)
            self.scans.append(record)
            return record
        if cleaned.reason:
            self.stats.cleaned_scans += 1
            warnings.warn(f"scan {scan.index}: {cleaned.reason}", stacklevel=2)
        scan = cleaned.scan
        self._last_timestamp = scan.timestamp
        self._stamps[scan.index] = scan.timestamp
        odom = (self.odometry.register_frame(scan, prepared=prepared.odometry)      # 1. odometry
                if prepared.odometry is not None else self.odometry.register_frame(scan))
        pose = np.asarray(odom.pose, dtype=float)
        is_kf = self.select_keyframe(pose, odom.degenerate, scan.timestamp)         # 2. keyframe rules
        kf_id = self.scans[-1].keyframe if self.scans else -1
        if is_kf:
            kf = self.kmap.new_keyframe(len(self.kmap.keyframes), scan.index, scan, pose, odom.degenerate,
                                        odom.min_eigenvalue, scan.timestamp)
            relative, info = None, None
            if self._last_kf_odom is not None:                                      # 3. odometry edge
                relative = se3.invert(self._last_kf_odom) @ pose
                info = odometry_information(self.tracking_settings, relative, odom, self._last_kf_odom)
            self.kmap.add(kf, relative, info)
            self._last_kf_odom = pose
            kf_id = kf.id
        self.stats.seconds["tracking"] += time.perf_counter() - start
        record = ScanRecord(scan.index, kf_id, pose, odom.degenerate, odom.min_eigenvalue)
        self.scans.append(record)
        if is_kf:
            self._dispatch(kf)                                                      # 4. the other threads
        return record

    def _dispatch(self, kf: Keyframe) -> None:
        if self.system_settings.mode == "threaded":
            if "relocalization" in self._workers and (kf.degenerate or self.relocalizer.owns_index):
                self._workers["relocalization"].queue.put(kf)
            if "loop_closing" in self._workers:
                self._workers["loop_closing"].queue.put(kf)
            return
        reloc = self.relocalizer if self.relocalizer and (kf.degenerate or self.relocalizer.owns_index) else None
        for stage, worker, keep in (("relocalization", reloc, self._keep_relocs),
                                    ("loop_closing", self.loop_closer, self._keep_loops)):
            if worker is None:
                continue
            try:
                keep(self._timed(stage, worker)(kf))
            except LCRError:
                raise
            except Exception as exc:  # the same error shape as the threaded mode's
                raise WorkerError(f"{stage} failed: {exc!r}") from exc

    def finish(self) -> None:
        """Drain the workers' queues and stop them; raises a worker's error."""
        for worker in self._workers.values():
            worker.stop()
        self.check_workers()
        self.kmap.optimize()

    # ---- checkpoints (resume=true, lcr_core/slam/checkpoint.py) ----------------------------------
    def components(self) -> dict[str, object]:
        """The components that carry state from scan to scan, by the config key that builds them (a
        retrieval shared by loop closing and relocalization once). Registrations carry none."""
        out: dict[str, object] = {"odometry": self.odometry, "backend": self.kmap.backend}
        if self.loop_closer is not None:
            out["retrieval"] = self.loop_closer.retrieval
        reloc = self.relocalizer.retrieval if self.relocalizer is not None else None
        if reloc is not None and all(reloc is not c for c in out.values()):
            out["relocalization.retrieval"] = reloc
        return out

    def _retrievals(self) -> dict[str, Retrieval]:
        return {k: c for k, c in self.components().items() if k.endswith("retrieval")}

    def stateless(self) -> list[str]:
        """Why this system cannot be checkpointed: one line per component without state methods."""
        return [checkpoint.stateless_message(where, c) for where, c in self.components().items()
                if not checkpoint.has_state(c)]

    def state_dict(self) -> dict:
        """The state between two scans as arrays and JSON values (threaded mode drains its queues
        first); no keyframe scan: restore_scans reads them from the dataset again."""
        for worker in self._workers.values():
            worker.drain()
        self.check_workers()
        sel = self.select_keyframe
        with self._records_lock:
            return {
                "components": {where: c.state_dict() for where, c in self.components().items()},
                "keyframe_map": self.kmap.state_dict(self._retrievals()),
                "selector": {"last_pose": checkpoint.optional(sel.last_pose), "last_time": sel.last_time,
                             "scans_since": sel.scans_since, "prev_degenerate": sel.prev_degenerate,
                             "prev_was_keyframe": sel.prev_was_keyframe},
                "loop_closer": self.loop_closer.state_dict(self.loops) if self.loop_closer else None,
                "relocalizer": self.relocalizer.state_dict() if self.relocalizer else None,
                "scans": checkpoint.columns(self.scans, ScanRecord),
                "loops": checkpoint.columns(self.loops, LoopRecord),
                "relocalizations": checkpoint.columns(self.relocalizations, RelocalizationRecord),
                "stats": dataclasses.asdict(self.stats), "last_timestamp": self._last_timestamp,
                "stamps": {"index": np.array(list(self._stamps), np.int64),
                           "time": np.array(list(self._stamps.values()), np.float64)},
                "last_kf_odom": checkpoint.optional(self._last_kf_odom)}

    def load_state_dict(self, state: dict) -> None:
        """Into a system just built from the same config (then restore_scans)."""
        components = self.components()
        if set(state["components"]) != set(components):
            raise ValueError(f"components {sorted(state['components'])}, this run has {sorted(components)}")
        for where, component in components.items():
            component.load_state_dict(state["components"][where])
        self.kmap.load_state_dict(state["keyframe_map"], self._retrievals())
        sel, saved = self.select_keyframe, state["selector"]
        sel.last_pose = None if saved["last_pose"] is None else np.array(saved["last_pose"], np.float64)
        sel.last_time, sel.scans_since = float(saved["last_time"]), int(saved["scans_since"])
        sel.prev_degenerate, sel.prev_was_keyframe = bool(saved["prev_degenerate"]), bool(saved["prev_was_keyframe"])
        self.scans = checkpoint.rows(state["scans"], ScanRecord)
        self.loops = checkpoint.rows(state["loops"], LoopRecord)
        self.relocalizations = checkpoint.rows(state["relocalizations"], RelocalizationRecord)
        for worker, part in ((self.loop_closer, "loop_closer"), (self.relocalizer, "relocalizer")):
            if (worker is None) != (state[part] is None):
                raise ValueError(f"{part}: {'saved' if state[part] is not None else 'not saved'}, "
                                 f"{'not ' if worker is None else ''}in this run")
        if self.loop_closer is not None:
            self.loop_closer.load_state_dict(state["loop_closer"], self.loops)
        if self.relocalizer is not None:
            self.relocalizer.load_state_dict(state["relocalizer"])
        self.stats = Stats(**state["stats"])
        last = state["last_timestamp"]
        self._last_timestamp = None if last is None else float(last)
        self._stamps = {int(i): float(t) for i, t in zip(state["stamps"]["index"], state["stamps"]["time"],
                                                         strict=True)}
        self._last_kf_odom = None if state["last_kf_odom"] is None else np.array(state["last_kf_odom"], np.float64)

    def restore_scans(self, dataset) -> None:
        """Re-read (and clean again, as tracking did) the keyframes' scans after a resume."""
        position = {rec.index: i for i, rec in enumerate(self.scans)}

        def read(scan_index: int) -> Scan:
            i = position[scan_index]
            prior = next((r for r in reversed(self.scans[:i]) if not r.skipped), None)
            last = self._stamps[prior.index] if prior is not None else None
            return clean_scan(dataset[scan_index], self.tracking_settings.scan_filter, last).scan

        self.kmap.restore_scans(read)

    def close(self) -> None:
        for worker in self._workers.values():
            worker.error = worker.error or KeyboardInterrupt()
            worker.queue.put(None)

    def release_scans(self) -> None:
        """Remove the spilled keyframe scans (after the outputs and the map are written)."""
        self.kmap.store.close()

    # ---- results ------------------------------------------------------------------------------
    def trajectory(self) -> np.ndarray:
        """(N, 4, 4) world poses of every scan: each follows its keyframe's correction."""
        out = np.empty((len(self.scans), 4, 4))
        corrected = {}
        with self.kmap.lock:
            for i, rec in enumerate(self.scans):
                if rec.keyframe < 0:
                    out[i] = np.eye(4)
                    continue
                if rec.keyframe not in corrected:
                    kf = self.kmap.keyframes[rec.keyframe]
                    corrected[rec.keyframe] = self.kmap.pose(kf.id) @ se3.invert(kf.odom_pose)
                out[i] = corrected[rec.keyframe] @ rec.odom_pose
        return out
