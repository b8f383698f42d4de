"""Dense disparity of a rectified pair: OpenCV SGBM, a left-right consistency check and a
per-pixel confidence."""

from __future__ import annotations

import cv2
import numpy as np

from registration.stereo.config import ConfidenceConfig, SgbmConfig

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}


def _check_pair(left: np.ndarray, right: np.ndarray) -> None:
    if left.shape != right.shape:
        raise ValueError(f"rectified images differ in size: {left.shape} and {right.shape}")
    if left.ndim != 2 or left.dtype != np.uint8:
        raise ValueError(f"expected 8-bit gray images, got {left.dtype} with shape {left.shape}")


class SgbmMatcher:
    """Disparity in pixels (float32, NaN where SGBM found no match)."""

    def __init__(self, cfg: SgbmConfig | None = None):
        self.cfg = cfg or SgbmConfig()
        c = self.cfg
        area = c.block_size_px * c.block_size_px
        self._sgbm = cv2.StereoSGBM_create(
            minDisparity=c.min_disparity_px,
            numDisparities=c.num_disparities_px,
            blockSize=c.block_size_px,
            P1=c.p1_factor * area,
            P2=c.p2_factor * area,
            disp12MaxDiff=-1,  # the left-right check is done here, with sub-pixel disparities
            preFilterCap=c.pre_filter_cap,
            uniquenessRatio=c.uniqueness_ratio_pct,
            speckleWindowSize=c.speckle_window_px,
            speckleRange=c.speckle_range_px,
            mode=_MODES[c.mode],
        )

    def _compute(self, left: np.ndarray, right: np.ndarray, full_width: bool) -> np.ndarray:
        """Disparity of `left`'s pixels; `full_width`: its first min + num columns too, by padding
        (pixels whose match would fall outside `right` stay NaN)."""
        pad = self.cfg.min_disparity_px + self.cfg.num_disparities_px if full_width else 0
        if pad > 0:
            left = cv2.copyMakeBorder(left, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
            right = cv2.copyMakeBorder(right, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        raw = self._sgbm.compute(left, right)[:, pad:]  # int16, disparity * 16
        disp = raw.astype(np.float32) / 16.0
        disp[raw < self.cfg.min_disparity_px * 16] = np.nan
        if pad > 0:  # the match would lie in the padding, outside the other image
            disp[np.arange(disp.shape[1], dtype=np.float32)[None, :] < disp] = np.nan
        return disp

    def left_disparity(self, left_rect: np.ndarray, right_rect: np.ndarray) -> np.ndarray:
        _check_pair(left_rect, right_rect)
        return self._compute(left_rect, right_rect, self.cfg.match_left_edge)

    def right_disparity(self, left_rect: np.ndarray, right_rect: np.ndarray) -> np.ndarray:
        """Disparity of the right image's pixels (match at x + d in the left), by matching mirrored images."""
        _check_pair(left_rect, right_rect)
        mirrored = self._compute(
            right_rect[:, ::-1].copy(), left_rect[:, ::-1].copy(), self.cfg.full_width_lr_check
        )
        return mirrored[:, ::-1].copy()


def left_right_difference(disp_left: np.ndarray, disp_right: np.ndarray) -> np.ndarray:
    """|d_left(x) - d_right(x - d_left(x))| per left pixel (NaN where either is missing)."""
    h, w = disp_left.shape
    x = np.arange(w, dtype=np.float32)[None, :]
    x_right = np.rint(x - disp_left)
    inside = np.isfinite(x_right) & (x_right >= 0) & (x_right < w)
    xr = np.where(inside, x_right, 0).astype(np.intp)
    rows = np.arange(h)[:, None]
    matched = disp_right[rows, xr]
    diff = np.abs(disp_left - matched)
    diff[~inside] = np.nan
    return diff


def texture_strength(image: np.ndarray, block_size_px: int) -> np.ndarray:
    """Mean |dI/dx| (intensity levels per pixel) over a block, the signal horizontal matching needs."""
    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    return cv2.blur(np.abs(gx), (block_size_px, block_size_px))


def confidence_map(
    left_rect: np.ndarray,
    disp_left: np.ndarray,
    lr_diff: np.ndarray | None,
    cfg: ConfidenceConfig,
    block_size_px: int,
) -> np.ndarray:
    """Confidence in [0, 1]: left-right agreement x texture; 0 where the disparity is invalid."""
    tex = texture_strength(left_rect, block_size_px)
    conf = 1.0 - np.exp(-tex / cfg.texture_scale)
    if lr_diff is not None:
        lr = np.exp(-0.5 * (np.nan_to_num(lr_diff, nan=np.inf) / cfg.lr_sigma_px) ** 2)
        conf = conf * lr
    conf[~np.isfinite(disp_left)] = 0.0
    return conf.astype(np.float32)


def match(
    left_rect: np.ndarray,
    right_rect: np.ndarray,
    matcher: SgbmMatcher,
    cfg: ConfidenceConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """(disparity px, confidence) of the left rectified image; NaN / 0 where rejected."""
    disp = matcher.left_disparity(left_rect, right_rect)
    lr_diff = None
    if cfg.lr_check:
        lr_diff = left_right_difference(disp, matcher.right_disparity(left_rect, right_rect))
        disp[~(lr_diff <= cfg.lr_max_diff_px)] = np.nan
    conf = confidence_map(left_rect, disp, lr_diff, cfg, matcher.cfg.block_size_px)
    if cfg.min_confidence > 0:
        disp[conf < cfg.min_confidence] = np.nan
        conf[~np.isfinite(disp)] = 0.0
    return disp, conf
