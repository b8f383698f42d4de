"""Per-frame inputs of registration: camera poses from a trajectory, and depth on the rectified
left grid (stereo through registration.stereo, or the simulator's ground truth).

Frames: `cam` is the original left camera (OpenCV), `rect` the rectified left camera of the stereo
pair (a distortion-free pinhole, K_rect), `world` local ENU. `T_world_cam = T_world_body @ T_body_cam`.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from flightlog import FlightLog, LogError, Trajectory, read_gray
from registration.config import DepthConfig
from registration.stereo import StereoConfig, StereoDepthEstimator, StereoRectifier
from registration.sweep import SweepView

log = logging.getLogger(__name__)


@dataclass
class FrameDepth:
    """One stereo frame ready for fusion and voting."""

    t_ns: int
    index: int  # position in the log's stereo pair list
    left: np.ndarray  # original (distorted) left image, uint8
    left_rect: np.ndarray  # rectified left image, uint8
    depth_rect_m: np.ndarray  # (H, W) float32 z in the rectified frame, NaN where invalid
    T_world_cam: np.ndarray  # (4, 4) original left camera
    T_world_rect: np.ndarray  # (4, 4) rectified left camera


class CameraPoses:
    """Poses of one camera at image times, interpolated from a body trajectory."""

    def __init__(self, traj: Trajectory, T_body_cam: np.ndarray, tolerance_ns: int = 0):
        if len(traj) < 2:
            raise ValueError("the trajectory needs at least two poses")
        self.traj = traj
        self.T_body_cam = np.asarray(T_body_cam, dtype=np.float64)
        self.tolerance_ns = int(tolerance_ns)

    def covers(self, t_ns: int) -> bool:
        return self.traj.t_ns[0] - self.tolerance_ns <= t_ns <= self.traj.t_ns[-1] + self.tolerance_ns

    def T_world_cam(self, t_ns: int) -> np.ndarray:
        t = int(np.clip(t_ns, self.traj.t_ns[0], self.traj.t_ns[-1]))
        return self.traj.interpolate(np.array([t])).matrices()[0] @ self.T_body_cam


class GroundTruthDepthRemap:
    """Resamples a simulated z-depth image of the original left camera onto the rectified grid."""

    def __init__(self, rect: StereoRectifier):
        w, h = rect.size
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        rays_rect = rect.rays_in_rect(u, v).reshape(-1, 3)
        dirs_left = rays_rect @ rect.R_left_rect.T
        px = rect.cam0.project(dirs_left)
        self.map_u = px[:, 0].reshape(h, w).astype(np.float32)
        self.map_v = px[:, 1].reshape(h, w).astype(np.float32)
        self.dir_z = dirs_left[:, 2].reshape(h, w).astype(np.float32)

    def __call__(self, depth_left_m: np.ndarray) -> np.ndarray:
        z = cv2.remap(
            depth_left_m.astype(np.float32), self.map_u, self.map_v, cv2.INTER_NEAREST, borderValue=0.0
        )
        out = z / self.dir_z
        out[~(z > 0)] = np.nan
        return out.astype(np.float32)


def _homogeneous(R: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    return T


class FrameSource:
    """Iterates the stereo frames of a log that the trajectory covers, with depth and poses."""

    def __init__(
        self,
        flight: FlightLog,
        traj: Trajectory,
        cfg: DepthConfig,
        camera: str = "cam0",
        right_camera: str = "cam1",
        tolerance_ns: int = 30_000_000,
    ):
        self.log = flight
        self.cfg = cfg
        self.cam = flight.camera(camera)
        self.cam_right = flight.camera(right_camera)
        self.camera, self.right_camera = camera, right_camera
        self.estimator = StereoDepthEstimator.for_min_depth(
            self.cam, self.cam_right, cfg.min_depth_m, cfg.stereo
        )
        self.rect = self.estimator.rectifier
        self.poses = CameraPoses(traj, self.cam.T_body_cam, tolerance_ns)
        self.R_rect = _homogeneous(self.rect.R_left_rect)  # T_cam_rect
        self._gt_remap = GroundTruthDepthRemap(self.rect) if cfg.source == "groundtruth" else None
        all_pairs = flight.stereo_pairs(camera, right_camera)
        self.pairs = [(i, p) for i, p in enumerate(all_pairs) if i % cfg.frame_step == 0]
        self.skipped = [p.t_ns for _, p in self.pairs if not self.poses.covers(p.t_ns)]
        self.pairs = [(i, p) for i, p in self.pairs if self.poses.covers(p.t_ns)]
        if self.skipped:
            log.warning("%d frames lie outside the trajectory and are skipped", len(self.skipped))
        if not self.pairs:
            raise LogError(flight.root, "no stereo frame lies within the trajectory's time span")
        self._by_index = dict(self.pairs)

    @property
    def K_rect(self) -> np.ndarray:
        return self.rect.K_rect

    def __len__(self) -> int:
        return len(self.pairs)

    def __iter__(self) -> Iterator[FrameDepth]:
        for index, pair in self.pairs:
            frame = self.read(index, pair)
            if frame is not None:
                yield frame

    def views(self) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
        """(index, t_ns, left image, T_world_cam) of every usable frame, without depth."""
        for index, pair in self.pairs:
            try:
                left = read_gray(pair.left)
            except LogError as exc:
                self.log.issues.add("unreadable_image", exc.path, str(exc), pair.t_ns)
                continue
            yield index, pair.t_ns, left, self.poses.T_world_cam(pair.t_ns)

    def sweep_view(self, index: int) -> SweepView | None:
        """Frame `index`'s left image (float32) and pose, or None (with an issue in the log) if its
        image is unusable or the frame is not one of these."""
        pair = self._by_index.get(index)
        if pair is None:
            return None
        try:
            left = read_gray(pair.left)
        except LogError as exc:
            self.log.issues.add("unreadable_image", exc.path, str(exc), pair.t_ns)
            return None
        return SweepView(left.astype(np.float32), self.poses.T_world_cam(pair.t_ns))

    def read(self, index: int, pair) -> FrameDepth | None:
        """Depth and poses of one pair; None (with an issue in the log) if an image is unusable."""
        try:
            left, right = read_gray(pair.left), read_gray(pair.right)
        except LogError as exc:
            self.log.issues.add("unreadable_image", exc.path, str(exc), pair.t_ns)
            return None
        if self._gt_remap is not None:
            gt = self.log.read_depth_m(self.camera, pair.t_ns)
            if gt is None:
                raise LogError(
                    self.log.mav0 / ("depth" + self.camera.removeprefix("cam")),
                    f"no ground-truth depth at t_ns={pair.t_ns} (depth source 'groundtruth')",
                )
            depth = self._gt_remap(gt)
            left_rect, _ = self.rect.rectify(left, right)
        else:
            sd = self.estimator.compute(left, right)
            depth = sd.depth_m.copy()
            depth[sd.confidence < self.cfg.min_confidence] = np.nan
            left_rect = sd.left_rect
        depth[~(depth <= self.cfg.max_depth_m)] = np.nan
        T_world_cam = self.poses.T_world_cam(pair.t_ns)
        return FrameDepth(pair.t_ns, index, left, left_rect, depth, T_world_cam, T_world_cam @ self.R_rect)


class ViewPoints:
    """Depth points of single views in the world, on the original left image grid: the simulator's
    ground truth, or stereo with the measurement's own settings and an optional learned depth-error
    correction (registration.depth_error). Used where the fused map is too coarse (spall relief)."""

    def __init__(
        self,
        frames: FrameSource,
        stereo: StereoConfig | None = None,
        correction_path=None,
        correction_scalars: dict[str, float] | None = None,
    ):
        self.frames = frames
        self.correction_scalars = dict(correction_scalars or {})
        self.cfg = frames.cfg
        self.correction = None
        stereo_cfg = stereo or frames.cfg.stereo
        if correction_path is not None:
            from registration.depth_error import DepthErrorModel

            self.correction = DepthErrorModel.load(correction_path)
            stereo_cfg = self.correction.config.stereo  # a model only fits the matcher it was trained on
        self.estimator = StereoDepthEstimator.for_min_depth(
            frames.cam, frames.cam_right, frames.cfg.min_depth_m, stereo_cfg
        )
        cam = frames.cam
        u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
        xy = cam.undistort_normalized(np.stack([u.ravel(), v.ravel()], axis=1))
        self._rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1).reshape(cam.height, cam.width, 3)
        self._pairs = dict(frames.pairs)

    def __call__(self, index: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(points (N, 3) world, pixel (v, u) (N, 2)) of frame `index`, or None if it is unusable."""
        pair = self._pairs.get(index)
        if pair is None:
            return None
        log_ = self.frames.log
        try:
            left = read_gray(pair.left)
            right = None if self.cfg.source == "groundtruth" else read_gray(pair.right)
        except LogError as exc:
            log_.issues.add("unreadable_image", exc.path, str(exc), pair.t_ns)
            return None
        if self.cfg.source == "groundtruth":
            z = log_.read_depth_m(self.frames.camera, pair.t_ns)
            if z is None:
                return None
            p_cam = self._rays * z[..., None]
            ok = z > 0
        else:
            ld = self.estimator.compute(left, right).on_left_image()
            if self.correction is not None:
                ld = self.correction.correct(ld, left, self.frames.cam, self.correction_scalars)
            p_cam = ld.p_in_left_m
            ok = ld.valid & (ld.confidence >= self.cfg.min_confidence)
        ok &= p_cam[..., 2] <= self.cfg.max_depth_m
        T = self.frames.poses.T_world_cam(pair.t_ns)
        vu = np.argwhere(ok)
        p = p_cam[ok].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        return p, vu
