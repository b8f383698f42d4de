"""Stereo rectification of a calibrated pair (two flightlog CameraCalibrations).

Frames: `left` / `right` are the original camera frames (OpenCV, as in
sensor.yaml); `rect` is the rectified left camera frame, the frame SGBM's
disparity lives in. `R_left_rect` rotates rectified-left coordinates into the
original left camera frame (p_in_left = R_left_rect @ p_in_rect).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from flightlog import CameraCalibration


def T_cam1_cam0_from(cam0: CameraCalibration, cam1: CameraCalibration) -> np.ndarray:
    """Left-to-right transform (p_cam1 = T @ p_cam0) from the two T_body_cam of sensor.yaml."""
    return np.linalg.inv(np.asarray(cam1.T_body_cam)) @ np.asarray(cam0.T_body_cam)


@dataclass
class StereoRectifier:
    """Rectification maps and the rectified pinhole model of a stereo pair."""

    cam0: CameraCalibration
    cam1: CameraCalibration
    R_rect_left: np.ndarray  # (3, 3) R1 of cv2.stereoRectify: left -> rectified left
    R_rect_right: np.ndarray  # (3, 3) R2: right -> rectified right
    P_left: np.ndarray  # (3, 4) rectified projection of the left camera
    P_right: np.ndarray  # (3, 4) rectified projection of the right camera (P[0, 3] = -f * baseline)
    Q: np.ndarray  # (4, 4) disparity-to-depth matrix
    size: tuple[int, int]  # rectified image size (width, height)
    _maps: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)
    _left_lookup: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    @classmethod
    def from_calibrations(
        cls, cam0: CameraCalibration, cam1: CameraCalibration, alpha: float = 0.0
    ) -> StereoRectifier:
        """Rectify the pair; alpha 0 keeps only valid pixels, 1 all of the views (cv2.stereoRectify)."""
        if cam0.resolution != cam1.resolution:
            raise ValueError(
                f"stereo cameras must share a resolution, got {cam0.resolution} and {cam1.resolution}"
            )
        T = T_cam1_cam0_from(cam0, cam1)
        size = (cam0.width, cam0.height)
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            cam0.K,
            cam0.dist,
            cam1.K,
            cam1.dist,
            size,
            T[:3, :3],
            T[:3, 3].reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY,
            alpha=alpha,
        )
        if P2[0, 3] >= 0:
            raise ValueError(
                "cam1 is not to the right of cam0 (rectified baseline is not along +x); swap the cameras"
            )
        return cls(cam0, cam1, R1, R2, P1, P2, Q, size)

    # ------------------------------------------------------------ geometry
    @property
    def f_px(self) -> float:
        return float(self.P_left[0, 0])

    @property
    def c_px(self) -> tuple[float, float]:
        return float(self.P_left[0, 2]), float(self.P_left[1, 2])

    @property
    def baseline_m(self) -> float:
        return float(-self.P_right[0, 3] / self.P_right[0, 0])

    @property
    def K_rect(self) -> np.ndarray:
        return self.P_left[:, :3].copy()

    @property
    def R_left_rect(self) -> np.ndarray:
        return self.R_rect_left.T

    def disparity_for_depth(self, depth_m: float) -> float:
        return self.f_px * self.baseline_m / depth_m

    # -------------------------------------------------------------- images
    def _map(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        if side not in self._maps:
            cam, R, P = (
                (self.cam0, self.R_rect_left, self.P_left)
                if side == "left"
                else (self.cam1, self.R_rect_right, self.P_right)
            )
            self._maps[side] = cv2.initUndistortRectifyMap(cam.K, cam.dist, R, P, self.size, cv2.CV_16SC2)
        return self._maps[side]

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both images rectified (rows of the two images see the same epipolar plane)."""
        for name, img, cam in (("left", left, self.cam0), ("right", right, self.cam1)):
            if img.shape[:2] != (cam.height, cam.width):
                raise ValueError(
                    f"{name} image is {img.shape[1]}x{img.shape[0]}, calibration says "
                    f"{cam.width}x{cam.height}"
                )
        out = []
        for side, img in (("left", left), ("right", right)):
            m1, m2 = self._map(side)
            out.append(cv2.remap(img, m1, m2, cv2.INTER_LINEAR))
        return out[0], out[1]

    def left_coords_of_rectified_pixels(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) float32 maps: where each rectified pixel comes from in the original left image."""
        key = "left_float"
        if key not in self._maps:
            self._maps[key] = cv2.initUndistortRectifyMap(
                self.cam0.K, self.cam0.dist, self.R_rect_left, self.P_left, self.size, cv2.CV_32FC1
            )
        return self._maps[key]

    def rectified_coords_of_left_pixels(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) float32 maps: where each pixel of the original left image lands in the rectified image."""
        if self._left_lookup is None:
            h, w = self.cam0.height, self.cam0.width
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            px = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
            rect = cv2.undistortPoints(px, self.cam0.K, self.cam0.dist, R=self.R_rect_left, P=self.P_left)
            rect = rect.reshape(h, w, 2).astype(np.float32)
            self._left_lookup = (np.ascontiguousarray(rect[..., 0]), np.ascontiguousarray(rect[..., 1]))
        return self._left_lookup

    def rays_in_rect(self, u_rect: np.ndarray, v_rect: np.ndarray) -> np.ndarray:
        """(..., 3) rays (z = 1) in the rectified left frame through rectified pixels."""
        cx, cy = self.c_px
        f = self.f_px
        return np.stack([(u_rect - cx) / f, (v_rect - cy) / f, np.ones_like(u_rect)], axis=-1)
