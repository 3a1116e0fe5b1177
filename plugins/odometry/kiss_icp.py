"""`kiss_icp`: the kiss-icp package (Vizzo et al., RA-L 2023) behind the Odometry interface.

kiss-icp does the registration; this wrapper adds what the SLAM system needs and kiss-icp does not
report: the degeneracy of the final alignment and an information matrix for the odometry edge. Both
come from point-to-plane rows of kiss-icp's own registration points (`source`, the points its final
alignment used), with surface normals from their neighbours in that same cloud (kiss-icp does not
expose its correspondences). Everything stays in the scan frame and uses at most
`degeneracy_points` rows, so the wrapper costs a few milliseconds over kiss-icp itself (bench_odometry).

Input guards: non-finite points are dropped; a scan with fewer than `min_points` left is not given
to kiss-icp (no exception): the result is kiss-icp's constant-velocity prediction, flagged
degenerate with `min_eigenvalue` 0. kiss-icp aborts the process when deskewing with constant or
NaN timestamps; a `Scan` has no per-point times, so deskewing (off by default) uses times derived
from the azimuth, and kiss-icp gets no timestamps at all unless they are finite and spread out.
"""

from __future__ import annotations

import numpy as np

from lcr_core.errors import ConfigError
from lcr_core.types import OdometryResult, Scan
from plugins.odometry.degeneracy import information_matrix, keep_speed_along, plane_degeneracy, weak_prior
from plugins.odometry.features import sweep_time
from plugins.odometry.plane_refine import AXES, refine_to_map

_SECTIONS = ("data", "mapping", "registration", "adaptive_threshold")


def _kiss_config(settings: dict):
    from kiss_icp.config import KISSConfig

    config = KISSConfig()
    for section, values in settings.items():
        if section not in _SECTIONS:
            raise ConfigError(f"odometry.settings.{section}: unknown kiss-icp section; sections: {', '.join(_SECTIONS)}")
        target = getattr(config, section)
        for key, value in values.items():
            if key not in type(target).model_fields:
                raise ConfigError(
                    f"odometry.settings.{section}.{key}: unknown kiss-icp setting; keys: "
                    f"{', '.join(type(target).model_fields)}"
                )
            setattr(target, key, value)
    return config


