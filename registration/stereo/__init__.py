"""Stereo depth for registration: rectification of a calibrated pair, OpenCV SGBM with a
left-right check and a per-pixel confidence, disparity to depth and to 3D points in the
left camera frame (on the rectified grid or resampled onto the original left image).

    est = StereoDepthEstimator(log.camera("cam0"), log.camera("cam1"))
    depth = est.compute(left, right)          # StereoDepth (rectified grid)
    on_left = depth.on_left_image()           # LeftImageDepth: depth_m, p_in_left_m, confidence
"""

from registration.stereo.config import ConfidenceConfig, SgbmConfig, StereoConfig
from registration.stereo.depth import LeftImageDepth, StereoDepth, StereoDepthEstimator
from registration.stereo.matcher import SgbmMatcher, texture_strength
from registration.stereo.rectify import StereoRectifier, T_cam1_cam0_from

__all__ = [
    "ConfidenceConfig",
    "LeftImageDepth",
    "SgbmConfig",
    "SgbmMatcher",
    "StereoConfig",
    "StereoDepth",
    "StereoDepthEstimator",
    "StereoRectifier",
    "T_cam1_cam0_from",
    "texture_strength",
]
