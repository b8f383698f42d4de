"""The distance-dependent window (the CSSC paper's distance gain): a window covers `window_m` on the
surface at the depth of that part of the image, so the frame is rescaled until `window_m` at that
depth spans the network's window. Depths are grouped into bands a factor `scale_step` apart; the
dense pass runs once per band and each window is kept in the band of its centre's depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deepinspect.config import DetectConfig


@dataclass
class ScaleBand:
    scale: float  # rescaled frame = original * scale
    mask: np.ndarray  # (H, W) bool: original pixels whose depth falls in this band


def window_px_at(depth_m: np.ndarray | float, focal_px: float, window_m: float) -> np.ndarray | float:
    """Side in pixels of `window_m` seen frontally at `depth_m` (pinhole)."""
    return focal_px * window_m / np.asarray(depth_m, dtype=np.float64)


def scale_for_depth(depth_m: np.ndarray | float, focal_px: float, window_m: float, net_window_px: int):
    """Frame scale at which `window_m` at `depth_m` spans `net_window_px` pixels."""
    return net_window_px / window_px_at(depth_m, focal_px, window_m)


def fill_depth(depth_m: np.ndarray | None, shape: tuple[int, int], standoff_m: float) -> np.ndarray:
    """A depth map without holes: unknown (0, NaN, inf) pixels take the median of the known ones, or
    the planned standoff when nothing is known; lightly smoothed so bands follow surfaces, not noise."""
    import cv2

    if depth_m is None:
        return np.full(shape, standoff_m, np.float32)
    d = np.asarray(depth_m, dtype=np.float32)
    if d.shape != tuple(shape):
        raise ValueError(f"depth map {d.shape} does not match the frame {shape}")
    ok = np.isfinite(d) & (d > 0)
    if not ok.any():
        return np.full(shape, standoff_m, np.float32)
    out = np.where(ok, d, np.float32(np.median(d[ok])))
    small = cv2.resize(out, (max(1, shape[1] // 8), max(1, shape[0] // 8)), interpolation=cv2.INTER_AREA)
    small = cv2.medianBlur(small, 3)
    return cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def scale_bands(
    depth_m: np.ndarray, focal_px: float, net_window_px: int, cfg: DetectConfig
) -> list[ScaleBand]:
    """The scale bands a frame needs (each with the pixels it serves), nearest depth first."""
    s = scale_for_depth(depth_m, focal_px, cfg.window_m, net_window_px)
    s = np.clip(s, cfg.min_scale, cfg.max_scale)
    step = np.log(cfg.scale_step)
    band = np.round(np.log(s) / step).astype(np.int64)
    out = []
    for b in np.unique(band):  # ascending scale: nearest surfaces first
        out.append(ScaleBand(float(np.exp(b * step)), band == b))
    return out
