"""Navigation primitives that feed the position controller with smooth, kinematically
consistent targets (position, velocity, acceleration), like ArduCopter's WPNav/PosControl:
straight tracks with speed, acceleration and jerk limits, holds, braking, landing descent,
and heading control (fixed, face the track, face a region of interest, CONDITION_YAW)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.vehicle.control import PositionTarget, wrap_pi


@dataclass
class NavLimits:
    speed_xy_m_s: float = 5.0
    speed_up_m_s: float = 2.5
    speed_down_m_s: float = 1.5
    accel_xy_m_s2: float = 2.5
    accel_z_m_s2: float = 1.0
    jerk_m_s3: float = 1.0
    yaw_rate_rad_s: float = math.radians(60.0)


class TrackSegment:
    """Carrot moving along the straight line start -> end with a jerk-limited speed profile
    that arrives at `end_speed` (0 = stop at the end)."""

    def __init__(
        self,
        start: np.ndarray,
        end: np.ndarray,
        limits: NavLimits,
        initial_speed: float = 0.0,
        end_speed: float = 0.0,
        speed_override: float | None = None,
    ):
        self.start = np.asarray(start, dtype=float).copy()
        self.end = np.asarray(end, dtype=float).copy()
        d = self.end - self.start
        self.length = float(np.linalg.norm(d))
        self.u = d / self.length if self.length > 1e-6 else np.zeros(3)
        uxy, uz = math.hypot(self.u[0], self.u[1]), float(self.u[2])
        speed_xy = speed_override if speed_override else limits.speed_xy_m_s
        caps = [speed_xy / uxy if uxy > 1e-6 else math.inf]
        if uz > 1e-6:
            caps.append(limits.speed_up_m_s / uz)
        elif uz < -1e-6:
            caps.append(limits.speed_down_m_s / -uz)
        self.v_max = min(caps)
        acaps = [limits.accel_xy_m_s2 / uxy if uxy > 1e-6 else math.inf]
        if abs(uz) > 1e-6:
            acaps.append(limits.accel_z_m_s2 / abs(uz))
        self.a_max = min(acaps)
        self.j_max = limits.jerk_m_s3 * self.a_max / max(limits.accel_xy_m_s2, 1e-6)
        self.end_speed = min(max(end_speed, 0.0), self.v_max)
        self.s = 0.0
        self.sdot = min(max(initial_speed, 0.0), self.v_max)
        self.sddot = 0.0
        self._braking = False

    @property
    def done(self) -> bool:
        return self.s >= self.length - 1e-6

    @property
    def remaining_m(self) -> float:
        return self.length - self.s

    def update(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.length <= 1e-6 or self.done:
            self.s, self.sdot, self.sddot = self.length, self.end_speed if self.length > 1e-6 else 0.0, 0.0
            return self.end.copy(), self.u * self.sdot, np.zeros(3)
        v, a, A, J = self.sdot, self.sddot, self.a_max, self.j_max
        remaining = self.length - self.s
        # Brake when one more step without braking would leave too little room (decided
        # afresh each step, so the profile rides the braking curve down to the end).
        a_nb = _jerk_limited_step(v, a, self.v_max, A, J, dt)
        v_nb = v + 0.5 * (a + a_nb) * dt
        room = remaining - 0.5 * (v + v_nb) * dt
        self._braking = room < _braking_distance(v_nb, a_nb, self.end_speed, A, J)
        v_target = self.end_speed if self._braking else self.v_max
        a_new = _jerk_limited_step(v, a, v_target, A, J, dt)
        v_new = max(v + 0.5 * (a + a_new) * dt, 0.0)
        self.s += 0.5 * (v + v_new) * dt
        self.sdot, self.sddot = v_new, a_new
        if self.s >= self.length or (v_new < 1e-3 and remaining < 0.05):
            self.s, self.sdot, self.sddot = self.length, self.end_speed, 0.0
        return self.start + self.s * self.u, self.u * self.sdot, self.u * self.sddot


def _jerk_limited_step(v: float, a: float, v_target: float, A: float, J: float, dt: float) -> float:
    """Next acceleration when chasing v_target with acceleration A and jerk J: keep pushing
    while ramping the acceleration back to zero would still fall short (an S-curve)."""
    v_after_ramp = v + a * abs(a) / (2.0 * J)
    tol = J * dt * dt
    if v_after_ramp < v_target - tol:
        a_new = a + J * dt
    elif v_after_ramp > v_target + tol:
        a_new = a - J * dt
    else:
        a_new = a - math.copysign(min(J * dt, abs(a)), a)
    return min(max(a_new, -A), A)


def _braking_distance(v0: float, a0: float, v_end: float, A: float, J: float) -> float:
    """Distance covered slowing from speed v0 (acceleration a0) to v_end with acceleration
    a = 0 at the end, under deceleration limit A and jerk limit J: ramp down to -Ap, hold,
    ramp back to zero (the continuous version of `_jerk_limited_step`)."""
    dv = v0 - v_end
    if dv <= 0 and a0 <= 0:
        return 0.0
    Ap = min(A, math.sqrt(max(J * dv + 0.5 * a0 * a0, 0.0)))
    Ap = max(Ap, -a0)
    t1 = max((a0 + Ap) / J, 0.0)
    v1 = v0 + a0 * t1 - 0.5 * J * t1 * t1
    t3 = Ap / J
    v2 = v_end + 0.5 * Ap * Ap / J
    t2 = max((v1 - v2) / Ap, 0.0) if Ap > 0 else 0.0
    d1 = v0 * t1 + 0.5 * a0 * t1 * t1 - J * t1**3 / 6.0
    d2 = v1 * t2 - 0.5 * Ap * t2 * t2
    d3 = v2 * t3 - 0.5 * Ap * t3 * t3 + J * t3**3 / 6.0
    return d1 + d2 + d3


class Brake:
    """Decelerate from the current velocity at the acceleration limit, then hold."""

    def __init__(self, p: np.ndarray, v: np.ndarray, limits: NavLimits, decel_scale: float = 1.0):
        self.p = np.asarray(p, dtype=float).copy()
        self.v = np.asarray(v, dtype=float).copy()
        self.decel = np.array([limits.accel_xy_m_s2, limits.accel_xy_m_s2, limits.accel_z_m_s2]) * decel_scale

    @property
    def stopped(self) -> bool:
        return not np.any(self.v)

    def update(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = np.zeros(3)
        for i in range(3):
            if self.v[i] != 0.0:
                dv = self.decel[i] * dt
                a[i] = -math.copysign(self.decel[i], self.v[i])
                self.v[i] = 0.0 if abs(self.v[i]) <= dv else self.v[i] - math.copysign(dv, self.v[i])
                if self.v[i] == 0.0:
                    a[i] = 0.0
        self.p += self.v * dt
        return self.p.copy(), self.v.copy(), a


def stopping_point(p: np.ndarray, v: np.ndarray, limits: NavLimits) -> np.ndarray:
    """Where the vehicle comes to rest braking at the acceleration limits."""
    a = np.array([limits.accel_xy_m_s2, limits.accel_xy_m_s2, limits.accel_z_m_s2])
    return p + v * np.abs(v) / (2.0 * a)


class YawController:
    """Heading target slewed at a rate limit. ENU yaw (counter-clockwise from east)."""

    def __init__(self, yaw_rad: float):
        self.target = yaw_rad  # where the heading should end up
        self.current = yaw_rad  # the slewed command given to the controller
        self.rate_rad_s = math.radians(60.0)
        self.rate_cmd = 0.0
        self.direction = 0  # 0 shortest, +1 counter-clockwise, -1 clockwise (CONDITION_YAW)

    def reset(self, yaw_rad: float) -> None:
        self.target = self.current = yaw_rad
        self.rate_cmd, self.direction = 0.0, 0

    def set_target(self, yaw_rad: float, rate_rad_s: float | None = None, direction: int = 0) -> None:
        self.target = wrap_pi(yaw_rad)
        self.direction = direction
        if rate_rad_s is not None and rate_rad_s > 0:
            self.rate_rad_s = rate_rad_s

    @property
    def reached(self) -> bool:
        return abs(wrap_pi(self.target - self.current)) < math.radians(2.0)

    def update(self, dt: float, default_rate: float) -> tuple[float, float]:
        rate = self.rate_rad_s if self.rate_rad_s > 0 else default_rate
        err = wrap_pi(self.target - self.current)
        if self.direction > 0 and err < 0 and abs(err) > math.radians(2.0):
            err += 2 * math.pi
        elif self.direction < 0 and err > 0 and abs(err) > math.radians(2.0):
            err -= 2 * math.pi
        step = min(max(err, -rate * dt), rate * dt)
        if abs(err) <= rate * dt:
            self.direction = 0
        self.current = wrap_pi(self.current + step)
        self.rate_cmd = step / dt if dt > 0 else 0.0
        return self.current, self.rate_cmd


def make_target(
    p: np.ndarray | None, v: np.ndarray, a: np.ndarray, yaw: float, yaw_rate: float
) -> PositionTarget:
    return PositionTarget(
        p_world=None if p is None else p.copy(),
        v_world=v.copy(),
        a_world=a.copy(),
        yaw_rad=yaw,
        yaw_rate_rad_s=yaw_rate,
    )


def heading_to(p_from: np.ndarray, p_to: np.ndarray) -> float | None:
    """ENU yaw looking from one point to another (None when they coincide horizontally)."""
    dx, dy = float(p_to[0] - p_from[0]), float(p_to[1] - p_from[1])
    if math.hypot(dx, dy) < 0.5:
        return None
    return math.atan2(dy, dx)
