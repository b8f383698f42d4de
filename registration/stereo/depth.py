"""Disparity to depth and 3D points in the left camera frame.

`StereoDepthEstimator.compute(left, right)` takes the original (distorted) images
and returns a `StereoDepth` on the rectified grid; `StereoDepth.on_left_image()`
resamples it onto the original left image's pixels, the grid detections and
ground-truth depth use. Depth is z along the optical axis of the frame named.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from flightlog import CameraCalibration
from registration.stereo.config import StereoConfig
from registration.stereo.matcher import SgbmMatcher, match
from registration.stereo.rectify import StereoRectifier

# Linear interpolation of disparity onto the left image is used only where the four
# neighbours agree to within this (px); elsewhere (edges of objects) the nearest pixel.
_MAX_INTERP_SPREAD_PX = 1.0


@dataclass
class LeftImageDepth:
    """Stereo depth resampled onto the original (distorted) left image grid (H, W)."""

    depth_m: np.ndarray  # z in the left camera frame, float32, NaN where invalid
    p_in_left_m: np.ndarray  # (H, W, 3) float32 points in the left camera frame, NaN where invalid
    disparity_px: np.ndarray  # rectified disparity at the pixel, NaN where invalid
    confidence: np.ndarray  # [0, 1], 0 where invalid

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.depth_m)


@dataclass
class StereoDepth:
    """Disparity and confidence of one stereo pair on the rectified left grid."""

    rectifier: StereoRectifier
    disparity_px: np.ndarray  # (H, W) float32, NaN where invalid
    confidence: np.ndarray  # (H, W) float32 in [0, 1]
    left_rect: np.ndarray  # (H, W) uint8 rectified left image (for colours and features)

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.disparity_px)

    @cached_property
    def depth_m(self) -> np.ndarray:
        """z in the rectified left frame (float32 m), NaN where invalid."""
        with np.errstate(divide="ignore", invalid="ignore"):
            z = self.rectifier.f_px * self.rectifier.baseline_m / self.disparity_px
        z[~(self.disparity_px > 0)] = np.nan
        return z.astype(np.float32)

    def point_map_in_rect_m(self) -> np.ndarray:
        """(H, W, 3) points in the rectified left frame, NaN where invalid."""
        h, w = self.disparity_px.shape
        u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        return self.rectifier.rays_in_rect(u, v) * self.depth_m[..., None]

    def point_map_in_left_m(self) -> np.ndarray:
        """(H, W, 3) points in the original left camera frame, NaN where invalid (rectified grid)."""
        return (self.point_map_in_rect_m() @ self.rectifier.R_left_rect.T).astype(np.float32)

    def points_in_left_m(self, min_confidence: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Valid points (N, 3) in the left camera frame and their gray values (N,) uint8."""
        keep = self.valid & (self.confidence >= min_confidence)
        return self.point_map_in_left_m()[keep].astype(np.float64), self.left_rect[keep]

    def on_left_image(self) -> LeftImageDepth:
        """Depth, points and confidence at the pixels of the original left image."""
        rect = self.rectifier
        map_u, map_v = rect.rectified_coords_of_left_pixels()
        disp = np.nan_to_num(self.disparity_px, nan=-1.0)
        nearest = cv2.remap(disp, map_u, map_v, cv2.INTER_NEAREST, borderValue=-1.0)
        linear = cv2.remap(disp, map_u, map_v, cv2.INTER_LINEAR, borderValue=-1.0)
        lo = cv2.erode(disp, np.ones((2, 2), np.uint8), anchor=(0, 0))
        hi = cv2.dilate(disp, np.ones((2, 2), np.uint8), anchor=(0, 0))
        spread = cv2.remap(hi - lo, np.floor(map_u), np.floor(map_v), cv2.INTER_NEAREST, borderValue=np.inf)
        lo_at = cv2.remap(lo, np.floor(map_u), np.floor(map_v), cv2.INTER_NEAREST, borderValue=-1.0)
        smooth = (lo_at > 0) & (spread <= _MAX_INTERP_SPREAD_PX)
        d = np.where(smooth, linear, nearest).astype(np.float32)
        d[d <= 0] = np.nan
        conf = cv2.remap(self.confidence, map_u, map_v, cv2.INTER_NEAREST, borderValue=0.0)
        conf[~np.isfinite(d)] = 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            z_rect = rect.f_px * rect.baseline_m / d
        p_in_rect = rect.rays_in_rect(map_u, map_v) * z_rect[..., None]
        p_in_left = (p_in_rect @ rect.R_left_rect.T).astype(np.float32)
        return LeftImageDepth(p_in_left[..., 2].copy(), p_in_left, d, conf.astype(np.float32))


class StereoDepthEstimator:
    """Rectify, match (SGBM + left-right check) and triangulate a calibrated stereo pair."""

    def __init__(self, cam0: CameraCalibration, cam1: CameraCalibration, config: StereoConfig | None = None):
        self.cfg = config or StereoConfig()
        self.rectifier = StereoRectifier.from_calibrations(cam0, cam1, self.cfg.rectify_alpha)
        self.matcher = SgbmMatcher(self.cfg.sgbm)

    @classmethod
    def for_min_depth(
        cls,
        cam0: CameraCalibration,
        cam1: CameraCalibration,
        min_depth_m: float,
        config: StereoConfig | None = None,
    ) -> StereoDepthEstimator:
        """An estimator whose disparity range reaches down to `min_depth_m`."""
        est = cls(cam0, cam1, config)
        rect = est.rectifier
        est.cfg = est.cfg.for_min_depth(min_depth_m, rect.f_px, rect.baseline_m)
        est.matcher = SgbmMatcher(est.cfg.sgbm)
        return est

    @property
    def depth_range_m(self) -> tuple[float, float]:
        """(nearest, farthest) depth the disparity range covers (farthest at 1 px)."""
        s = self.cfg.sgbm
        fb = self.rectifier.f_px * self.rectifier.baseline_m
        return fb / (s.min_disparity_px + s.num_disparities_px - 1), fb / max(s.min_disparity_px, 1)

    def compute(self, left: np.ndarray, right: np.ndarray) -> StereoDepth:
        """Depth of an original (distorted) 8-bit gray image pair."""
        left_rect, right_rect = self.rectifier.rectify(left, right)
        disp, conf = match(left_rect, right_rect, self.matcher, self.cfg.confidence)
        if np.isfinite(self.cfg.max_depth_m):
            too_far = disp < self.rectifier.disparity_for_depth(self.cfg.max_depth_m)
            disp[too_far] = np.nan
            conf[too_far] = 0.0
        return StereoDepth(self.rectifier, disp, conf, left_rect)
