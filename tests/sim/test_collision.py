"""Collisions with the structure: a flight straight through a pier crashes (announced, disarmed,
the vehicle stopped at the pier and fallen to the ground); without a world nothing is detected;
the swept-sphere detector finds contacts at the vehicle's radius and none further out."""

from __future__ import annotations

import numpy as np
import pytest

from sim.autopilot.modes import CopterMode
from sim.clock import ClockConfig, ClockMode
from sim.collision import CollisionConfig, CollisionDetector
from sim.config import SimConfig
from sim.simulation import Simulation
from sim.world import BridgeWorld


@pytest.fixture(scope="module")
def world() -> BridgeWorld:
    return BridgeWorld()


def _fly_through_pier(world: BridgeWorld, collisions: CollisionDetector | None) -> tuple[Simulation, list]:
    """GUIDED: take off, go west of pier1, then fly east straight through it at 2.5 m."""
    cfg = SimConfig(clock=ClockConfig(mode=ClockMode.LOCKSTEP), mavlink=None)
    sim = Simulation(cfg, world.sky_visibility, collisions=collisions)
    seen = []
    sim.add_collision_listener(seen.append)
    ap = sim.autopilot
    assert sim.run_for(30.0, until=lambda: ap.position_ok)
    assert ap.set_mode(CopterMode.GUIDED)[0] and ap.arm()[0] and ap.takeoff(2.5)[0]
    assert sim.run_for(20.0, until=lambda: ap.p_est[2] > 2.3)
    pier = world.element("pier1")
    yc = 0.5 * (pier.y0 + pier.y1)
    west, east = np.array([pier.x0 - 3.0, yc, 2.5]), np.array([pier.x1 + 3.0, yc, 2.5])
    assert ap.guided_goto(west)[0]
    sim.run_for(30.0, until=lambda: np.linalg.norm(sim.vehicle.p_world[:2] - west[:2]) < 0.3)
    assert ap.guided_goto(east)[0]
    sim.run_for(20.0, until=lambda: not ap.armed or np.linalg.norm(sim.vehicle.p_world[:2] - east[:2]) < 0.3)
    sim.run_for(4.0)  # it falls
    return sim, seen


def test_a_flight_through_a_pier_crashes(world):
    sim, seen = _fly_through_pier(world, CollisionDetector(world))
    pier = world.element("pier1")
    assert len(sim.collisions) == 1 and seen == sim.collisions
    c = sim.collisions[0]
    assert c.element == "pier1" and c.face == "pier1/-x" and c.speed_m_s > 0.5
    assert c.p_world[0] == pytest.approx(pier.x0 - 0.35, abs=0.02)  # stopped at its radius from the face
    texts = [e.text for e in sim.autopilot.events]
    assert any(t.startswith("Crash: hit pier1") for t in texts) and "Disarming motors" in texts
    assert not sim.autopilot.armed
    p = sim.vehicle.p_world
    assert p[2] == pytest.approx(0.0, abs=0.05)  # fell to the ground in front of the pier
    assert pier.x0 - 1.0 < p[0] < pier.x0
    d = c.to_dict()
    assert d["element"] == "pier1" and len(d["p_world_m"]) == 3 and d["t_ns"] == c.t_ns


def test_without_a_world_the_vehicle_flies_through(world):
    sim, seen = _fly_through_pier(world, None)
    assert sim.collisions == [] and seen == []
    assert sim.autopilot.armed
    assert sim.vehicle.p_world[0] > world.element("pier1").x1 + 2.0  # on the far side


def test_sweep_finds_contacts_at_the_radius(world):
    det = CollisionDetector(world, CollisionConfig(radius_m=0.35))
    pier = world.element("pier1")
    yc, z = 0.5 * (pier.y0 + pier.y1), 2.0
    far = np.array([pier.x0 - 5.0, yc, z])
    assert det.sweep(far, far + np.array([0.01, 0, 0])) is None
    queries = det.queries
    assert det.sweep(far, far + np.array([0.01, 0, 0])) is None and det.queries == queries  # far: no query
    det.reset()
    near = np.array([pier.x0 - 0.40, yc, z])
    assert det.sweep(near - [0.01, 0, 0], near) is None  # 0.40 m away: clear
    hit = det.sweep(near, near + np.array([0.1, 0, 0]))  # sweeps to 0.30 m
    assert hit is not None and hit.element == "pier1" and hit.distance_m < 0.35
    np.testing.assert_allclose(hit.normal_world, [-1.0, 0.0, 0.0], atol=1e-6)
    # a long step through the pier is caught (no tunnelling)
    det.reset()
    assert det.sweep(far, np.array([pier.x1 + 5.0, yc, z])) is not None
    # the ground is not a collision
    det.reset()
    assert det.sweep(np.array([0.0, 0.0, 0.05]), np.array([0.0, 0.0, 0.0])) is None
