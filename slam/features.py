"""ORB features of a stereo key frame and their 3D positions by stereo triangulation (OpenCV).

Images are the raw (distorted) EuRoC images; keypoints are undistorted to normalised
coordinates with the calibration, stereo matches are checked against the epipolar
geometry of the calibrated pair, and triangulated in the left camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from flightlog import CameraCalibration
from slam.config import FeatureConfig


@dataclass
class StereoRig:
    """A calibrated stereo pair: cam0 (left, reference) and cam1."""

    left: CameraCalibration
    right: CameraCalibration

    @property
    def T_body_cam0(self) -> np.ndarray:
        return np.asarray(self.left.T_body_cam, dtype=np.float64)

    @property
    def T_cam1_cam0(self) -> np.ndarray:
        return np.linalg.inv(np.asarray(self.right.T_body_cam)) @ self.T_body_cam0

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.T_cam1_cam0[:3, 3]))


@dataclass
class FrameFeatures:
    """ORB features of the left image; `p_in_cam0` is NaN where stereo gave no 3D point."""

    keypoints_px: np.ndarray  # (N, 2) distorted pixel coordinates in cam0
    descriptors: np.ndarray  # (N, 32) uint8
    p_in_cam0: np.ndarray  # (N, 3) m, left camera frame

    def __len__(self) -> int:
        return len(self.keypoints_px)

    @property
    def has_depth(self) -> np.ndarray:
        return np.isfinite(self.p_in_cam0[:, 0])


class OrbExtractor:
    """ORB keypoints and descriptors (OpenCV) with the configured pyramid."""

    def __init__(self, cfg: FeatureConfig | None = None):
        self.cfg = cfg or FeatureConfig()
        self._orb = cv2.ORB_create(
            nfeatures=self.cfg.n_features,
            scaleFactor=self.cfg.scale_factor,
            nlevels=self.cfg.n_levels,
            fastThreshold=self.cfg.fast_threshold,
        )

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) float64 pixel coordinates and (N, 32) uint8 descriptors."""
        if image is None or image.ndim != 2 or image.dtype != np.uint8:
            raise ValueError("ORB needs an 8-bit grayscale image")
        kps, desc = self._orb.detectAndCompute(image, None)
        if desc is None or not kps:
            return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
        return np.array([k.pt for k in kps], dtype=np.float64), desc


def ratio_matches(desc_a: np.ndarray, desc_b: np.ndarray, max_hamming: int, ratio: float) -> np.ndarray:
    """(M, 2) index pairs a->b passing Lowe's ratio test and a Hamming bound, one-to-one."""
    if len(desc_a) == 0 or len(desc_b) < 2:
        return np.zeros((0, 2), np.int64)
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    pairs = []
    for m in matcher.knnMatch(desc_a, desc_b, k=2):
        if len(m) < 2:
            continue
        best, second = m
        if best.distance <= max_hamming and best.distance < ratio * second.distance:
            pairs.append((best.queryIdx, best.trainIdx, best.distance))
    if not pairs:
        return np.zeros((0, 2), np.int64)
    arr = np.array(pairs)
    arr = arr[np.argsort(arr[:, 2], kind="stable")]
    _, first = np.unique(arr[:, 1], return_index=True)  # keep the best match per b
    return arr[np.sort(first), :2].astype(np.int64)


class StereoFeatureExtractor:
    """ORB in both images, ratio-tested matches, epipolar check, triangulation in cam0."""

    def __init__(self, rig: StereoRig, cfg: FeatureConfig | None = None):
        self.rig = rig
        self.cfg = cfg or FeatureConfig()
        self.orb = OrbExtractor(self.cfg)
        T = rig.T_cam1_cam0
        self._P0 = np.hstack([np.eye(3), np.zeros((3, 1))])
        self._P1 = T[:3, :]

    def extract(
        self,
        left: np.ndarray,
        right: np.ndarray | None,
        left_orb: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> FrameFeatures:
        """Features of a stereo frame; `left_orb` reuses ORB already detected in the left image."""
        kp_l, desc_l = left_orb if left_orb is not None else self.orb.detect(left)
        p_cam0 = np.full((len(kp_l), 3), np.nan)
        if right is not None and len(kp_l):
            kp_r, desc_r = self.orb.detect(right)
            p_cam0 = self._triangulate(kp_l, desc_l, kp_r, desc_r)
        return FrameFeatures(kp_l, desc_l, p_cam0)

    def _triangulate(self, kp_l, desc_l, kp_r, desc_r) -> np.ndarray:
        out = np.full((len(kp_l), 3), np.nan)
        m = ratio_matches(desc_l, desc_r, self.cfg.stereo_max_hamming, self.cfg.stereo_ratio)
        if len(m) == 0:
            return out
        x_l = self.rig.left.undistort_normalized(kp_l[m[:, 0]])
        x_r = self.rig.right.undistort_normalized(kp_r[m[:, 1]])
        X_h = cv2.triangulatePoints(self._P0, self._P1, x_l.T, x_r.T)
        with np.errstate(invalid="ignore", divide="ignore"):
            X = (X_h[:3] / X_h[3]).T  # (M, 3) in cam0
        T = self.rig.T_cam1_cam0
        X_r = X @ T[:3, :3].T + T[:3, 3]
        ok = np.isfinite(X).all(axis=1) & (X[:, 2] > self.cfg.min_depth_m) & (X[:, 2] < self.cfg.max_depth_m)
        ok &= X_r[:, 2] > self.cfg.min_depth_m
        if not ok.any():
            return out
        err_l = np.linalg.norm(self.rig.left.project(X[ok]) - kp_l[m[ok, 0]], axis=1)
        err_r = np.linalg.norm(self.rig.right.project(X_r[ok]) - kp_r[m[ok, 1]], axis=1)
        good = np.zeros(len(m), bool)
        good[np.flatnonzero(ok)] = (err_l < self.cfg.stereo_max_reproj_px) & (
            err_r < self.cfg.stereo_max_reproj_px
        )
        out[m[good, 0]] = X[good]
        return out
