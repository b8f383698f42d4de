"""What the VIO reports per stereo frame, and the covariance conventions it uses.

Pose covariances are given in the GTSAM `Pose3` tangent convention, so a pose graph can
use them directly (`gtsam.noiseModel.Gaussian.Covariance(cov)`):

    T_true = T_hat * Exp(xi),  xi = [omega_body (rad), v_body (m)]   (rotation first, body frame)

`cov_pose` is the covariance of the current pose `T_world_imu` in that convention.

`cov_rel` is the covariance of the relative motion `T_prev_cur = T_world_prev^-1 T_world_cur`
from the previous estimate to this one (same convention, perturbing `T_prev_cur` on the
right). It comes from the filter's joint estimate of both clones at this frame, so the
correlation of the two poses is accounted for (and `T_prev_cur` uses the previous pose as
re-estimated now: it can differ slightly from the two reported poses). Use it for a
`BetweenFactorPose3(prev, cur, T_prev_cur, noise)`. Over a longer span (keyframe to
keyframe), chain the per-frame relative motions: compose the poses and propagate the
covariances with the `Pose3.compose` Jacobians, treating the increments as independent.

`cov_pose_world` is the filter's native covariance of [dtheta_world, dp_world] (state.py).
After a reset (`reset` True) there is no relative motion to the previous estimate
(`T_prev_cur` and `cov_rel` are None).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vio.camera import skew


@dataclass
class VioEstimate:
    t_ns: int  # image timestamp (camera clock)
    t_imu_ns: int  # the same instant in the IMU clock (t_ns + time offset)
    R_world_imu: np.ndarray  # (3, 3)
    p_imu_in_world: np.ndarray  # (3,) m
    v_imu_in_world: np.ndarray  # (3,) m/s
    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray
    cov_pose: np.ndarray  # (6, 6) GTSAM convention, see module docstring
    cov_pose_world: np.ndarray  # (6, 6) [dtheta_world, dp_world]
    T_prev_cur: np.ndarray | None = None  # (4, 4) relative motion since the previous estimate
    cov_rel: np.ndarray | None = None  # (6, 6) GTSAM convention
    still: bool = False  # a zero-velocity update was applied at this frame
    reset: bool = False  # the filter was (re)initialised at this frame
    n_features: int = 0  # features the front end tracked in this frame
    n_used: int = 0  # features used in this frame's MSCKF update
    time_offset_s: float = 0.0
    T_imu_cam0: np.ndarray | None = None  # current cam0-IMU extrinsics (estimated or as calibrated)
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def q_world_imu(self) -> np.ndarray:
        """(w, x, y, z)."""
        return Rotation.from_matrix(self.R_world_imu).as_quat(scalar_first=True)

    @property
    def T_world_imu(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_world_imu
        T[:3, 3] = self.p_imu_in_world
        return T

    @property
    def sigma_position_m(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov_pose_world)[3:6])

    @property
    def sigma_yaw_rad(self) -> float:
        return float(np.sqrt(self.cov_pose_world[2, 2]))


def world_to_body_covariance(R_world_imu: np.ndarray, cov_world: np.ndarray) -> np.ndarray:
    """[dtheta_world, dp_world] covariance -> GTSAM Pose3 right-perturbation covariance."""
    J = np.zeros((6, 6))
    J[0:3, 0:3] = R_world_imu.T
    J[3:6, 3:6] = R_world_imu.T
    return J @ cov_world @ J.T


def relative_pose_covariance(
    R_a: np.ndarray, p_a: np.ndarray, R_b: np.ndarray, p_b: np.ndarray, cov_ab: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """T_a^-1 T_b and its covariance (GTSAM convention) from the joint (12, 12) covariance of
    [dtheta_a, dp_a, dtheta_b, dp_b] (global errors, state.py)."""
    T_rel = np.eye(4)
    T_rel[:3, :3] = R_a.T @ R_b
    T_rel[:3, 3] = R_a.T @ (p_b - p_a)
    J = np.zeros((6, 12))
    J[0:3, 0:3] = -R_b.T
    J[0:3, 6:9] = R_b.T
    J[3:6, 0:3] = R_b.T @ skew(p_b - p_a)
    J[3:6, 3:6] = -R_b.T
    J[3:6, 9:12] = R_b.T
    cov = J @ cov_ab @ J.T
    return T_rel, 0.5 * (cov + cov.T)
