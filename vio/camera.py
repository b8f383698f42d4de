"""The calibrated stereo head: undistortion, distortion and the epipolar geometry.

Normalised image coordinates are the undistorted (x/z, y/z) of a point in the
OpenCV camera frame; the filter works in them. `T_imu_cam0` maps cam0 points into
the IMU frame (EuRoC's T_BS when the IMU is the body, composed with imu0's T_BS
otherwise); `T_cam1_cam0` maps cam0 points into cam1.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from flightlog import CameraCalibration, ImuCalibration

# OpenCV's default 5 iterations leave up to 0.05 px error at the corners of EuRoC's lens.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10)


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix [v]x of a 3-vector."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def invert_pose(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


@dataclass
class PinholeCamera:
    """One pinhole camera with radial-tangential distortion (OpenCV model)."""

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    @classmethod
    def from_calibration(cls, cal: CameraCalibration) -> PinholeCamera:
        return cls(cal.K.copy(), cal.dist.copy(), cal.width, cal.height)

    @property
    def focal_px(self) -> float:
        return float(0.5 * (self.K[0, 0] + self.K[1, 1]))

    def undistort(self, px: np.ndarray) -> np.ndarray:
        """Normalised coordinates (N, 2) of distorted pixels (N, 2)."""
        px = np.asarray(px, dtype=np.float64).reshape(-1, 1, 2)
        if len(px) == 0:
            return np.zeros((0, 2))
        if not np.any(self.dist):
            return ((px.reshape(-1, 2) - self.K[:2, 2]) / np.diag(self.K)[:2]).reshape(-1, 2)
        return cv2.undistortPoints(px, self.K, self.dist, criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) of normalised coordinates (N, 2)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if len(xy) == 0:
            return np.zeros((0, 2))
        pts = np.hstack([xy, np.ones((len(xy), 1))])
        px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.dist)
        return px.reshape(-1, 2)

    def inside(self, px: np.ndarray, border_px: float = 0.0) -> np.ndarray:
        px = np.asarray(px).reshape(-1, 2)
        return (
            (px[:, 0] >= border_px)
            & (px[:, 1] >= border_px)
            & (px[:, 0] < self.width - 1 - border_px)
            & (px[:, 1] < self.height - 1 - border_px)
            & np.all(np.isfinite(px), axis=1)
        )


@dataclass
class StereoRig:
    """The stereo pair and its IMU: intrinsics, cam0-to-IMU and cam0-to-cam1 extrinsics."""

    cam0: PinholeCamera
    cam1: PinholeCamera
    T_imu_cam0: np.ndarray  # (4, 4) p_imu = T_imu_cam0 @ p_cam0
    T_cam1_cam0: np.ndarray  # (4, 4) p_cam1 = T_cam1_cam0 @ p_cam0
    rate_hz: float = 20.0

    @classmethod
    def from_calibration(
        cls, left: CameraCalibration, right: CameraCalibration, imu: ImuCalibration | None = None
    ) -> StereoRig:
        T_body_imu = np.asarray(imu.T_body_imu) if imu is not None else np.eye(4)
        T_imu_body = invert_pose(T_body_imu)
        T_imu_cam0 = T_imu_body @ np.asarray(left.T_body_cam)
        T_imu_cam1 = T_imu_body @ np.asarray(right.T_body_cam)
        T_cam1_cam0 = invert_pose(T_imu_cam1) @ T_imu_cam0
        return cls(
            PinholeCamera.from_calibration(left),
            PinholeCamera.from_calibration(right),
            T_imu_cam0,
            T_cam1_cam0,
            float(left.rate_hz),
        )

    @property
    def R_cam1_cam0(self) -> np.ndarray:
        return self.T_cam1_cam0[:3, :3]

    @property
    def p_cam0_in_cam1(self) -> np.ndarray:
        return self.T_cam1_cam0[:3, 3]

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.p_cam0_in_cam1))

    @property
    def essential_cam1_cam0(self) -> np.ndarray:
        """E with x1^T E x0 = 0 for normalised homogeneous points of cam0 (x0) and cam1 (x1)."""
        return skew(self.p_cam0_in_cam1) @ self.R_cam1_cam0

    def epipolar_distance(self, xy0: np.ndarray, xy1: np.ndarray) -> np.ndarray:
        """Distance (normalised units) of each cam1 point from the epipolar line of its cam0 point."""
        x0 = np.hstack([xy0, np.ones((len(xy0), 1))])
        x1 = np.hstack([xy1, np.ones((len(xy1), 1))])
        lines = x0 @ self.essential_cam1_cam0.T  # (N, 3): a x + b y + c = 0 in cam1
        num = np.abs(np.sum(lines * x1, axis=1))
        return num / np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-12)

    def stereo_depth(self, xy0: np.ndarray, xy1: np.ndarray) -> np.ndarray:
        """Depth (m, along cam0 z) of matched points by two-view least squares; NaN when degenerate."""
        n = len(xy0)
        if n == 0:
            return np.zeros(0)
        R, t = self.R_cam1_cam0, self.p_cam0_in_cam1
        b0 = np.hstack([xy0, np.ones((n, 1))])  # point = d * b0 in cam0
        b1 = np.hstack([xy1, np.ones((n, 1))])
        # d * (R b0) - s * b1 = -t, least squares in (d, s)
        a = b0 @ R.T
        A = np.stack([a, -b1], axis=2)  # (N, 3, 2)
        AtA = np.einsum("nij,nik->njk", A, A)
        Atb = np.einsum("nij,i->nj", A, -t)
        det = AtA[:, 0, 0] * AtA[:, 1, 1] - AtA[:, 0, 1] ** 2
        ok = np.abs(det) > 1e-12
        d = np.full(n, np.nan)
        d[ok] = (AtA[ok, 1, 1] * Atb[ok, 0] - AtA[ok, 0, 1] * Atb[ok, 1]) / det[ok]
        return d
