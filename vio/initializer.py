"""Static initialisation: gravity direction, gyro bias and a consistent covariance from a
window of IMU samples taken while the vehicle stands still.

The world frame is gravity-aligned (z up) with its origin at the IMU's position at start
and its x axis along the horizontal projection of the IMU's x axis then (the yaw gauge).
The covariance starts from wide roll/pitch and bias priors and is conditioned on the
still-IMU measurement, so the tilt/accel-bias correlation is right from the first frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from vio.imu_buffer import ImuSamples
from vio.options import InitOptions
from vio.propagator import ImuNoise
from vio.state import BA, BG, IMU_DIM, POS, TH, VEL, ImuState, State
from vio.updater_zupt import still_measurement


@dataclass
class InitResult:
    imu: ImuState
    P_imu: np.ndarray  # (15, 15)
    still: bool  # False when initialised without a still window (wide velocity prior)


def gravity_aligned_rotation(accel_mean_m_s2: np.ndarray) -> np.ndarray:
    """R_world_imu with world z along the measured specific force and world x along the IMU's x."""
    up_in_imu = accel_mean_m_s2 / np.linalg.norm(accel_mean_m_s2)
    x_in_imu = np.array([1.0, 0.0, 0.0])
    if abs(up_in_imu @ x_in_imu) > 0.95:  # IMU x nearly vertical: use its y as the heading axis
        x_in_imu = np.array([0.0, 1.0, 0.0])
    x_in_imu = x_in_imu - (x_in_imu @ up_in_imu) * up_in_imu
    rot, _ = Rotation.align_vectors(
        [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]],
        [up_in_imu, x_in_imu / np.linalg.norm(x_in_imu)],
        weights=[np.inf, 1.0],
    )
    return rot.as_matrix()


class StaticInitializer:
    def __init__(self, options: InitOptions, noise: ImuNoise, gravity_m_s2: float):
        self.options = options
        self.noise = noise
        self.gravity_m_s2 = gravity_m_s2

    def is_still(self, imu: ImuSamples, disparity_px: float = float("nan")) -> bool:
        o = self.options
        if len(imu) < 3:
            return False
        accel_std = float(np.linalg.norm(imu.accel_m_s2.std(axis=0)))
        gyro_std = float(np.linalg.norm(imu.gyro_rad_s.std(axis=0)))
        still_image = not np.isfinite(disparity_px) or disparity_px < o.max_disparity_px
        return accel_std < o.max_accel_std_m_s2 and gyro_std < o.max_gyro_std_rad_s and still_image

    def initialize(self, imu: ImuSamples, t_ns: int, *, still: bool = True) -> InitResult:
        """The IMU state at t_ns from the window `imu` (assumed still unless `still` is False)."""
        o = self.options
        accel_mean = imu.accel_m_s2.mean(axis=0)
        gyro_mean = imu.gyro_rad_s.mean(axis=0)
        R_world_imu = gravity_aligned_rotation(accel_mean)
        state = ImuState(
            int(t_ns),
            R_world_imu,
            np.zeros(3),
            np.zeros(3),
            gyro_mean.copy() if still else np.zeros(3),
            np.zeros(3),
        )
        sig = np.zeros(IMU_DIM)
        sig[TH] = [o.sigma_tilt_rad, o.sigma_tilt_rad, o.sigma_yaw_rad]
        sig[POS] = o.sigma_position_m
        sig[VEL] = o.sigma_velocity_m_s if still else o.sigma_velocity_moving_m_s
        sig[BG] = o.sigma_gyro_bias_rad_s
        sig[BA] = o.sigma_accel_bias_m_s2
        P = np.diag(sig**2)
        if still:
            # Condition the priors on "the IMU read gravity plus biases": correlated tilt and biases.
            tmp = State(state.copy(), P, np.eye(3), np.zeros(3))
            m = still_measurement(
                tmp, imu, self.noise, self.gravity_m_s2, imu_noise_inflation=1.0, velocity_sigma_m_s=None
            )
            PHt = P @ m.H.T
            S = m.H @ PHt + np.diag(m.noise_var)
            P = P - PHt @ np.linalg.solve(S, PHt.T)
            P = 0.5 * (P + P.T)
        return InitResult(state, P, still)
