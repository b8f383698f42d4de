"""The vehicle flown by the autopilot through the Python API (no MAVLink): the truth given to
listeners is consistent with the dynamics, runs are repeatable with a seed, and the cascaded
controller flies realistic, accurate trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.autopilot.modes import CopterMode
from sim.clock import ClockConfig, ClockMode
from sim.config import FaultConfig, SimConfig
from sim.simulation import Simulation
from sim.state import SIM_EPOCH_NS


def _sim(seed: int = 0, **faults) -> Simulation:
    return Simulation(
        SimConfig(
            seed=seed, mavlink=None, clock=ClockConfig(mode=ClockMode.LOCKSTEP), faults=FaultConfig(**faults)
        )
    )


def _takeoff(sim: Simulation, alt: float = 10.0) -> None:
    ap = sim.autopilot
    sim.run_for(4.0)
    assert ap.set_mode(CopterMode.GUIDED)[0]
    assert ap.arm()[0]
    assert ap.takeoff(alt)[0]
    assert sim.run_for(30.0, until=lambda: ap.behaviour is not None and ap.behaviour.done)


def test_listener_truth_integrates_back_to_the_trajectory() -> None:
    sim = _sim()
    snaps = []
    _takeoff(sim)
    sim.add_listener(snaps.append)
    ap = sim.autopilot
    ap.guided_goto(np.array([25.0, 10.0, 14.0]))
    sim.run_for(6.0)
    ap.guided_goto(np.array([0.0, 20.0, 8.0]))  # turn mid-flight
    sim.run_for(6.0)
    t = np.array([s.t_ns for s in snaps]) * 1e-9
    assert np.all(np.diff([s.t_ns for s in snaps]) == 5_000_000)  # int64 ns, one per physics step
    p = np.array([s.vehicle.p_world for s in snaps])
    v = np.array([s.vehicle.v_world for s in snaps])
    a = np.array([s.vehicle.a_world for s in snaps])
    w = np.array([s.vehicle.omega_body for s in snaps])
    alpha = np.array([s.vehicle.alpha_body for s in snaps])
    dt = np.diff(t)[:, None]
    assert np.abs(a).max() > 1.0  # a real manoeuvre
    v_int = v[0] + np.cumsum(0.5 * (a[1:] + a[:-1]) * dt, axis=0)
    p_int = p[0] + np.cumsum(0.5 * (v[1:] + v[:-1]) * dt, axis=0)
    w_int = w[0] + np.cumsum(0.5 * (alpha[1:] + alpha[:-1]) * dt, axis=0)
    assert np.abs(v_int - v[1:]).max() < 2e-3
    assert np.abs(p_int - p[1:]).max() < 2e-3
    assert np.abs(w_int - w[1:]).max() < 1e-2  # alpha varies fast within a step (motor lag)
    # body rates integrate to the attitude (midpoint rule on SO(3))
    R = snaps[0].vehicle.R_world_body
    for k in range(1, len(snaps)):
        R = R * Rotation.from_rotvec(0.5 * (w[k - 1] + w[k]) * dt[k - 1, 0])
    err = (R.inv() * snaps[-1].vehicle.R_world_body).magnitude()
    assert err < 2e-3
    # gimbal and autopilot status ride along
    assert snaps[-1].autopilot.mode == "GUIDED" and snaps[-1].autopilot.armed
    assert math.isfinite(snaps[-1].autopilot.lat_deg)


def test_lockstep_is_deterministic_with_a_seed() -> None:
    def flight(seed: int) -> np.ndarray:
        sim = _sim(seed, wind_speed_m_s=4.0, wind_turbulence_m_s=1.0)
        out = []
        sim.add_listener(lambda s: out.append(np.r_[s.t_ns, s.vehicle.p_world, s.vehicle.a_world]))
        _takeoff(sim, 6.0)
        sim.autopilot.guided_goto(np.array([10.0, -5.0, 8.0]))
        sim.run_for(5.0)
        assert out[0][0] > SIM_EPOCH_NS
        return np.array(out)

    a, b, c = flight(3), flight(3), flight(4)
    np.testing.assert_array_equal(a, b)
    assert a.shape == c.shape and not np.array_equal(a, c)


def test_takeoff_goto_accuracy_speed_and_lean_limits() -> None:
    sim = _sim()
    ap = sim.autopilot
    _takeoff(sim, 10.0)
    z = sim.vehicle.p_world[2] - ap.home_world[2]
    assert z == pytest.approx(10.0, abs=1.0)  # truth vs the navigation estimate's error
    log = []
    sim.add_listener(
        lambda s: log.append(
            (s.vehicle.p_world.copy(), s.vehicle.v_world.copy(), s.vehicle.R_world_body.as_matrix()[2, 2])
        )
    )
    start = sim.vehicle.p_world.copy()
    goal = start + np.array([40.0, 0.0, 0.0])
    ap.guided_goto(ap.p_est + (goal - start))
    assert sim.run_for(40.0, until=lambda: ap.behaviour.done)
    sim.run_for(3.0)
    p = np.array([x[0] for x in log])
    v = np.array([x[1] for x in log])
    tilt = np.degrees(np.arccos(np.clip([x[2] for x in log], -1, 1)))
    speed_limit = ap.params["WPNAV_SPEED"] / 100.0
    assert np.hypot(v[:, 0], v[:, 1]).max() < speed_limit * 1.05
    assert np.hypot(v[:, 0], v[:, 1]).max() > speed_limit * 0.9  # it does reach cruise speed
    assert tilt.max() < ap.params["ANGLE_MAX"] / 100.0
    assert np.abs(p[:, 1] - start[1]).max() < 0.3  # straight track, no cross-track wander
    assert np.abs(p[:, 2] - start[2]).max() < 0.3
    assert p[:, 0].max() - goal[0] < 0.5  # little overshoot
    assert abs(p[-1, 0] - goal[0]) < 0.3


def test_position_hold_in_wind() -> None:
    sim = _sim(wind_speed_m_s=7.0, wind_from_deg=270.0, wind_turbulence_m_s=1.0)
    ap = sim.autopilot
    _takeoff(sim, 8.0)
    assert ap.set_mode(CopterMode.LOITER)[0]
    sim.run_for(10.0)  # integrators settle
    hold = ap.p_est.copy()
    errs = []
    sim.add_listener(lambda s: errs.append(np.linalg.norm(sim.autopilot.p_est - hold)))
    sim.run_for(30.0)
    assert max(errs) < 1.5
    # leaning into a wind from the west: the body z axis tilts west (negative x)
    assert sim.vehicle.R_world_body[0, 2] < -0.02
