"""The filter state: IMU state, optional calibration, the sliding window of clones, covariance.

Error-state convention (Hamilton rotations, scipy `Rotation`; global perturbation):

    R_world_imu   = Exp(dtheta) @ R_world_imu_hat       dtheta in the world frame (rad)
    p_imu_in_world = p_hat + dp ;  v = v_hat + dv ;  b_g = b_g_hat + db_g ;  b_a = b_a_hat + db_a
    R_imu_cam0    = Exp(dtheta_c) @ R_imu_cam0_hat      dtheta_c in the IMU frame
    p_cam0_in_imu = p_hat + dp_c ;  time offset t_imu = t_cam + t_d

Error-state layout: [dtheta, dp, dv, db_g, db_a] (15), then [dtheta_c, dp_c] (6, only when
extrinsics are estimated), then t_d (1, only when the time offset is estimated), then one
[dtheta, dp] block (6) per clone, oldest first. A clone is the IMU pose at the instant a
stereo frame was taken; it also keeps its first estimate (FEJ) for the Jacobians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

IMU_DIM = 15
TH, POS, VEL, BG, BA = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
CLONE_DIM = 6


def exp_so3(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (rad)."""
    return Rotation.from_rotvec(rotvec).as_matrix()


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a rotation matrix."""
    return Rotation.from_matrix(R).as_rotvec()


@dataclass
class ImuState:
    """Nominal IMU state at `t_ns` (IMU clock)."""

    t_ns: int
    R_world_imu: np.ndarray
    p_imu_in_world: np.ndarray
    v_imu_in_world: np.ndarray
    gyro_bias_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_bias_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def copy(self) -> ImuState:
        return ImuState(
            self.t_ns,
            self.R_world_imu.copy(),
            self.p_imu_in_world.copy(),
            self.v_imu_in_world.copy(),
            self.gyro_bias_rad_s.copy(),
            self.accel_bias_m_s2.copy(),
        )

    def is_finite(self) -> bool:
        return all(
            np.all(np.isfinite(a))
            for a in (
                self.R_world_imu,
                self.p_imu_in_world,
                self.v_imu_in_world,
                self.gyro_bias_rad_s,
                self.accel_bias_m_s2,
            )
        )


@dataclass
class Clone:
    """The IMU pose when stereo frame `t_ns` (camera clock) was taken, with its first estimate."""

    t_ns: int
    R_world_imu: np.ndarray
    p_imu_in_world: np.ndarray
    R_world_imu_fej: np.ndarray
    p_imu_in_world_fej: np.ndarray
    still: bool = False  # taken while a zero-velocity update held
    keyframe: bool = True  # False for a still clone that may be dropped for the next still one


class State:
    """Nominal state plus the error-state covariance `P` in the layout of the module docstring."""

    def __init__(
        self,
        imu: ImuState,
        P_imu: np.ndarray,
        R_imu_cam0: np.ndarray,
        p_cam0_in_imu: np.ndarray,
        *,
        time_offset_s: float = 0.0,
        estimate_extrinsics: bool = False,
        estimate_time_offset: bool = False,
        P_extrinsics: np.ndarray | None = None,
        var_time_offset_s2: float = 0.0,
    ):
        self.imu = imu
        self.imu_fej = imu.copy()  # first estimates for the propagation Jacobians
        self.R_imu_cam0 = np.asarray(R_imu_cam0, dtype=np.float64).copy()
        self.p_cam0_in_imu = np.asarray(p_cam0_in_imu, dtype=np.float64).copy()
        self.time_offset_s = float(time_offset_s)
        self.estimate_extrinsics = estimate_extrinsics
        self.estimate_time_offset = estimate_time_offset
        self.clones: list[Clone] = []
        blocks = [np.asarray(P_imu, dtype=np.float64)]
        if estimate_extrinsics:
            blocks.append(np.asarray(P_extrinsics if P_extrinsics is not None else np.eye(6) * 1e-4))
        if estimate_time_offset:
            blocks.append(np.array([[var_time_offset_s2]]))
        n = sum(b.shape[0] for b in blocks)
        self.P = np.zeros((n, n))
        i = 0
        for b in blocks:
            k = b.shape[0]
            self.P[i : i + k, i : i + k] = b
            i += k

    # ------------------------------------------------------------------ layout
    @property
    def extrinsics_index(self) -> int | None:
        return IMU_DIM if self.estimate_extrinsics else None

    @property
    def time_offset_index(self) -> int | None:
        if not self.estimate_time_offset:
            return None
        return IMU_DIM + (6 if self.estimate_extrinsics else 0)

    @property
    def clones_start(self) -> int:
        return IMU_DIM + (6 if self.estimate_extrinsics else 0) + (1 if self.estimate_time_offset else 0)

    @property
    def dim(self) -> int:
        return self.P.shape[0]

    def clone_index(self, i: int) -> int:
        """First error-state index of clone i (0 = oldest)."""
        return self.clones_start + CLONE_DIM * i

    def clone_position(self, t_ns: int) -> int | None:
        for i, c in enumerate(self.clones):
            if c.t_ns == t_ns:
                return i
        return None

    # ------------------------------------------------------------- operations
    def augment_clone(self, t_ns: int, omega_world_rad_s: np.ndarray, still: bool = False) -> Clone:
        """Append the current IMU pose as a clone (with its cross-covariances).

        `omega_world_rad_s` (R_world_imu @ bias-corrected gyro) gives the clone's dependence on the
        time offset: the clone is the pose at t_cam + t_d, so d(clone)/d(t_d) = [omega_world, v].
        """
        n = self.dim
        J = np.zeros((CLONE_DIM, n))
        J[0:3, TH] = np.eye(3)
        J[3:6, POS] = np.eye(3)
        td = self.time_offset_index
        if td is not None:
            J[0:3, td] = omega_world_rad_s
            J[3:6, td] = self.imu.v_imu_in_world
        PJt = self.P @ J.T
        P_new = np.empty((n + CLONE_DIM, n + CLONE_DIM))
        P_new[:n, :n] = self.P
        P_new[:n, n:] = PJt
        P_new[n:, :n] = PJt.T
        P_new[n:, n:] = J @ PJt
        self.P = P_new
        clone = Clone(  # its first estimate is the IMU's (the propagated pose, before any update)
            t_ns,
            self.imu.R_world_imu.copy(),
            self.imu.p_imu_in_world.copy(),
            self.imu_fej.R_world_imu.copy(),
            self.imu_fej.p_imu_in_world.copy(),
            still,
        )
        self.clones.append(clone)
        return clone

    def marginalize_clone(self, i: int) -> Clone:
        """Remove clone i and its rows and columns of the covariance."""
        start = self.clone_index(i)
        keep = np.r_[0:start, start + CLONE_DIM : self.dim]
        self.P = self.P[np.ix_(keep, keep)]
        return self.clones.pop(i)

    def apply_correction(self, dx: np.ndarray) -> None:
        """Add an error-state correction to the nominal state (the first estimates stay)."""
        imu = self.imu
        imu.R_world_imu = exp_so3(dx[TH]) @ imu.R_world_imu
        imu.p_imu_in_world = imu.p_imu_in_world + dx[POS]
        imu.v_imu_in_world = imu.v_imu_in_world + dx[VEL]
        imu.gyro_bias_rad_s = imu.gyro_bias_rad_s + dx[BG]
        imu.accel_bias_m_s2 = imu.accel_bias_m_s2 + dx[BA]
        if self.estimate_extrinsics:
            k = IMU_DIM
            self.R_imu_cam0 = exp_so3(dx[k : k + 3]) @ self.R_imu_cam0
            self.p_cam0_in_imu = self.p_cam0_in_imu + dx[k + 3 : k + 6]
        td = self.time_offset_index
        if td is not None:
            self.time_offset_s += float(dx[td])
        if self.clones:
            d = dx[self.clones_start :].reshape(-1, CLONE_DIM)
            dR = Rotation.from_rotvec(d[:, 0:3]).as_matrix()
            for c, dRi, dpi in zip(self.clones, dR, d[:, 3:6], strict=True):
                c.R_world_imu = dRi @ c.R_world_imu
                c.p_imu_in_world = c.p_imu_in_world + dpi

    def symmetrise(self) -> None:
        self.P = 0.5 * (self.P + self.P.T)

    def reset_covariance_to(self, P_imu: np.ndarray) -> None:
        """Drop all clones and cross-covariances; the IMU block becomes `P_imu` (calibration kept)."""
        self.clones.clear()
        start = self.clones_start
        P = np.zeros((start, start))
        P[IMU_DIM:start, IMU_DIM:start] = self.P[IMU_DIM:start, IMU_DIM:start]
        P[:IMU_DIM, :IMU_DIM] = P_imu
        self.P = P
        self.imu_fej = self.imu.copy()

    def is_healthy(self) -> bool:
        return (
            self.imu.is_finite() and bool(np.all(np.isfinite(self.P))) and bool(np.all(np.diag(self.P) >= 0))
        )
