"""IMU propagation of the nominal state (RK4) and of the error-state covariance.

The nominal state is integrated sample to sample with linearly interpolated gyro and
accel: the orientation with the exponential map of the mean rate, velocity and
position with RK4 (filterpy's `runge_kutta4`, vectorised over the IMU steps).

The state-transition matrix uses the closed form of the global-error model (state.py),
evaluated at first estimates (FEJ, as in OpenVINS): for each IMU step from (R0, p0, v0)
to (R1, p1, v1),

    Phi_theta_theta = I                    Phi_theta_bg = -R_mid dt
    Phi_v_theta = -[v1 - v0 - g dt]x       Phi_v_ba = -R_mid dt
    Phi_p_theta = -[p1 - p0 - v0 dt - g dt^2 / 2]x   Phi_p_v = I dt

where the start values are the first estimates. The nullspace of position and of yaw
([g; -[p]x g; -[v]x g]) then maps onto itself exactly, so the filter cannot gain
information along them. The noise is discretised per step (trapezoidal closed form, or
filterpy's van Loan method when asked).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.common import runge_kutta4, van_loan_discretization
from scipy.spatial.transform import Rotation

from vio.camera import skew
from vio.imu_buffer import ImuSamples
from vio.options import PropagationOptions
from vio.state import BA, BG, IMU_DIM, POS, TH, VEL, State


@dataclass(frozen=True)
class ImuNoise:
    """Continuous-time noise densities (as in sensor.yaml)."""

    gyro_noise_density: float  # rad/s/sqrt(Hz)
    gyro_random_walk: float  # rad/s^2/sqrt(Hz)
    accel_noise_density: float  # m/s^2/sqrt(Hz)
    accel_random_walk: float  # m/s^3/sqrt(Hz)

    def scaled(self, noise: float, walk: float) -> ImuNoise:
        return ImuNoise(
            self.gyro_noise_density * noise,
            self.gyro_random_walk * walk,
            self.accel_noise_density * noise,
            self.accel_random_walk * walk,
        )

    @property
    def Qc_diag(self) -> np.ndarray:
        """Diagonal of G Qc G^T in the IMU error layout (isotropic, so frame-free)."""
        return np.concatenate(
            [
                np.full(3, self.gyro_noise_density**2),
                np.zeros(3),
                np.full(3, self.accel_noise_density**2),
                np.full(3, self.gyro_random_walk**2),
                np.full(3, self.accel_random_walk**2),
            ]
        )


@dataclass
class PropagationResult:
    Phi: np.ndarray  # (15, 15) over the whole interval
    Q: np.ndarray  # (15, 15)
    omega_world_rad_s: np.ndarray  # bias-corrected angular rate at the end, in the world frame


class Propagator:
    def __init__(self, noise: ImuNoise, options: PropagationOptions, gravity_m_s2: float = 9.81):
        self.noise = noise
        self.options = options
        self.g_world = np.array([0.0, 0.0, -gravity_m_s2])

    def propagate(
        self, state: State, imu: ImuSamples, t1_ns: int, noise_scale: float = 1.0
    ) -> PropagationResult:
        """Move the IMU state from its time to t1_ns and propagate the covariance."""
        t0_ns = state.imu.t_ns
        if t1_ns <= t0_ns:
            return PropagationResult(
                np.eye(IMU_DIM), np.zeros((IMU_DIM, IMU_DIM)), self._omega_world(state, imu)
            )
        t, w, a = _resample(imu, t0_ns, t1_ns)
        s = state.imu
        w = w - s.gyro_bias_rad_s
        a = a - s.accel_bias_m_s2
        dt = np.diff(t).astype(np.float64) * 1e-9
        n = len(dt)

        # Orientation: exponential map of the mean rate of each step.
        w_mid = 0.5 * (w[:-1] + w[1:])
        dR = Rotation.from_rotvec(w_mid * dt[:, None]).as_matrix()
        dR_half = Rotation.from_rotvec(w_mid * (0.5 * dt)[:, None]).as_matrix()
        R = np.empty((n + 1, 3, 3))
        R[0] = s.R_world_imu
        for i in range(n):
            R[i + 1] = R[i] @ dR[i]
        R_mid = R[:-1] @ dR_half

        # Specific force in the world at the start, middle and end of each step (plus gravity).
        f0 = np.einsum("nij,nj->ni", R[:-1], a[:-1]) + self.g_world
        fm = np.einsum("nij,nj->ni", R_mid, 0.5 * (a[:-1] + a[1:])) + self.g_world
        f1 = np.einsum("nij,nj->ni", R[1:], a[1:]) + self.g_world

        def rate(y: np.ndarray, u: float) -> np.ndarray:
            # y = [dp_from_accel, dv] per step; u in [0, 1] is the normalised time in the step.
            acc = f0 * (1 - u) * (1 - 2 * u) + fm * 4 * u * (1 - u) + f1 * u * (2 * u - 1)
            return np.hstack([y[:, 3:6], acc]) * dt[:, None]

        inc = runge_kutta4(np.zeros((n, 6)), 0.0, 1.0, rate)
        dp_acc, dv = inc[:, 0:3], inc[:, 3:6]
        v = np.empty((n + 1, 3))
        p = np.empty((n + 1, 3))
        v[0], p[0] = s.v_imu_in_world, s.p_imu_in_world
        for i in range(n):
            v[i + 1] = v[i] + dv[i]
            p[i + 1] = p[i] + v[i] * dt[i] + dp_acc[i]

        # Linearisation points: first estimates for the start of the interval (FEJ).
        fej = state.imu_fej if self.options.first_estimate_jacobians else s
        p_lin, v_lin = p.copy(), v.copy()
        p_lin[0], v_lin[0] = fej.p_imu_in_world, fej.v_imu_in_world
        f_mid = fm - self.g_world

        Phi_total = np.eye(IMU_DIM)
        Q_total = np.zeros((IMU_DIM, IMU_DIM))
        qc = self.noise.Qc_diag * noise_scale**2
        for i in range(n):
            Phi = self._step_transition(R_mid[i], f_mid[i], p_lin[i], v_lin[i], p[i + 1], v[i + 1], dt[i])
            Q = self._step_noise(Phi, R_mid[i], f_mid[i], dt[i], qc, noise_scale)
            Phi_total = Phi @ Phi_total
            Q_total = Phi @ Q_total @ Phi.T + Q

        s.R_world_imu = R[-1]
        s.p_imu_in_world = p[-1]
        s.v_imu_in_world = v[-1]
        s.t_ns = int(t1_ns)
        state.imu_fej = s.copy()
        self._propagate_covariance(state, Phi_total, Q_total)
        return PropagationResult(Phi_total, Q_total, R[-1] @ w[-1])

    # ----------------------------------------------------------------- pieces
    def _step_transition(self, R_mid, f_mid_world, p0, v0, p1, v1, dt) -> np.ndarray:
        g = self.g_world
        Phi = np.eye(IMU_DIM)
        Phi[TH, BG] = -R_mid * dt
        Phi[VEL, TH] = -skew(v1 - v0 - g * dt)
        Phi[VEL, BG] = skew(f_mid_world) @ R_mid * (0.5 * dt * dt)
        Phi[VEL, BA] = -R_mid * dt
        Phi[POS, TH] = -skew(p1 - p0 - v0 * dt - 0.5 * g * dt * dt)
        Phi[POS, VEL] = np.eye(3) * dt
        Phi[POS, BG] = skew(f_mid_world) @ R_mid * (dt**3 / 6.0)
        Phi[POS, BA] = -R_mid * (0.5 * dt * dt)
        return Phi

    def _step_noise(self, Phi, R_mid, f_mid_world, dt, qc, noise_scale) -> np.ndarray:
        if self.options.discretisation == "van_loan":
            F = np.zeros((IMU_DIM, IMU_DIM))
            F[TH, BG] = -R_mid
            F[POS, VEL] = np.eye(3)
            F[VEL, TH] = -skew(f_mid_world)
            F[VEL, BA] = -R_mid
            G = np.zeros((IMU_DIM, 12))
            n = self.noise
            G[TH, 0:3] = -R_mid * n.gyro_noise_density
            G[VEL, 3:6] = -R_mid * n.accel_noise_density
            G[BG, 6:9] = np.eye(3) * n.gyro_random_walk
            G[BA, 9:12] = np.eye(3) * n.accel_random_walk
            return van_loan_discretization(F, G * noise_scale, dt)[1]
        # Trapezoidal rule on Q = int Phi(t) G Qc G^T Phi(t)^T dt (G Qc G^T is diagonal: isotropic noise).
        Qd = 0.5 * dt * ((Phi * qc) @ Phi.T + np.diag(qc))
        return 0.5 * (Qd + Qd.T)

    @staticmethod
    def _propagate_covariance(state: State, Phi: np.ndarray, Q: np.ndarray) -> None:
        P = state.P
        P_ii = Phi @ P[:IMU_DIM, :IMU_DIM] @ Phi.T + Q
        P_ix = Phi @ P[:IMU_DIM, IMU_DIM:]
        P[:IMU_DIM, :IMU_DIM] = 0.5 * (P_ii + P_ii.T)
        P[:IMU_DIM, IMU_DIM:] = P_ix
        P[IMU_DIM:, :IMU_DIM] = P_ix.T

    @staticmethod
    def _omega_world(state: State, imu: ImuSamples) -> np.ndarray:
        if len(imu) == 0:
            return np.zeros(3)
        return state.imu.R_world_imu @ (imu.gyro_rad_s[-1] - state.imu.gyro_bias_rad_s)


def _resample(imu: ImuSamples, t0_ns: int, t1_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample times from t0 to t1 (inclusive) with gyro and accel interpolated at the ends."""
    t = imu.t_ns
    if len(t) == 0:
        raise ValueError("no IMU samples to propagate with")
    inner = (t > t0_ns) & (t < t1_ns)
    times = np.concatenate([[t0_ns], t[inner], [t1_ns]]).astype(np.int64)
    tf = (t - t0_ns).astype(np.float64)
    qf = (times - t0_ns).astype(np.float64)
    w = np.stack([np.interp(qf, tf, imu.gyro_rad_s[:, k]) for k in range(3)], axis=1)
    a = np.stack([np.interp(qf, tf, imu.accel_m_s2[:, k]) for k in range(3)], axis=1)
    return times, w, a
