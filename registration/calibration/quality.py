"""Checks of a stereo calibration on the corners it was computed from."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np


def epipolar_error_px(
    left: Sequence[np.ndarray],
    right: Sequence[np.ndarray],
    K: tuple[np.ndarray, np.ndarray],
    dist: tuple[np.ndarray, np.ndarray],
    F: np.ndarray,
) -> float:
    """Mean over corners of |x1 . F x0| + |x0 . F^T x1| (undistorted pixels, lines normalised),
    the quality check of OpenCV's stereo_calib sample: the sum of the point-line distances
    in both images."""
    total, n = 0.0, 0
    for p0, p1 in zip(left, right, strict=True):
        u0 = cv2.undistortPoints(p0.reshape(-1, 1, 2), K[0], dist[0], None, K[0])
        u1 = cv2.undistortPoints(p1.reshape(-1, 1, 2), K[1], dist[1], None, K[1])
        lines_in_1 = cv2.computeCorrespondEpilines(u0, 1, F).reshape(-1, 3)
        lines_in_0 = cv2.computeCorrespondEpilines(u1, 2, F).reshape(-1, 3)
        h0 = np.hstack([u0.reshape(-1, 2), np.ones((len(u0), 1))])
        h1 = np.hstack([u1.reshape(-1, 2), np.ones((len(u1), 1))])
        err = np.abs(np.sum(h1 * lines_in_1, axis=1)) + np.abs(np.sum(h0 * lines_in_0, axis=1))
        total += float(err.sum())
        n += len(err)
    return total / max(n, 1)


def rectified_row_error_px(
    left: Sequence[np.ndarray],
    right: Sequence[np.ndarray],
    K: tuple[np.ndarray, np.ndarray],
    dist: tuple[np.ndarray, np.ndarray],
    R_cam1_cam0: np.ndarray,
    t_cam1_cam0_m: np.ndarray,
    image_size: tuple[int, int],
) -> tuple[float, float]:
    """Mean and max |y_left - y_right| of corresponding corners in the rectified images."""
    R1, R2, P1, P2, *_ = cv2.stereoRectify(
        K[0],
        dist[0],
        K[1],
        dist[1],
        image_size,
        R_cam1_cam0,
        t_cam1_cam0_m.reshape(3, 1),
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=0,
    )
    diffs = []
    for p0, p1 in zip(left, right, strict=True):
        r0 = cv2.undistortPoints(p0.reshape(-1, 1, 2), K[0], dist[0], R=R1, P=P1).reshape(-1, 2)
        r1 = cv2.undistortPoints(p1.reshape(-1, 1, 2), K[1], dist[1], R=R2, P=P2).reshape(-1, 2)
        diffs.append(np.abs(r0[:, 1] - r1[:, 1]))
    d = np.concatenate(diffs) if diffs else np.zeros(1)
    return float(d.mean()), float(d.max())
