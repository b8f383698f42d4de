"""Kinematics of the sensor head (stereo pair + IMU) on the 2-axis gimbal, from a `SimSnapshot`.

The head IMU sits on the gimbal pivot, at a fixed lever arm from the vehicle's
centre of mass (vehicle FLU). The head's orientation in the world is yaw
(vehicle heading + gimbal yaw) then pitch (gimbal, earth-stabilised, positive
up), roll 0: R_world_head = Rz(yaw) Ry(-pitch). Angular velocity and specific
force follow analytically from the snapshot's v, a, omega, alpha and the gimbal
rates, so integrating a noiseless IMU reproduces the head's trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydantic import BaseModel, ConfigDict
from scipy.spatial.transform import Rotation, Slerp

from sim.state import GimbalState, SimSnapshot, VehicleState

E_Z = np.array([0.0, 0.0, 1.0])


class HeadConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    pivot_in_body_m: tuple[float, float, float] = (0.12, 0.0, -0.08)  # gimbal pivot from the CoM, vehicle FLU


@dataclass
class HeadState:
    t_ns: int
    p_world: np.ndarray  # (3,) head IMU (gimbal pivot) position, m
    v_world: np.ndarray  # (3,) m/s
    a_world: np.ndarray  # (3,) m/s^2 (kinematic acceleration, no gravity)
    R_world_head: Rotation
    omega_head: np.ndarray  # (3,) rad/s, angular velocity in the head frame
    yaw_rad: float  # head heading (ENU, counter-clockwise from east)
    pitch_rad: float  # head pitch above the horizon

    @property
    def omega_world(self) -> np.ndarray:
        return self.R_world_head.apply(self.omega_head)

    def T_world_head(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_world_head.as_matrix()
        T[:3, 3] = self.p_world
        return T


def vehicle_yaw_and_rate(v: VehicleState) -> tuple[float, float]:
    """Heading of the body x axis in the world (ENU angle) and its time derivative."""
    h = v.R_world_body.apply([1.0, 0.0, 0.0])
    omega_w = v.R_world_body.apply(v.omega_body)
    hdot = np.cross(omega_w, h)
    n2 = h[0] ** 2 + h[1] ** 2
    if n2 < 1e-12:
        raise ValueError("vehicle heading undefined (body x axis vertical)")
    return float(np.arctan2(h[1], h[0])), float((h[0] * hdot[1] - h[1] * hdot[0]) / n2)


def head_state(snap: SimSnapshot, config: HeadConfig | None = None) -> HeadState:
    cfg = config or HeadConfig()
    v, g = snap.vehicle, snap.gimbal
    yaw_v, yaw_v_rate = vehicle_yaw_and_rate(v)
    yaw = yaw_v + g.yaw_rad
    yaw_rate = yaw_v_rate + g.yaw_rate_rad_s
    pitch, pitch_rate = g.pitch_rad, g.pitch_rate_rad_s
    R_wh = Rotation.from_euler("ZY", [yaw, -pitch])
    # omega_world = yaw_rate e_z + Rz(yaw) (-pitch_rate e_y)
    omega_w = yaw_rate * E_Z + Rotation.from_euler("Z", yaw).apply([0.0, -pitch_rate, 0.0])
    r_w = v.R_world_body.apply(np.asarray(cfg.pivot_in_body_m))
    w_b = v.R_world_body.apply(v.omega_body)
    al_b = v.R_world_body.apply(v.alpha_body)
    p = v.p_world + r_w
    vel = v.v_world + np.cross(w_b, r_w)
    acc = v.a_world + np.cross(al_b, r_w) + np.cross(w_b, np.cross(w_b, r_w))
    return HeadState(int(snap.t_ns), p, vel, acc, R_wh, R_wh.inv().apply(omega_w), float(yaw), float(pitch))


def check_snapshot(snap: SimSnapshot) -> str | None:
    """Name of the first non-finite field of a snapshot, or None."""
    v = snap.vehicle
    for name in ("p_world", "v_world", "a_world", "omega_body", "alpha_body"):
        if not np.all(np.isfinite(getattr(v, name))):
            return f"vehicle.{name}"
    if not np.all(np.isfinite(v.R_world_body.as_quat())):
        return "vehicle.R_world_body"
    for name in ("pitch_rad", "yaw_rad", "pitch_rate_rad_s", "yaw_rate_rad_s"):
        if not np.isfinite(getattr(snap.gimbal, name)):
            return f"gimbal.{name}"
    return None


def _hermite5(t: float, h: float, x0, v0, a0, x1, v1, a1):
    """Quintic Hermite value, first and second derivative at t in [0, h]."""
    s = t / h
    h00 = 1 - 10 * s**3 + 15 * s**4 - 6 * s**5
    h10 = s - 6 * s**3 + 8 * s**4 - 3 * s**5
    h20 = 0.5 * s**2 - 1.5 * s**3 + 1.5 * s**4 - 0.5 * s**5
    h01 = 10 * s**3 - 15 * s**4 + 6 * s**5
    h11 = -4 * s**3 + 7 * s**4 - 3 * s**5
    h21 = 0.5 * s**3 - s**4 + 0.5 * s**5
    d = [
        (-30 * s**2 + 60 * s**3 - 30 * s**4) / h,
        (1 - 18 * s**2 + 32 * s**3 - 15 * s**4) / h,
        (s - 4.5 * s**2 + 6 * s**3 - 2.5 * s**4) / h,
        (30 * s**2 - 60 * s**3 + 30 * s**4) / h,
        (-12 * s**2 + 28 * s**3 - 15 * s**4) / h,
        (1.5 * s**2 - 4 * s**3 + 2.5 * s**4) / h,
    ]
    dd = [
        (-60 * s + 180 * s**2 - 120 * s**3) / h**2,
        (-36 * s + 96 * s**2 - 60 * s**3) / h**2,
        (1 - 9 * s + 18 * s**2 - 10 * s**3) / h**2,
        (60 * s - 180 * s**2 + 120 * s**3) / h**2,
        (-24 * s + 84 * s**2 - 60 * s**3) / h**2,
        (3 * s - 12 * s**2 + 10 * s**3) / h**2,
    ]
    coef = [x0, v0 * h, a0 * h * h, x1, v1 * h, a1 * h * h]
    base = [h00, h10, h20, h01, h11, h21]
    val = sum(b * c for b, c in zip(base, coef, strict=True))
    der = sum(b * c for b, c in zip(d, coef, strict=True))
    acc = sum(b * c for b, c in zip(dd, coef, strict=True))
    return val, der, acc


def interpolate_snapshot(s0: SimSnapshot, s1: SimSnapshot, t_ns: int) -> SimSnapshot:
    """The state at t_ns between two physics steps: position quintic in (p, v, a), rotation slerp,
    rates linear, gimbal angles cubic in (angle, rate)."""
    h = (s1.t_ns - s0.t_ns) * 1e-9
    t = (t_ns - s0.t_ns) * 1e-9
    if not (0.0 <= t <= h) or h <= 0:
        raise ValueError("interpolation time outside the two snapshots")
    a, b = s0.vehicle, s1.vehicle
    p, v, acc = _hermite5(t, h, a.p_world, a.v_world, a.a_world, b.p_world, b.v_world, b.a_world)
    f = t / h
    rots = Rotation.concatenate([a.R_world_body, b.R_world_body])
    R = Slerp([0.0, h], rots)([t])[0]
    veh = VehicleState(
        p, v, acc, R, (1 - f) * a.omega_body + f * b.omega_body, (1 - f) * a.alpha_body + f * b.alpha_body
    )
    ga, gb = s0.gimbal, s1.gimbal

    def cubic(x0, d0, x1, d1):
        s = f
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        x = h00 * x0 + h10 * h * d0 + h01 * x1 + h11 * h * d1
        dx = (
            (6 * s**2 - 6 * s) * x0
            + (3 * s**2 - 4 * s + 1) * h * d0
            + (-6 * s**2 + 6 * s) * x1
            + (3 * s**2 - 2 * s) * h * d1
        ) / h
        return float(x), float(dx)

    pitch, pitch_rate = cubic(ga.pitch_rad, ga.pitch_rate_rad_s, gb.pitch_rad, gb.pitch_rate_rad_s)
    dyaw = np.angle(np.exp(1j * (gb.yaw_rad - ga.yaw_rad)))
    yaw, yaw_rate = cubic(ga.yaw_rad, ga.yaw_rate_rad_s, ga.yaw_rad + dyaw, gb.yaw_rate_rad_s)
    gim = GimbalState(pitch, yaw, pitch_rate, yaw_rate)
    return replace(s1 if f >= 0.5 else s0, t_ns=int(t_ns), vehicle=veh, gimbal=gim)
