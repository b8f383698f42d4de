"""Key-frame selection by travelled distance, rotation, feature parallax and tracking loss."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from slam.config import KeyframeConfig
from slam.features import StereoRig, ratio_matches
from slam.poses import translation_rotation_distance

_PARALLAX_MAX_HAMMING = 50
_PARALLAX_RATIO = 0.8


@dataclass
class KeyframeDecision:
    is_keyframe: bool
    reason: str  # first, distance, rotation, parallax, tracking, interval, or "" (not a key frame)


class KeyframeSelector:
    """Decides, frame by frame, whether the frame becomes a key frame.

    Cheap criteria (time, travelled distance, rotation from the VIO pose) are checked
    first; the parallax criterion matches the left-image ORB features to those of the last
    key frame and measures their median displacement after removing the VIO rotation
    (infinite homography), in pixels of the left camera.
    """

    def __init__(self, rig: StereoRig, cfg: KeyframeConfig | None = None):
        self.cfg = cfg or KeyframeConfig()
        self.rig = rig
        self._T_body_cam = gtsam.Pose3(rig.T_body_cam0)
        self._focal_px = float(np.mean(rig.left.K[[0, 1], [0, 1]]))
        self._last_t_ns: int | None = None
        self._last_pose: gtsam.Pose3 | None = None
        self._last_px: np.ndarray | None = None
        self._last_desc: np.ndarray | None = None
        self._travelled_m = 0.0
        self._prev_pose: gtsam.Pose3 | None = None

    def motion_decision(self, t_ns: int, T_world_body: gtsam.Pose3) -> KeyframeDecision | None:
        """The decision from time and motion alone, or None when the parallax test must decide."""
        if self._prev_pose is not None:
            self._travelled_m += float(np.linalg.norm(self._prev_pose.between(T_world_body).translation()))
        self._prev_pose = T_world_body
        if self._last_pose is None:
            return KeyframeDecision(True, "first")
        dt_s = (t_ns - self._last_t_ns) * 1e-9
        if dt_s < self.cfg.min_interval_s:
            return KeyframeDecision(False, "")
        if dt_s >= self.cfg.max_interval_s:
            return KeyframeDecision(True, "interval")
        if self._travelled_m >= self.cfg.min_distance_m:
            return KeyframeDecision(True, "distance")
        _, angle = translation_rotation_distance(self._last_pose, T_world_body)
        if angle >= self.cfg.min_rotation_rad:
            return KeyframeDecision(True, "rotation")
        return None

    def parallax_decision(
        self, T_world_body: gtsam.Pose3, keypoints_px: np.ndarray, descriptors: np.ndarray
    ) -> KeyframeDecision:
        """Decide by median rotation-compensated parallax and by the share of features still matched."""
        if self._last_desc is None or len(self._last_desc) == 0:
            return KeyframeDecision(True, "tracking")
        m = ratio_matches(self._last_desc, descriptors, _PARALLAX_MAX_HAMMING, _PARALLAX_RATIO)
        if len(m) < self.cfg.min_tracked_ratio * len(self._last_desc):
            return KeyframeDecision(True, "tracking")
        # rotation of the left camera from the last key frame to now
        T_lastcam_cam = self._T_body_cam.inverse() * self._last_pose.between(T_world_body) * self._T_body_cam
        R_cam_lastcam = T_lastcam_cam.rotation().matrix().T
        x_last = self.rig.left.undistort_normalized(self._last_px[m[:, 0]])
        x_now = self.rig.left.undistort_normalized(keypoints_px[m[:, 1]])
        rays = np.hstack([x_last, np.ones((len(x_last), 1))]) @ R_cam_lastcam.T
        with np.errstate(divide="ignore", invalid="ignore"):
            x_pred = rays[:, :2] / rays[:, 2:3]
        parallax_px = self._focal_px * np.linalg.norm(x_now - x_pred, axis=1)
        parallax_px = parallax_px[np.isfinite(parallax_px)]
        if len(parallax_px) and float(np.median(parallax_px)) >= self.cfg.min_parallax_px:
            return KeyframeDecision(True, "parallax")
        return KeyframeDecision(False, "")

    def accept(
        self, t_ns: int, T_world_body: gtsam.Pose3, keypoints_px: np.ndarray, descriptors: np.ndarray
    ) -> None:
        """Record the frame just made a key frame."""
        self._last_t_ns = int(t_ns)
        self._last_pose = T_world_body
        self._last_px = keypoints_px
        self._last_desc = descriptors
        self._travelled_m = 0.0
