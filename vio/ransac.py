"""Two-point RANSAC with a known rotation (the gyro prior), as in Sun et al. 2018.

With the inter-frame rotation R known, the epipolar constraint of a match becomes linear
in the translation direction t:  t . ((R x_prev) x x_cur) = 0, so two matches fix t.
All hypotheses are scored against all matches in one numpy pass; points that did not
move (after rotation compensation) agree with every t, so pure rotation needs no special
case.
"""

from __future__ import annotations

import numpy as np


def two_point_ransac(
    xy_prev: np.ndarray,
    xy_cur: np.ndarray,
    R_cur_prev: np.ndarray,
    threshold: float,
    iterations: int = 60,
    rng: np.random.Generator | None = None,
    min_points: int = 8,
) -> np.ndarray:
    """Inlier mask of matches between normalised coordinates; `threshold` in normalised units."""
    n = len(xy_prev)
    if n < max(min_points, 3):
        return np.ones(n, bool)
    rng = rng if rng is not None else np.random.default_rng(0)
    x0 = np.hstack([xy_prev, np.ones((n, 1))]) @ R_cur_prev.T  # R x_prev
    x1 = np.hstack([xy_cur, np.ones((n, 1))])
    a = np.cross(x0, x1)  # constraint vectors: a . t = 0
    i = rng.integers(0, n, size=iterations)
    j = rng.integers(0, n - 1, size=iterations)
    j = np.where(j >= i, j + 1, j)
    t = np.cross(a[i], a[j])  # (H, 3)
    norm = np.linalg.norm(t, axis=1)
    good = norm > 1e-12
    if not np.any(good):
        return np.ones(n, bool)
    t = t[good] / norm[good, None]
    err = _epipolar_distance(t, x0, x1, a)  # (H, N)
    inliers = err < threshold
    best = int(np.argmax(inliers.sum(axis=1)))
    # Refine t on the inliers of the best hypothesis (smallest singular vector of their constraints).
    A = a[inliers[best]]
    if len(A) >= 2:
        t_ref = np.linalg.svd(A, full_matrices=False)[2][-1]
        refined = _epipolar_distance(t_ref[None], x0, x1, a)[0] < threshold
        if refined.sum() >= inliers[best].sum():
            return refined
    return inliers[best]


def _epipolar_distance(t: np.ndarray, x0: np.ndarray, x1: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Distance of each x1 from its epipolar line t x (R x0), for every hypothesis t: (H, N)."""
    lines = np.cross(t[:, None, :], x0[None, :, :])  # (H, N, 3)
    num = np.abs(a @ t.T).T  # x1 . (t x R x0) = t . (R x0 x x1)
    den = np.hypot(lines[..., 0], lines[..., 1])
    return num / np.maximum(den, 1e-12)
