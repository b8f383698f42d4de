"""Depth for the distance-dependent window: the log's ground-truth depth (simulated logs), stereo
depth from cam0/cam1 (OpenCV rectification + semi-global matching), or the planned standoff.

The stereo depth here only sets window sizes, so it is coarse (a 4 px grid, holes filled later);
registration/ computes the metric point cloud.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flightlog import CameraCalibration, FlightLog


@dataclass
class StereoDepth:
    """Depth (m) of cam0 pixels from a rectified cam0/cam1 pair."""

    cam0: CameraCalibration
    cam1: CameraCalibration
    num_disparities: int = 96
    block_size: int = 7
    grid_px: int = 4

    @cached_property
    def _rect(self):
        import cv2

        T_cam1_cam0 = np.linalg.inv(self.cam1.T_body_cam) @ self.cam0.T_body_cam
        R, t = np.ascontiguousarray(T_cam1_cam0[:3, :3]), np.ascontiguousarray(T_cam1_cam0[:3, 3:4])
        size = (self.cam0.width, self.cam0.height)
        R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(
            self.cam0.K, self.cam0.dist, self.cam1.K, self.cam1.dist, size, R, t, alpha=0
        )
        m0 = cv2.initUndistortRectifyMap(self.cam0.K, self.cam0.dist, R1, P1, size, cv2.CV_32FC1)
        m1 = cv2.initUndistortRectifyMap(self.cam1.K, self.cam1.dist, R2, P2, size, cv2.CV_32FC1)
        # where each original cam0 pixel (on a coarse grid) lands in the rectified image
        g = self.grid_px
        ys, xs = np.mgrid[0 : self.cam0.height : g, 0 : self.cam0.width : g]
        pts = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)
        rect = cv2.undistortPoints(pts.reshape(-1, 1, 2), self.cam0.K, self.cam0.dist, R=R1, P=P1).reshape(
            -1, 2
        )
        baseline_m = float(np.linalg.norm(t))
        return m0, m1, P1[0, 0], baseline_m, rect, xs.shape

    def depth_m(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """(H, W) float32 depth of the original cam0 pixels, 0 where unknown."""
        import cv2

        m0, m1, f_rect, baseline_m, rect, grid_shape = self._rect
        l_r = cv2.remap(left, m0[0], m0[1], cv2.INTER_LINEAR)
        r_r = cv2.remap(right, m1[0], m1[1], cv2.INTER_LINEAR)
        sgbm = cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=self.num_disparities,
            blockSize=self.block_size,
            P1=8 * self.block_size**2,
            P2=32 * self.block_size**2,
            uniquenessRatio=10,
            speckleWindowSize=100,
            speckleRange=2,
            mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        )
        disp = sgbm.compute(l_r, r_r).astype(np.float32) / 16.0
        xi = np.clip(np.round(rect[:, 0]).astype(int), 0, disp.shape[1] - 1)
        yi = np.clip(np.round(rect[:, 1]).astype(int), 0, disp.shape[0] - 1)
        d = disp[yi, xi]
        z = np.where(d > 0.5, f_rect * baseline_m / np.maximum(d, 1e-6), 0.0).astype(np.float32)
        z = z.reshape(grid_shape)
        return cv2.resize(z, (left.shape[1], left.shape[0]), interpolation=cv2.INTER_NEAREST)


def depth_source(log: FlightLog, mode: str, camera: str = "cam0"):
    """A function t_ns -> depth map (or None) for `mode` (auto: stereo, else ground truth, else none)."""
    has_stereo = camera == "cam0" and "cam1" in log.camera_names
    has_gt = log.depth_stream(camera) is not None
    if mode == "auto":
        mode = "stereo" if has_stereo else ("groundtruth" if has_gt else "standoff")
    if mode == "groundtruth":
        if not has_gt:
            raise ValueError(f"{log.root}: no ground-truth depth ({camera}); use --depth stereo or standoff")
        return "groundtruth", lambda t_ns, image=None: log.read_depth_m(camera, t_ns)
    if mode == "stereo":
        if not has_stereo:
            raise ValueError(f"{log.root}: stereo depth needs cam0 and cam1")
        stereo = StereoDepth(log.camera("cam0"), log.camera("cam1"))
        right = log.images("cam1")

        def from_stereo(t_ns: int, image: np.ndarray | None = None) -> np.ndarray | None:
            j = right.index_of(t_ns, 1_000_000)
            if j is None or image is None:
                return None
            return stereo.depth_m(image, right.read(j))

        return "stereo", from_stereo
    return "standoff", lambda t_ns, image=None: None
