"""ArduCopter-like cascaded flight controller, vectorised with numpy.

position (sqrt controller) -> velocity (PI) -> acceleration -> thrust vector + heading
-> attitude (P on the rotation error) -> body rate (P) -> moments -> rotor speeds (mixer).

Inputs are the navigation estimate (position, velocity) and the true attitude and body rates
(an AHRS is assumed perfect); outputs are rotor-speed commands for `QuadrotorDynamics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, Field

from sim.vehicle.dynamics import GRAVITY_M_S2, QuadrotorDynamics

E3 = np.array([0.0, 0.0, 1.0])


class ControlConfig(BaseModel):
    """Gains and limits (ArduCopter parameter in brackets where one exists)."""

    pos_xy_p: float = Field(1.0, gt=0)  # [PSC_POSXY_P] 1/s
    vel_xy_p: float = Field(2.0, gt=0)  # [PSC_VELXY_P] 1/s
    vel_xy_i: float = Field(1.0, ge=0)  # [PSC_VELXY_I] 1/s^2
    vel_xy_imax_m_s2: float = Field(2.0, ge=0)
    pos_z_p: float = Field(1.0, gt=0)  # [PSC_POSZ_P]
    vel_z_p: float = Field(5.0, gt=0)  # [PSC_VELZ_P]
    vel_z_i: float = Field(2.0, ge=0)
    vel_z_imax_m_s2: float = Field(4.0, ge=0)
    pos_correction_accel_xy_m_s2: float = Field(2.5, gt=0)  # sqrt-controller limit [PSC_ACC_XY...]
    pos_correction_accel_z_m_s2: float = Field(2.5, gt=0)
    max_correction_speed_xy_m_s: float = Field(5.0, gt=0)
    max_correction_speed_z_m_s: float = Field(2.5, gt=0)
    angle_max_deg: float = Field(30.0, gt=0, lt=80)  # [ANGLE_MAX]
    accel_z_max_m_s2: float = Field(6.0, gt=0)
    ang_rp_p: float = Field(6.0, gt=0)  # [ATC_ANG_RLL_P] 1/s
    ang_yaw_p: float = Field(4.0, gt=0)  # [ATC_ANG_YAW_P]
    rate_rp_p: float = Field(20.0, gt=0)  # body-rate loop bandwidth, 1/s
    rate_yaw_p: float = Field(8.0, gt=0)
    rate_rp_max_deg_s: float = Field(180.0, gt=0)
    rate_yaw_max_deg_s: float = Field(90.0, gt=0)
    idle_rotor_fraction: float = Field(0.12, ge=0, lt=1)  # [MOT_SPIN_ARM] of max rotor speed
    min_thrust_fraction: float = Field(0.05, ge=0, lt=1)  # [MOT_SPIN_MIN]-like floor in flight


@dataclass
class PositionTarget:
    """A kinematically consistent target in world ENU. `p_world=None` flies velocity only."""

    p_world: np.ndarray | None
    v_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    a_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0  # heading, ENU (0 = east, counter-clockwise)
    yaw_rate_rad_s: float = 0.0


def sqrt_controller(error: float, p: float, accel_max: float) -> float:
    """ArduPilot's sqrt controller: proportional near zero, constant deceleration far away."""
    linear_dist = accel_max / (p * p)
    if error > linear_dist:
        return math.sqrt(2.0 * accel_max * (error - 0.5 * linear_dist))
    if error < -linear_dist:
        return -math.sqrt(2.0 * accel_max * (-error - 0.5 * linear_dist))
    return error * p


def wrap_pi(angle_rad: float) -> float:
    return float((angle_rad + np.pi) % (2.0 * np.pi) - np.pi)


