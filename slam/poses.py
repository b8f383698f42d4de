"""Poses as gtsam `Pose3` inside slam/, scipy/flightlog at the boundary, and first-order
covariance algebra on SE(3).

Covariances are 6x6 in gtsam's tangent order (rotation, translation) with gtsam's right
perturbation `T * Exp(xi)`.
"""

from __future__ import annotations

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from flightlog import Trajectory


def pose_from_matrix(T: np.ndarray) -> gtsam.Pose3:
    return gtsam.Pose3(np.asarray(T, dtype=np.float64))


def poses_from_trajectory(traj: Trajectory) -> list[gtsam.Pose3]:
    """The trajectory's `T_world_body` poses as Pose3."""
    return [gtsam.Pose3(T) for T in traj.matrices()]


def trajectory_from_poses(t_ns: np.ndarray, poses: list[gtsam.Pose3]) -> Trajectory:
    if not poses:
        return Trajectory(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))
    return Trajectory.from_matrices(np.asarray(t_ns), np.stack([p.matrix() for p in poses]))


def rotation_angle_rad(pose: gtsam.Pose3) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(pose.rotation().matrix()).as_rotvec()))


def compose_cov(A: gtsam.Pose3, cov_A: np.ndarray, B: gtsam.Pose3, cov_B: np.ndarray) -> np.ndarray:
    """Covariance of A*B (independent A and B), expressed at A*B."""
    Ad = B.inverse().AdjointMap()
    return Ad @ cov_A @ Ad.T + cov_B


def inverse_cov(A: gtsam.Pose3, cov_A: np.ndarray) -> np.ndarray:
    """Covariance of A^-1, expressed at A^-1."""
    Ad = A.AdjointMap()
    return Ad @ cov_A @ Ad.T


def transport_cov(X: gtsam.Pose3, cov: np.ndarray) -> np.ndarray:
    """Covariance of a perturbation xi expressed as X^-1 Exp(xi) X, i.e. Ad_{X^-1} cov Ad_{X^-1}^T."""
    Ad = X.inverse().AdjointMap()
    return Ad @ cov @ Ad.T


def nearest_psd(cov: np.ndarray, floor: float = 1e-12) -> np.ndarray:
    """Symmetric, with eigenvalues clipped to `floor` (after subtracting covariances)."""
    sym = 0.5 * (cov + cov.T)
    w, V = np.linalg.eigh(sym)
    return (V * np.maximum(w, floor)) @ V.T


def mahalanobis2(error: np.ndarray, cov: np.ndarray) -> float:
    """error^T cov^-1 error (a least-squares solve, not an explicit inverse)."""
    return float(error @ np.linalg.solve(cov, error))


def pose_error(A: gtsam.Pose3, B: gtsam.Pose3) -> np.ndarray:
    """Tangent vector (rot, trans) of A^-1 B."""
    return gtsam.Pose3.Logmap(A.between(B))


def translation_rotation_distance(A: gtsam.Pose3, B: gtsam.Pose3) -> tuple[float, float]:
    """Translation (m) and rotation angle (rad) of A^-1 B."""
    D = A.between(B)
    return float(np.linalg.norm(D.translation())), rotation_angle_rad(D)
