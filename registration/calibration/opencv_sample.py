"""Baseline: the procedure of OpenCV's stereo_calib sample (samples/cpp/stereo_calib.cpp), step
for step: classic detector (ADAPTIVE_THRESH | NORMALIZE_IMAGE, retried on the image enlarged 2x),
cornerSubPix 11x11 (30 iterations, eps 0.01), initCameraMatrix2D, then one joint stereoCalibrate
with FIX_ASPECT_RATIO | ZERO_TANGENT_DIST | USE_INTRINSIC_GUESS | SAME_FOCAL_LENGTH |
RATIONAL_MODEL | FIX_K3 | FIX_K4 | FIX_K5 (100 iterations, eps 1e-5), no outlier rejection. A pair
is used only if the board is found in both images. Its distortion (k1, k2, k6 of the rational
model) cannot be written as EuRoC radial-tangential; it is a reference for the numbers only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from registration.calibration.board import Chessboard
from registration.calibration.pairs import ImagePair
from registration.calibration.quality import epipolar_error_px, rectified_row_error_px

SAMPLE_FLAGS = (
    cv2.CALIB_FIX_ASPECT_RATIO
    | cv2.CALIB_ZERO_TANGENT_DIST
    | cv2.CALIB_USE_INTRINSIC_GUESS
    | cv2.CALIB_SAME_FOCAL_LENGTH
    | cv2.CALIB_RATIONAL_MODEL
    | cv2.CALIB_FIX_K3
    | cv2.CALIB_FIX_K4
    | cv2.CALIB_FIX_K5
)


@dataclass
class SampleResult:
    n_pairs: int
    rms_px: float
    epipolar_error_px: float
    rectified_row_error_px: tuple[float, float]
    K: tuple[np.ndarray, np.ndarray]
    dist: tuple[np.ndarray, np.ndarray]
    R_cam1_cam0: np.ndarray
    t_cam1_cam0_m: np.ndarray


def _find_corners(img: np.ndarray, board: Chessboard) -> np.ndarray | None:
    for scale in (1, 2):
        timg = (
            img
            if scale == 1
            else cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR_EXACT)
        )
        found, corners = cv2.findChessboardCorners(
            timg, board.pattern_size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if found:
            corners = (corners / scale).astype(np.float32)
            criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 0.01)
            return cv2.cornerSubPix(img, corners, (11, 11), (-1, -1), criteria)
    return None


def opencv_sample_calibration(pairs: Sequence[ImagePair], board: Chessboard) -> SampleResult:
    """Run the sample's procedure on `pairs`; ValueError if fewer than 2 pairs are usable."""
    left, right = [], []
    size = None
    for pair in pairs:
        found = []
        for path in (pair.left, pair.right):
            img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
            if img is None or (size is not None and (img.shape[1], img.shape[0]) != size):
                break
            size = size or (img.shape[1], img.shape[0])
            corners = _find_corners(img, board)
            if corners is None:
                break
            found.append(corners)
        if len(found) == 2:
            left.append(found[0])
            right.append(found[1])
    if len(left) < 2 or size is None:
        raise ValueError(f"only {len(left)} pairs detected; the sample needs at least 2")
    obj = [board.p_corners_in_board_m()] * len(left)
    K0 = cv2.initCameraMatrix2D(obj, left, size, 0)
    K1 = cv2.initCameraMatrix2D(obj, right, size, 0)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-5)
    rms, K0, d0, K1, d1, R, T, _E, F = cv2.stereoCalibrate(
        obj, left, right, K0, None, K1, None, size, flags=SAMPLE_FLAGS, criteria=criteria
    )
    K, dist = (K0, K1), (d0.ravel(), d1.ravel())
    return SampleResult(
        n_pairs=len(left),
        rms_px=float(rms),
        epipolar_error_px=epipolar_error_px(left, right, K, dist, F),
        rectified_row_error_px=rectified_row_error_px(left, right, K, dist, R, T.ravel(), size),
        K=K,
        dist=dist,
        R_cam1_cam0=R,
        t_cam1_cam0_m=T.ravel(),
    )