class FlightController:
    """Position/velocity/attitude/rate cascade and mixer for one quadrotor."""

    def __init__(self, config: ControlConfig, dynamics: QuadrotorDynamics):
        self.cfg = config
        self.dyn = dynamics
        self.mass_kg = dynamics.mass_kg
        self._tan_angle_max = np.tan(np.radians(config.angle_max_deg))
        self._cos_angle_max = np.cos(np.radians(config.angle_max_deg))
        self._rate_max = [math.radians(config.rate_rp_max_deg_s)] * 2 + [
            math.radians(config.rate_yaw_max_deg_s)
        ]
        self._f_max = dynamics._k_eta * dynamics.rotor_speed_max**2
        self._f_min = config.min_thrust_fraction * self._f_max
        self.idle_rotor_speed = config.idle_rotor_fraction * dynamics.rotor_speed_max
        self.reset()
        self.last_thrust_n = 0.0  # collective thrust of the last command

    def set_angle_max(self, angle_max_deg: float) -> None:
        self._tan_angle_max = math.tan(math.radians(angle_max_deg))

    def reset(self) -> None:
        """Forget integrators (on arming, on touchdown)."""
        self._vel_xy_integral = np.zeros(2)
        self._vel_z_integral = 0.0
        self.last_thrust_n = 0.0

    @property
    def hover_thrust_n(self) -> float:
        return self.mass_kg * GRAVITY_M_S2

    # ------------------------------------------------------------------ position/velocity
    def acceleration_command(
        self, target: PositionTarget, p_est: np.ndarray, v_est: np.ndarray, dt_s: float
    ) -> np.ndarray:
        """Desired world acceleration (m/s^2) from the position/velocity target."""
        c = self.cfg
        v_cmd = target.v_world.copy()
        if target.p_world is not None:
            err = target.p_world - p_est
            err_xy = math.hypot(err[0], err[1])
            if err_xy > 1e-9:
                speed = min(
                    sqrt_controller(err_xy, c.pos_xy_p, c.pos_correction_accel_xy_m_s2),
                    c.max_correction_speed_xy_m_s,
                )
                v_cmd[:2] += err[:2] * (speed / err_xy)
            v_cmd[2] += _clamp(
                sqrt_controller(float(err[2]), c.pos_z_p, c.pos_correction_accel_z_m_s2),
                c.max_correction_speed_z_m_s,
            )
        v_err = v_cmd - v_est
        self._vel_xy_integral = _clip_norm(
            self._vel_xy_integral + c.vel_xy_i * v_err[:2] * dt_s, c.vel_xy_imax_m_s2
        )
        self._vel_z_integral = _clamp(self._vel_z_integral + c.vel_z_i * v_err[2] * dt_s, c.vel_z_imax_m_s2)
        a = target.a_world.copy()
        a[:2] += c.vel_xy_p * v_err[:2] + self._vel_xy_integral
        a[2] += c.vel_z_p * v_err[2] + self._vel_z_integral
        a[:2] = _clip_norm(a[:2], GRAVITY_M_S2 * self._tan_angle_max)
        a[2] = min(max(a[2], -0.8 * GRAVITY_M_S2), c.accel_z_max_m_s2)
        return a

    def attitude_command(
        self, a_world: np.ndarray, yaw_rad: float, R_world_body: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """Collective thrust (N) and desired attitude (3x3, body -> world) for an acceleration:
        body z along the thrust vector (within the lean-angle limit), body x towards the heading."""
        m = self.mass_kg
        ax, ay, az = a_world.tolist()
        fx, fy, fz = m * ax, m * ay, m * (az + GRAVITY_M_S2)
        f_xy = math.hypot(fx, fy)
        tan_max = self._tan_angle_max
        if fz <= 1e-6 or f_xy > fz * tan_max:
            fz = max(fz, f_xy / tan_max, 1e-3)
            scale = min(1.0, fz * tan_max / max(f_xy, 1e-9))
            fx, fy = fx * scale, fy * scale
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        b3x, b3y, b3z = fx / n, fy / n, fz / n
        hx, hy = math.cos(yaw_rad), math.sin(yaw_rad)
        # b2 = b3 x heading (heading = (hx, hy, 0)), normalised; b1 = b2 x b3
        b2x, b2y, b2z = -b3z * hy, b3z * hx, b3x * hy - b3y * hx
        nb2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / nb2, b2y / nb2, b2z / nb2
        b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
        R_des = np.array([[b1x, b2x, b3x], [b1y, b2y, b3y], [b1z, b2z, b3z]])
        thrust = fx * R_world_body[0, 2] + fy * R_world_body[1, 2] + fz * R_world_body[2, 2]
        return float(thrust), R_des

    # ------------------------------------------------------------------ attitude/rates/mixer
    def moment_command(
        self,
        R_des: np.ndarray,
        R_world_body: np.ndarray,
        omega_body: np.ndarray,
        yaw_rate_ff_rad_s: float = 0.0,
    ) -> np.ndarray:
        """Body moment (N m): attitude P on the geometric rotation error (vee of the skew part
        of R_des^T R) -> rate setpoint -> rate P, plus the gyroscopic term omega x I omega."""
        S = (R_des.T @ R_world_body).tolist()
        ex = 0.5 * (S[2][1] - S[1][2])
        ey = 0.5 * (S[0][2] - S[2][0])
        ez = 0.5 * (S[1][0] - S[0][1])
        kp_rp, kp_yaw = self.cfg.ang_rp_p, self.cfg.ang_yaw_p
        rmax_rp, rmax_yaw = self._rate_max[0], self._rate_max[2]
        wdx = min(max(-kp_rp * ex, -rmax_rp), rmax_rp)
        wdy = min(max(-kp_rp * ey, -rmax_rp), rmax_rp)
        wdz = min(max(-kp_yaw * ez + yaw_rate_ff_rad_s, -rmax_yaw), rmax_yaw)
        wx, wy, wz = omega_body.tolist()
        k_rp, k_yaw = self.cfg.rate_rp_p, self.cfg.rate_yaw_p
        alpha = np.array([k_rp * (wdx - wx), k_rp * (wdy - wy), k_yaw * (wdz - wz)])
        inertia = self.dyn.inertia
        hx, hy, hz = (inertia @ omega_body).tolist()
        gyro = np.array([wy * hz - wz * hy, wz * hx - wx * hz, wx * hy - wy * hx])
        return inertia @ alpha + gyro

    def mix(self, thrust_n: float, moment_body: np.ndarray) -> np.ndarray:
        """Rotor-speed commands; attitude authority is kept by scaling the moment when the
        rotors would saturate (yaw given up first)."""
        thrust_n = min(max(thrust_n, 4 * self._f_min), 4 * self._f_max)
        self.last_thrust_n = thrust_n
        alloc = self.dyn.TM_to_f
        f_thrust = alloc[:, 0] * thrust_n
        f_rp = alloc[:, 1:3] @ moment_body[:2]
        f_yaw = alloc[:, 3] * moment_body[2]
        f_rp *= _headroom(f_thrust, f_rp, self._f_min, self._f_max)
        base = f_thrust + f_rp
        f = base + f_yaw * _headroom(base, f_yaw, self._f_min, self._f_max)
        f = np.minimum(np.maximum(f, self._f_min), self._f_max)
        return np.sqrt(f * (1.0 / self.dyn._k_eta))

    def rotor_command(
        self,
        target: PositionTarget,
        p_est: np.ndarray,
        v_est: np.ndarray,
        R_world_body: np.ndarray,
        omega_body: np.ndarray,
        dt_s: float,
    ) -> np.ndarray:
        """The whole cascade: rotor-speed commands (rad/s) for a position/velocity target."""
        a = self.acceleration_command(target, p_est, v_est, dt_s)
        thrust, R_des = self.attitude_command(a, target.yaw_rad, R_world_body)
        moment = self.moment_command(R_des, R_world_body, omega_body, target.yaw_rate_rad_s)
        return self.mix(thrust, moment)

    def level_command(
        self, thrust_n: float, yaw_rad: float, R_world_body: np.ndarray, omega_body: np.ndarray
    ) -> np.ndarray:
        """Hold a level attitude at a heading with a given collective thrust (STABILIZE)."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        R_des = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return self.mix(thrust_n, self.moment_command(R_des, R_world_body, omega_body))


def _clamp(x: float, limit: float) -> float:
    return min(max(x, -limit), limit)


def _clip_norm(v: np.ndarray, max_norm: float) -> np.ndarray:
    n = math.sqrt(v @ v)
    return v * (max_norm / n) if n > max_norm else v


def _headroom(base: np.ndarray, delta: np.ndarray, f_min: float, f_max: float) -> float:
    """Largest k in [0, 1] with f_min <= base + k * delta <= f_max for every rotor."""
    k = 1.0
    for b, d in zip(base.tolist(), delta.tolist(), strict=True):
        if d > 1e-12:
            k = min(k, (f_max - b) / d)
        elif d < -1e-12:
            k = min(k, (f_min - b) / d)
    return max(0.0, k)
