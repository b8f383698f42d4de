"""Rigid-body quadrotor dynamics: rotorpy's `Multirotor` model, integrated with a fixed-step RK4.

rotorpy's own `Multirotor.step` calls `scipy.integrate.solve_ivp` (adaptive RK45) every step,
about 4 ms per call here, and its `_s_dot_fn` costs ~120 us: too slow for a simulator that
must run many times faster than real time. `QuadrotorDynamics.derivative` evaluates exactly
rotorpy's state derivative (thrust, rotor drag, induced inflow, translational lift, parasitic
drag, motor lag, ground contact) from rotorpy's own parameters, and `step` integrates it with
classical RK4 at the physics rate. tests/sim/test_vehicle_dynamics.py checks the derivative
against rotorpy's `_s_dot_fn` to machine precision.

State vector (rotorpy's layout): p (3, m, world ENU), v (3, m/s), q (4, x y z w, body FLU ->
world), omega (3, rad/s, body), wind (3, m/s, world), rotor speeds (4, rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from sim.vehicle._rotorpy import Multirotor, quat_dot
from sim.vehicle.airframe import AirframeConfig

GRAVITY_M_S2 = 9.81  # rotorpy's value, so hover thrust matches its model
STATE_SIZE = 20
P, V, Q, W, WIND, ROTORS = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13), slice(13, 16), slice(16, 20)


try:  # scipy's own rotation code without its array-API dispatch (10x faster on one rotation)
    from scipy.spatial.transform import _rotation_cy

    def quat_to_matrix(q: np.ndarray) -> np.ndarray:
        """Rotation matrix of a quaternion (x, y, z, w), normalised first, via scipy."""
        return _rotation_cy.as_matrix((q / math.sqrt(q @ q)).reshape(1, 4))[0]

except ImportError:  # pragma: no cover - a scipy without the private backend

    def quat_to_matrix(q: np.ndarray) -> np.ndarray:
        """Rotation matrix of a quaternion (x, y, z, w), normalised first, via scipy."""
        return Rotation.from_quat(q).as_matrix()


@dataclass
class StateDerivative:
    """Accelerations at a state (what an ideal IMU at the centre of mass senses, plus gravity)."""

    a_world: np.ndarray  # (3,) m/s^2
    alpha_body: np.ndarray  # (3,) rad/s^2


class QuadrotorDynamics:
    """rotorpy's quadrotor model with fixed-step RK4 integration and ground contact at z = 0."""

    def __init__(self, airframe: AirframeConfig):
        self.airframe = airframe
        # rotorpy's model holds the parameters and the ground-contact handling; enable_ground
        # gives the normal force in the derivative and the clamp/friction after each step.
        self.model = Multirotor(
            airframe.rotorpy_params(),
            control_abstraction="cmd_motor_speeds",
            aero=airframe.aero,
            enable_ground=True,
        )
        m = self.model
        self.mass_kg = m.mass
        self.inertia = m.inertia
        self.inv_inertia = m.inv_inertia
        self.rotor_geometry = m.rotor_geometry  # (4, 3) rotor hubs in body axes
        self.TM_to_f = m.TM_to_f  # [thrust, Mx, My, Mz] -> rotor thrusts
        self.f_to_TM = m.f_to_TM
        # Plain-float copies of rotorpy's constants for the derivative.
        self._geometry = [tuple(r) for r in m.rotor_geometry.tolist()]
        self._k_m_dir_list = (m.rotor_dir * m.k_m).tolist()
        self._weight_n = float(m.mass * m.g)
        self._k_eta, self._k_d, self._k_z = float(m.k_eta), float(m.k_d), float(m.k_z)
        self._k_h, self._k_flap = float(m.k_h), float(m.k_flap)
        self._drag = (float(m.c_Dx), float(m.c_Dy), float(m.c_Dz))
        self._inertia_list = m.inertia.tolist()
        self._inv_inertia_list = m.inv_inertia.tolist()
        self._inv_tau_m = 1.0 / m.tau_m
        self.rotor_speed_min = m.rotor_speed_min
        self.rotor_speed_max = m.rotor_speed_max

    # ------------------------------------------------------------------ state helpers
    @staticmethod
    def initial_state(p_world: np.ndarray, yaw_rad: float, rotor_speed_rad_s: float = 0.0) -> np.ndarray:
        s = np.zeros(STATE_SIZE)
        s[P] = p_world
        s[Q] = Rotation.from_euler("z", yaw_rad).as_quat()
        s[ROTORS] = rotor_speed_rad_s
        return s

    def on_ground(self, s: np.ndarray) -> bool:
        return bool(self.model._on_ground({"x": s[P]}))

    # ------------------------------------------------------------------ model
    def derivative(self, s: np.ndarray, cmd_rotor_speeds: np.ndarray) -> np.ndarray:
        """ds/dt, identical to rotorpy's `Multirotor._s_dot_fn` (with ground contact).

        The wrench of rotorpy's `compute_body_wrench` (thrust, rotor drag, induced inflow,
        translational lift, flapping, parasitic drag) is written out on plain floats for the
        four rotors: numpy's per-call overhead dominates on arrays this small."""
        (_, _, pz, vx, vy, vz, _, _, _, _, wx, wy, wz, ux, uy, uz, *rotor) = s.tolist()
        q = s[Q]
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = quat_to_matrix(q).tolist()
        # Airspeed in the body frame, R^T (v - wind).
        dx, dy, dz = vx - ux, vy - uy, vz - uz
        ax = r00 * dx + r10 * dy + r20 * dz
        ay = r01 * dx + r11 * dy + r21 * dz
        az = r02 * dx + r12 * dy + r22 * dz
        fx = fy = fz = mx = my = mz = 0.0
        aero = self.model.aero
        k_eta, k_d, k_z, k_h, k_flap = self._k_eta, self._k_d, self._k_z, self._k_h, self._k_flap
        for (rx, ry, rz), km_dir, w in zip(self._geometry, self._k_m_dir_list, rotor, strict=True):
            thrust = k_eta * w * w
            if aero:
                lx = ax + wy * rz - wz * ry  # airspeed at the hub: body airspeed + omega x r
                ly = ay + wz * rx - wx * rz
                lz = az + wx * ry - wy * rx
                Fx, Fy = -k_d * w * lx, -k_d * w * ly
                Fz = thrust - k_z * w * lz + k_h * (lx * lx + ly * ly)
                if k_flap:
                    mx -= k_flap * w * ly
                    my += k_flap * w * lx
            else:
                Fx = Fy = 0.0
                Fz = thrust
            fx += Fx
            fy += Fy
            fz += Fz
            mx += ry * Fz - rz * Fy
            my += rz * Fx - rx * Fz
            mz += rx * Fy - ry * Fx + km_dir * w * w
        if aero:
            speed = math.sqrt(ax * ax + ay * ay + az * az)
            fx -= speed * self._drag[0] * ax
            fy -= speed * self._drag[1] * ay
            fz -= speed * self._drag[2] * az
        # Force in the world frame, gravity, ground reaction (pushes back, never pulls).
        Fwx = r00 * fx + r01 * fy + r02 * fz
        Fwy = r10 * fx + r11 * fy + r12 * fz
        Fwz = r20 * fx + r21 * fy + r22 * fz - self._weight_n
        if pz <= 0.001 and Fwz < 0.0:
            Fwz = 0.0
        inv_m = 1.0 / self.mass_kg
        # Euler's equation: I w_dot = M - w x (I w)
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = self._inertia_list
        hx = i00 * wx + i01 * wy + i02 * wz
        hy = i10 * wx + i11 * wy + i12 * wz
        hz = i20 * wx + i21 * wy + i22 * wz
        tx, ty, tz = mx - (wy * hz - wz * hy), my - (wz * hx - wx * hz), mz - (wx * hy - wy * hx)
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self._inv_inertia_list
        qd = quat_dot(q, s[W])
        inv_tau = self._inv_tau_m
        return np.array(
            [
                vx,
                vy,
                vz,
                Fwx * inv_m,
                Fwy * inv_m,
                Fwz * inv_m,
                qd[0],
                qd[1],
                qd[2],
                qd[3],
                j00 * tx + j01 * ty + j02 * tz,
                j10 * tx + j11 * ty + j12 * tz,
                j20 * tx + j21 * ty + j22 * tz,
                0.0,
                0.0,
                0.0,
                *(inv_tau * (c - w) for c, w in zip(cmd_rotor_speeds.tolist(), rotor, strict=True)),
            ]
        )

    def step(
        self, s: np.ndarray, cmd_rotor_speeds: np.ndarray, dt_s: float, ds: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, StateDerivative]:
        """One RK4 step with the rotor-speed command held; quaternion renormalised, ground
        contact applied as rotorpy does (clamp to z = 0, friction, level attitude).

        `ds` may carry the derivative at `s` from the previous step (only its rotor part
        depends on the command, and it is recomputed). Returns the new state, the derivative
        there, and the true linear (world) and angular (body) accelerations (on ground contact:
        the mean over the step, as the contact acts as an impulse)."""
        cmd = np.minimum(np.maximum(cmd_rotor_speeds, self.rotor_speed_min), self.rotor_speed_max)
        if ds is None:
            k1 = self.derivative(s, cmd)
        else:
            k1 = ds.copy()
            k1[ROTORS] = self._inv_tau_m * (cmd - s[ROTORS])
        k2 = self.derivative(s + 0.5 * dt_s * k1, cmd)
        k3 = self.derivative(s + 0.5 * dt_s * k2, cmd)
        k4 = self.derivative(s + dt_s * k3, cmd)
        s_next = s + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        s_next[Q] /= math.sqrt(s_next[Q] @ s_next[Q])
        s_next[ROTORS] = np.minimum(np.maximum(s_next[ROTORS], self.rotor_speed_min), self.rotor_speed_max)
        if s_next[2] > 0.001:
            ds_next = self.derivative(s_next, cmd)
            return s_next, ds_next, StateDerivative(ds_next[V], ds_next[W])
        state = self.model._handle_vehicle_on_ground(Multirotor._unpack_state(s_next))
        s_next = Multirotor._pack_state(state)
        # The contact is an impulse (touchdown, friction): report the step's mean accelerations
        # so that an IMU built from them still integrates to the velocity.
        accel = StateDerivative((s_next[V] - s[V]) / dt_s, (s_next[W] - s[W]) / dt_s)
        return s_next, self.derivative(s_next, cmd), accel

    def accelerations(self, s: np.ndarray) -> StateDerivative:
        """True linear (world) and angular (body) acceleration at state s. They depend only on
        the state (rotor speeds are state), not on the next command."""
        ds = self.derivative(s, s[ROTORS])
        return StateDerivative(ds[V].copy(), ds[W].copy())
