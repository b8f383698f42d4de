"""Zero-velocity update (as OpenVINS' UpdaterZeroVelocity, in this filter's conventions).

While the vehicle stands or hovers still, the IMU over the last frame interval must read
its biases plus gravity, and the velocity must be zero:

    mean(gyro)  = b_g                         H_bg = I
    mean(accel) = b_a + R_world_imu^T g_up     H_ba = I,  H_theta = R^T [g_up]x
    0           = R_world_imu^T v             H_v = R^T,  H_theta = R^T [v]x

(g_up = (0, 0, g); the yaw direction g_up is in the null space of H_theta, so a ZUPT
never makes yaw observable). The noise of the two IMU means is the larger of the
sensor.yaml density over the interval and the samples' own spread (vibration), times
`imu_noise_inflation`. A frame counts as still when the median feature motion is
small, the estimated speed is low and the IMU rows of this measurement pass a chi-square
test; only then is it applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio.camera import skew
from vio.ekf import chi2_threshold, ekf_update
from vio.imu_buffer import ImuSamples
from vio.options import ZuptOptions
from vio.propagator import ImuNoise
from vio.state import BA, BG, TH, VEL, State


@dataclass
class StillMeasurement:
    H: np.ndarray  # (9, dim)
    r: np.ndarray  # (9,)
    noise_var: np.ndarray  # (9,)

    def mahalanobis_sq(self, P: np.ndarray, rows: slice = slice(None)) -> float:
        H, r = self.H[rows], self.r[rows]
        S = H @ P @ H.T + np.diag(self.noise_var[rows])
        return float(r @ np.linalg.solve(S, r))


def still_measurement(
    state: State,
    imu: ImuSamples,
    noise: ImuNoise,
    gravity_m_s2: float,
    *,
    imu_noise_inflation: float,
    velocity_sigma_m_s: float | None,
) -> StillMeasurement:
    """The zero-motion measurement over the IMU samples `imu` (a frame interval or the init window)."""
    s = state.imu
    duration_s = max(float(imu.t_ns[-1] - imu.t_ns[0]) * 1e-9, 1e-3) if len(imu) > 1 else 1e-3
    g_up = np.array([0.0, 0.0, gravity_m_s2])
    rows = 9 if velocity_sigma_m_s is not None else 6
    H = np.zeros((rows, state.dim))
    r = np.zeros(rows)
    var = np.zeros(rows)
    H[0:3, BG] = np.eye(3)
    r[0:3] = imu.gyro_rad_s.mean(axis=0) - s.gyro_bias_rad_s
    # Variance of a mean: the sensor.yaml density over the interval, or the samples' own spread
    # when vibration makes it larger (rotors running while standing or hovering).
    n = max(len(imu), 1)
    spread_g = imu.gyro_rad_s.var(axis=0) / n if n > 1 else 0.0
    spread_a = imu.accel_m_s2.var(axis=0) / n if n > 1 else 0.0
    var[0:3] = np.maximum(noise.gyro_noise_density**2 / duration_s, spread_g) * imu_noise_inflation**2
    H[3:6, BA] = np.eye(3)
    H[3:6, TH] = s.R_world_imu.T @ skew(g_up)
    r[3:6] = imu.accel_m_s2.mean(axis=0) - (s.accel_bias_m_s2 + s.R_world_imu.T @ g_up)
    var[3:6] = np.maximum(noise.accel_noise_density**2 / duration_s, spread_a) * imu_noise_inflation**2
    if velocity_sigma_m_s is not None:
        # v = 0 in the IMU frame (R^T v): unlike v_world = 0 it is blind to a global yaw rotation,
        # so a ZUPT while still creeping cannot make yaw observable (Jacobian at the first estimate).
        v_fej = state.imu_fej.v_imu_in_world
        H[6:9, VEL] = s.R_world_imu.T
        H[6:9, TH] = s.R_world_imu.T @ skew(v_fej)
        r[6:9] = -s.R_world_imu.T @ s.v_imu_in_world
        var[6:9] = velocity_sigma_m_s**2
    return StillMeasurement(H, r, var)


class ZuptUpdater:
    def __init__(self, options: ZuptOptions, noise: ImuNoise, gravity_m_s2: float):
        self.options = options
        self.noise = noise
        self.gravity_m_s2 = gravity_m_s2

    def looks_still(self, disparity_px: float, n_tracked: int) -> bool:
        """The image test: enough tracked features that barely moved since the last frame."""
        o = self.options
        return bool(
            o.enabled
            and n_tracked >= o.min_features
            and np.isfinite(disparity_px)
            and disparity_px < o.max_disparity_px
        )

    def try_update(self, state: State, imu: ImuSamples) -> bool:
        """Apply the zero-velocity update if the IMU agrees the vehicle is still; True if applied."""
        o = self.options
        if len(imu) < 2 or np.linalg.norm(state.imu.v_imu_in_world) > o.max_velocity_m_s:
            return False
        m = still_measurement(
            state,
            imu,
            self.noise,
            self.gravity_m_s2,
            imu_noise_inflation=o.imu_noise_inflation,
            velocity_sigma_m_s=o.velocity_sigma_m_s,
        )
        # Gate on the IMU rows only: a velocity estimate that is off is what the update should fix.
        if m.mahalanobis_sq(state.P, slice(0, 6)) > chi2_threshold(6, o.chi2_quantile):
            return False
        ekf_update(state, m.H, m.r, m.noise_var)
        return True