class KissICPOdometry:
    """kiss-icp odometry with degeneracy.

    Explicit arguments set the common kiss-icp options; `settings` passes any other one through,
    as {section: {key: value}} with kiss-icp's sections (data, mapping, registration,
    adaptive_threshold), and wins over the explicit arguments. `voxel_size` None: max_range / 100,
    kiss-icp's own rule. `constrain_weak_axis`: a degenerated scan moves along its weak axis at the
    speed of the last well-constrained scan, as the LOAM front-ends do (kiss-icp stalls in a
    featureless tunnel, and stalls the same way on every pass, which loop closing cannot see).
    `plane_refine` ("full", "rpz" or "off"): after kiss-icp's point-to-point alignment, a few
    point-to-plane steps against its local map (`plugins.odometry.plane_refine`), on at most
    `plane_refine_points` of its registration points; they remove the tilt and the shortened steps
    that point-to-point ICP picks up from ground rings, which move with the car. "off" gives
    kiss-icp's own poses.
    """

    def __init__(
        self,
        max_range: float = 100.0,
        min_range: float = 0.0,
        voxel_size: float | None = None,
        max_points_per_voxel: int = 20,
        deskew: bool = False,
        max_threads: int = 0,
        degeneracy_threshold: float = 0.05,
        degeneracy_points: int = 1024,
        normal_neighbours: int = 7,
        odometry_sigma: float = 0.05,
        weak_axis_sigma: float = 1.0,
        min_points: int = 50,
        constrain_weak_axis: bool = True,
        plane_refine: str = "full",
        plane_refine_points: int = 1000,
        settings: dict | None = None,
    ) -> None:
        from kiss_icp.kiss_icp import KissICP

        merged: dict[str, dict] = {
            "data": {"max_range": max_range, "min_range": min_range, "deskew": deskew},
            "mapping": {"voxel_size": voxel_size, "max_points_per_voxel": max_points_per_voxel},
            "registration": {"max_num_threads": max_threads},
        }
        for section, values in (settings or {}).items():
            if not isinstance(values, dict):
                raise ConfigError(f"odometry.settings.{section}: expected a mapping of kiss-icp settings, got {values!r}")
            merged.setdefault(section, {}).update(values)
        config = _kiss_config(merged)
        if config.mapping.voxel_size is None:
            config.mapping.voxel_size = float(config.data.max_range) / 100.0
        if config.mapping.voxel_size <= 0:
            raise ConfigError(f"odometry.voxel_size must be positive, got {config.mapping.voxel_size}")
        if min_points < 1 or degeneracy_points < 30 or normal_neighbours < 3:
            raise ConfigError(f"odometry: need min_points >= 1, degeneracy_points >= 30, normal_neighbours >= 3; got "
                              f"{min_points}, {degeneracy_points}, {normal_neighbours}")
        if plane_refine not in ("off", *AXES):
            raise ConfigError(f"odometry.plane_refine: {plane_refine!r}; one of off, {', '.join(AXES)}")
        if plane_refine_points < 30:
            raise ConfigError(f"odometry.plane_refine_points must be at least 30, got {plane_refine_points}")
        self.plane_refine, self.refine_points = plane_refine, int(plane_refine_points)
        self.config = config
        self.kiss = KissICP(config)
        self._deviations: list[np.ndarray] = []  # replayed into the threshold after a resume
        self._record_deviations()
        self.voxel = float(config.mapping.voxel_size)
        self.threshold = degeneracy_threshold
        self.sigma, self.weak_sigma = odometry_sigma, weak_axis_sigma
        self.min_points = min_points
        self.k = normal_neighbours
        self.rows = degeneracy_points
        self.frames = 0
        self.constrain = bool(constrain_weak_axis)
        # relative motion of the last clearly well-constrained scan (eigenvalue at least twice the
        # threshold), as the LOAM front-ends keep it
        self.good_velocity: np.ndarray | None = None

    def _record_deviations(self) -> None:
        estimator = self.kiss.adaptive_threshold
        update = estimator.update_model_deviation

        def recording(deviation: np.ndarray) -> None:
            self._deviations.append(np.array(deviation, dtype=np.float64))
            update(deviation)

        estimator.update_model_deviation = recording

    def state_dict(self) -> dict:
        """kiss-icp's map and threshold are C++ objects: their content as numbers (for resume=true). The
        threshold has no getter, so the model deviations it was given are kept to replay them."""
        return {"last_pose": np.array(self.kiss.last_pose, np.float64),
                "last_delta": np.array(self.kiss.last_delta, np.float64),
                "map": np.array(self.kiss.local_map.point_cloud(), np.float64).reshape(-1, 3),
                "deviations": np.array(self._deviations, np.float64).reshape(-1, 4, 4), "frames": self.frames,
                "good_velocity": None if self.good_velocity is None else np.array(self.good_velocity, np.float64)}

    def load_state_dict(self, state: dict) -> None:
        """Into a fresh KissICP: the map's points go back voxel by voxel in the order they came out, and
        the deviations are replayed into the threshold, so both hold what they held."""
        from kiss_icp.kiss_icp import KissICP

        self.kiss = KissICP(self.config)
        self.kiss.last_pose = np.array(state["last_pose"], np.float64).reshape(4, 4)
        self.kiss.last_delta = np.array(state["last_delta"], np.float64).reshape(4, 4)
        points = np.asarray(state["map"], np.float64).reshape(-1, 3)
        if len(points):
            self.kiss.local_map.add_points(points)
        deviations = np.array(state["deviations"], np.float64).reshape(-1, 4, 4)
        for deviation in deviations:
            self.kiss.adaptive_threshold.update_model_deviation(deviation)
        self._deviations = list(deviations)
        self._record_deviations()
        self.frames = int(state["frames"])
        good = state.get("good_velocity")
        self.good_velocity = None if good is None else np.array(good, np.float64).reshape(4, 4)

    def _timestamps(self, points: np.ndarray) -> np.ndarray:
        if not self.config.data.deskew:
            return np.zeros(0)
        times = sweep_time(points)
        if not np.isfinite(times).all() or np.ptp(times) <= 0:
            return np.zeros(0)
        return times

    def register_frame(self, scan: Scan) -> OdometryResult:
        raw = np.asarray(scan.points)
        # the whole-array test is 20x cheaper than the per-row one, and twice as cheap on float32 input
        finite = None if np.isfinite(raw).all() else np.isfinite(raw).all(axis=1)
        pts = np.asarray(raw if finite is None else raw[finite], dtype=np.float64)
        if len(pts) < self.min_points:
            return self._coast()
        prev = np.array(self.kiss.last_pose, dtype=np.float64)
        times = self._timestamps(pts)
        if self.plane_refine == "off":
            _, source = self.kiss.register_frame(pts, times)
        else:
            source = self._register_refined(pts, times)
        pose = np.array(self.kiss.last_pose, dtype=np.float64)
        deg = self._degeneracy(np.asarray(source, dtype=np.float64))
        if self.frames:
            pose = self._keep_speed(prev, pose, deg)
        self.frames += 1
        return OdometryResult(
            pose=pose,
            degenerate=deg.degenerate,
            min_eigenvalue=deg.min_eigenvalue,
            information=information_matrix(deg, self.sigma, self.weak_sigma),
            weak_axis=pose[:3, :3] @ deg.weak_axis_body,
        )

    def _register_refined(self, points: np.ndarray, timestamps: np.ndarray) -> np.ndarray:
        """KissICP.register_frame's steps, with the point-to-plane refinement between kiss-icp's
        alignment and its map update, so the map holds the scan where the refined pose puts it."""
        kiss = self.kiss
        frame = kiss.preprocessor.preprocess(points, timestamps, kiss.last_delta)
        source, frame_downsample = kiss.voxelize(frame)
        sigma = kiss.adaptive_threshold.get_threshold()
        guess = kiss.last_pose @ kiss.last_delta
        pose = kiss.registration.align_points_to_map(points=source, voxel_map=kiss.local_map, initial_guess=guess,
                                                     max_correspondance_distance=3 * sigma, kernel=sigma)
        if not kiss.local_map.empty():
            stride = max(1, -(-len(source) // self.refine_points))
            pose = refine_to_map(pose, np.asarray(source, np.float64)[::stride], kiss.local_map.point_cloud(),
                                 self.plane_refine, radius=2.0 * self.voxel)
        kiss.adaptive_threshold.update_model_deviation(np.linalg.inv(guess) @ pose)
        kiss.local_map.update(frame_downsample, pose)
        kiss.last_delta = np.linalg.inv(kiss.last_pose) @ pose
        kiss.last_pose = pose
        return source

    def _keep_speed(self, prev: np.ndarray, pose: np.ndarray, deg) -> np.ndarray:
        """With constrain_weak_axis, a degenerated scan moves along its weak axis at the speed of the
        last well-constrained one (kiss-icp stalls or races there); kiss-icp continues from that pose."""
        step = np.linalg.inv(prev) @ pose
        if self.constrain and deg.degenerate and self.good_velocity is not None:
            pose = prev @ keep_speed_along(step, deg.weak_axis_body, self.good_velocity)
            self.kiss.last_pose, self.kiss.last_delta = pose.copy(), step.copy()
        elif deg.min_eigenvalue >= 2.0 * self.threshold:
            self.good_velocity = step
        return pose

    def _degeneracy(self, source: np.ndarray):
        """Point-to-plane rows at (an even subsample of) kiss-icp's registration points, scan frame.
        7 neighbours within 3 voxels and a loose planarity test (0.2) gave, on points 1.5 voxels
        apart, the same degenerate frames as normals from dense 0.5-voxel frames (96 % agreement
        on sim-tunnel-00, 97 % on sim-demo); 10 neighbours flagged open streets."""
        stride = max(1, -(-len(source) // self.rows))
        return plane_degeneracy(source, source[::stride], self.threshold, k=self.k, radius=3.0 * self.voxel,
                                planarity=0.2)

    def _coast(self) -> OdometryResult:
        """No usable points: take kiss-icp's prediction and keep its model moving."""
        pose = self.kiss.last_pose @ self.kiss.last_delta if self.frames else np.eye(4)
        self.kiss.last_pose = pose
        self.frames += 1
        return OdometryResult(pose=np.array(pose, dtype=np.float64), degenerate=True, min_eigenvalue=0.0,
                              information=weak_prior(self.weak_sigma),
                              weak_axis=pose[:3, :3] @ np.array([1.0, 0.0, 0.0]))
