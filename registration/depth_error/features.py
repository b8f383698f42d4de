"""Per-pixel features of a stereo depth measurement on the original left image grid.

Every feature comes from the measurement and the image (the surface normal for the
incidence angle is estimated from the stereo points themselves), so the same
function serves training and correction.
"""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from flightlog import CameraCalibration
from registration.depth_error.config import FeatureConfig
from registration.stereo import LeftImageDepth


def local_mean(values: np.ndarray, valid: np.ndarray, window_px: int) -> np.ndarray:
    """Box mean of `values` over the `valid` pixels of each window (NaN where fewer than half are)."""
    if window_px <= 1:
        return np.where(valid, values, np.nan).astype(np.float32)
    return _normalised_blur(np.nan_to_num(values), valid, window_px)


def _normalised_blur(values: np.ndarray, valid: np.ndarray, window_px: int) -> np.ndarray:
    """Box mean of `values` over valid pixels only (NaN where under half the window is valid)."""
    k = (window_px, window_px)
    weight = cv2.blur(valid.astype(np.float32), k)
    out = cv2.blur(np.where(valid[..., None] if values.ndim == 3 else valid, values, 0).astype(np.float32), k)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = out / (weight[..., None] if values.ndim == 3 else weight)
    out[weight < 0.5] = np.nan
    return out


def incidence_angle_rad(p_in_left_m: np.ndarray, valid: np.ndarray, window_px: int) -> np.ndarray:
    """Angle between each pixel's viewing ray and the surface normal, from the point map."""
    pts = _normalised_blur(np.nan_to_num(p_in_left_m), valid, window_px)
    k = max(1, window_px // 2)
    du = np.full_like(pts, np.nan)
    dv = np.full_like(pts, np.nan)
    du[:, k:-k] = pts[:, 2 * k :] - pts[:, : -2 * k]
    dv[k:-k, :] = pts[2 * k :, :] - pts[: -2 * k, :]
    normal = np.cross(du, dv)
    with np.errstate(invalid="ignore", divide="ignore"):
        normal /= np.linalg.norm(normal, axis=2, keepdims=True)
        ray = pts / np.linalg.norm(pts, axis=2, keepdims=True)
        cos = np.abs(np.sum(normal * ray, axis=2))
    return np.arccos(np.clip(cos, 0.0, 1.0)).astype(np.float32)


def disparity_slope(disparity_px: np.ndarray, valid: np.ndarray, window_px: int, axis: str) -> np.ndarray:
    """d disparity / du (axis "u") or / dv ("v") of the smoothed disparity (px per px)."""
    smooth = _normalised_blur(np.nan_to_num(disparity_px), valid, window_px)
    k = max(1, window_px // 2)
    out = np.full_like(smooth, np.nan)
    if axis == "u":
        out[:, k:-k] = (smooth[:, 2 * k :] - smooth[:, : -2 * k]) / (2 * k)
    else:
        out[k:-k, :] = (smooth[2 * k :, :] - smooth[: -2 * k, :]) / (2 * k)
    return out


def feature_maps(
    depth: LeftImageDepth,
    left: np.ndarray,
    cam0: CameraCalibration,
    cfg: FeatureConfig,
    scalars: Mapping[str, float] | None = None,
    names: tuple[str, ...] | None = None,
) -> dict[str, np.ndarray]:
    """(H, W) float32 map per feature name (`names`, default all configured); NaN where undefined.
    Depth, disparity (and its phase) and confidence are local means over `cfg.window_px`."""
    names = names or (*cfg.pixel_features, *cfg.frame_scalars)
    h, w = left.shape
    valid = depth.valid
    disparity = local_mean(depth.disparity_px, valid, cfg.window_px)
    out: dict[str, np.ndarray] = {}
    u = (np.arange(w, dtype=np.float32) - cam0.intrinsics[2]) / w
    v = (np.arange(h, dtype=np.float32) - cam0.intrinsics[3]) / h
    uu, vv = np.meshgrid(u, v)
    for name in names:
        if name == "depth_m":
            out[name] = local_mean(depth.depth_m, valid, cfg.window_px)
        elif name == "disparity_px":
            out[name] = disparity
        elif name == "disparity_phase_sin":
            out[name] = np.sin(2 * np.pi * disparity).astype(np.float32)
        elif name == "disparity_phase_cos":
            out[name] = np.cos(2 * np.pi * disparity).astype(np.float32)
        elif name == "incidence_rad":
            out[name] = incidence_angle_rad(depth.p_in_left_m, valid, cfg.normal_window_px)
        elif name in ("disparity_slope_u", "disparity_slope_v"):
            out[name] = disparity_slope(depth.disparity_px, valid, cfg.normal_window_px, name[-1])
        elif name == "u_norm":
            out[name] = uu
        elif name == "v_norm":
            out[name] = vv
        elif name == "radius_norm":
            out[name] = np.sqrt(uu**2 + vv**2)
        elif name == "texture":
            gx = cv2.Sobel(left, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
            gy = cv2.Sobel(left, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
            k = (cfg.texture_window_px, cfg.texture_window_px)
            out[name] = cv2.blur(np.sqrt(gx * gx + gy * gy), k)
        elif name == "intensity":
            k = (cfg.intensity_window_px, cfg.intensity_window_px)
            out[name] = cv2.blur(left.astype(np.float32), k) / 255.0
        elif name == "confidence":
            out[name] = local_mean(depth.confidence, valid, cfg.window_px)
        elif scalars is not None and name in scalars:
            out[name] = np.full((h, w), float(scalars[name]), np.float32)
        else:
            raise KeyError(f"feature '{name}' is not a pixel feature and the frame has no such scalar")
    return out


def stack(maps: Mapping[str, np.ndarray], names: tuple[str, ...], mask: np.ndarray) -> np.ndarray:
    """(N, F) float64 rows of the features at the pixels of `mask`."""
    return np.stack([maps[n][mask] for n in names], axis=1).astype(np.float64)
