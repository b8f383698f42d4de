"""The quadrotor dynamics: rotorpy's model exactly, integrated accurately, and the truth that
listeners get is consistent with it (an IMU built from it integrates back to the path)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.vehicle.airframe import AirframeConfig
from sim.vehicle.dynamics import QuadrotorDynamics, quat_to_matrix


def _random_state(rng: np.random.Generator, i: int, z: float) -> np.ndarray:
    s = np.zeros(20)
    s[0:3] = rng.normal(size=3) + np.array([0.0, 0.0, z])
    s[3:6] = rng.normal(size=3) * 3
    s[6:10] = Rotation.random(random_state=i).as_quat() * rng.uniform(0.9, 1.1)  # RK4 stages are not unit
    s[10:13] = rng.normal(size=3)
    s[13:16] = rng.normal(size=3) * 2
    s[16:] = rng.uniform(0, 1000, 4)
    return s


@pytest.mark.parametrize("aero", [True, False])
@pytest.mark.parametrize("k_flap", [0.0, 2e-4])
def test_derivative_is_rotorpys(aero: bool, k_flap: float) -> None:
    dyn = QuadrotorDynamics(AirframeConfig(aero=aero))
    dyn.model.k_flap = dyn._k_flap = k_flap
    rng = np.random.default_rng(1)
    for i in range(40):
        s = _random_state(rng, i, z=5.0 if i % 3 else 0.0)  # every third one on the ground
        cmd = rng.uniform(0, 1000, 4)
        ours = dyn.derivative(s, cmd)
        theirs = dyn.model._s_dot_fn(0.0, s, cmd)
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-10)


def test_quat_to_matrix_matches_scipy() -> None:
    for i in range(20):
        q = Rotation.random(random_state=i).as_quat() * (0.5 + i * 0.1)
        np.testing.assert_allclose(quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-14)


def test_hover_holds_and_free_fall_is_exact() -> None:
    af = AirframeConfig(aero=False)
    dyn = QuadrotorDynamics(af)
    w = af.hover_rotor_speed_rad_s
    s = dyn.initial_state(np.array([1.0, 2.0, 20.0]), 0.7, w)
    ds = None
    for _ in range(400):
        s, ds, _ = dyn.step(s, np.full(4, w), 0.005, ds)
    np.testing.assert_allclose(s[0:3], [1.0, 2.0, 20.0], atol=1e-9)
    # Motors off: the rotors spin down with the motor lag, then the vehicle falls freely.
    s = dyn.initial_state(np.array([0.0, 0.0, 100.0]), 0.0, 0.0)
    ds = None
    for _ in range(400):  # 2 s
        s, ds, accel = dyn.step(s, np.zeros(4), 0.005, ds)
    assert s[2] == pytest.approx(100.0 - 0.5 * 9.81 * 2.0**2, abs=1e-9)
    np.testing.assert_allclose(accel.a_world, [0.0, 0.0, -9.81], atol=1e-12)


def test_rk4_converges_to_solve_ivp() -> None:
    """A manoeuvring step sequence: RK4 at 200 Hz agrees with rotorpy's adaptive RK45 step."""
    af = AirframeConfig()
    dyn = QuadrotorDynamics(af)
    dyn.model.integrator_kwargs = {"method": "RK45", "rtol": 1e-10, "atol": 1e-10}
    rng = np.random.default_rng(3)
    s = dyn.initial_state(np.array([0.0, 0.0, 30.0]), 0.2, af.hover_rotor_speed_rad_s)
    s[3:6] = [2.0, -1.0, 0.5]
    s[13:16] = [3.0, 1.0, 0.0]
    state = {
        "x": s[0:3],
        "v": s[3:6],
        "q": s[6:10],
        "w": s[10:13],
        "wind": s[13:16],
        "rotor_speeds": s[16:20],
    }
    for _ in range(100):
        cmd = af.hover_rotor_speed_rad_s + rng.uniform(-60, 60, 4)
        s, _, _ = dyn.step(s, cmd, 0.005)
        state = dyn.model.step({k: v.copy() for k, v in state.items()}, {"cmd_motor_speeds": cmd}, 0.005)
    np.testing.assert_allclose(s[0:3], state["x"], atol=1e-5)
    np.testing.assert_allclose(s[3:6], state["v"], atol=1e-5)
    np.testing.assert_allclose(s[10:13], state["w"], atol=1e-4)


def test_ground_contact_holds_and_reports_the_impulse() -> None:
    af = AirframeConfig()
    dyn = QuadrotorDynamics(af)
    s = dyn.initial_state(np.array([0.0, 0.0, 0.05]), 0.0, 0.3 * af.hover_rotor_speed_rad_s)
    s[5] = -0.5  # descending onto the ground
    ds = None
    a_prev = dyn.accelerations(s).a_world
    contacts = 0
    for _ in range(200):
        v_before = s[3:6].copy()
        s, ds, accel = dyn.step(s, np.full(4, 0.3 * af.hover_rotor_speed_rad_s), 0.005, ds)
        if s[2] <= 0.001:  # on the ground: the step's mean acceleration, v_after = v_before + a dt
            contacts += 1
            np.testing.assert_allclose(v_before + accel.a_world * 0.005, s[3:6], atol=1e-9)
        else:  # airborne: instantaneous accelerations, trapezoidal integration holds to O(dt^3)
            np.testing.assert_allclose(v_before + 0.5 * (a_prev + accel.a_world) * 0.005, s[3:6], atol=1e-4)
        a_prev = accel.a_world
    assert contacts > 150
    assert s[2] == pytest.approx(0.0)
    np.testing.assert_allclose(s[3:6], 0.0, atol=1e-9)
