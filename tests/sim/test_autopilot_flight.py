"""The autopilot's flight logic through its Python API (no link): arming checks, modes,
mission execution with every supported item, RTL and landing, parameters that change
behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.mission import MissionType
from sim.autopilot.modes import CopterMode
from sim.clock import ClockConfig, ClockMode
from sim.config import FaultConfig, SimConfig
from sim.simulation import Simulation
from sim.testing import mission_item


def _sim(**faults) -> Simulation:
    return Simulation(
        SimConfig(mavlink=None, clock=ClockConfig(mode=ClockMode.LOCKSTEP), faults=FaultConfig(**faults))
    )


def _texts(sim: Simulation) -> list[str]:
    return [e.text for e in sim.autopilot.events]


def _latlon(sim: Simulation, e: float, n: float, up: float = 0.0) -> tuple[float, float]:
    lat, lon, _ = sim.autopilot.origin.to_geodetic(np.array([e, n, up]))
    return lat, lon


def _upload(sim: Simulation, items) -> None:
    sim.autopilot.missions.replace(MissionType.MISSION, list(items))
    sim.autopilot.mission_uploaded(MissionType.MISSION)


def test_arming_checks() -> None:
    sim = _sim(gps_loss=True)
    ap = sim.autopilot
    sim.run_for(5.0)
    ap.set_mode(CopterMode.STABILIZE)
    ok, reason = ap.arm()
    assert not ok and reason == "PreArm: Need 3D Fix"
    assert "PreArm: Need 3D Fix" in _texts(sim)
    assert not ap.armed
    assert not ap.set_mode(CopterMode.GUIDED)[0]  # needs a position estimate
    assert ap.arm(force=True)[0]  # the 21196 override
    ap.disarm()
    sim = _sim()
    ap = sim.autopilot
    sim.run_for(5.0)
    _upload(
        sim, [mission_item(0, mav.MAV_CMD_NAV_WAYPOINT), mission_item(1, mav.MAV_CMD_NAV_TAKEOFF, alt_m=5)]
    )
    assert ap.set_mode(CopterMode.AUTO)[0]
    ok, reason = ap.arm()
    assert not ok and "not armable" in reason  # as ArduCopter: no arming in AUTO
    assert ap.set_mode(CopterMode.GUIDED)[0] and ap.arm()[0]
    ap.params.set("BATT_ARM_VOLT", 16.9)
    ap.disarm()
    ok, reason = ap.arm()
    assert not ok and "arming voltage" in reason
    ap.params.set("BATT_ARM_VOLT", 0.0)
    assert ap.arm()[0]
    sim.run_for(ap.params["DISARM_DELAY"] + 1.0)
    assert not ap.armed  # auto disarm: armed on the ground without taking off
    assert "Auto disarm: landed" in _texts(sim)


def test_mission_with_every_item_type() -> None:
    sim = _sim()
    ap = sim.autopilot
    sim.run_for(4.0)
    wp1, wp2, roi, land = _latlon(sim, 20, 0), _latlon(sim, 20, 20), _latlon(sim, 40, 40), _latlon(sim, 5, 15)
    items = [
        mission_item(0, mav.MAV_CMD_NAV_WAYPOINT),
        mission_item(1, mav.MAV_CMD_NAV_TAKEOFF, alt_m=8),
        mission_item(2, mav.MAV_CMD_DO_CHANGE_SPEED, params=(1, 3.0, -1, 0)),
        mission_item(3, mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, params=(2.5, 0, 1, 0)),
        mission_item(4, mav.MAV_CMD_NAV_WAYPOINT, *wp1, 10, params=(2.0, 1.0, 0, 0)),  # hold 2 s, radius 1 m
        mission_item(5, mav.MAV_CMD_CONDITION_YAW, params=(180.0, 45.0, 1, 0)),  # face south
        mission_item(6, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, params=(90.0, 0.0, 0, 0)),  # straight up
        mission_item(7, mav.MAV_CMD_NAV_LOITER_TIME, *wp1, 10, params=(4.0, 0, 0, 0)),
        mission_item(8, mav.MAV_CMD_DO_SET_ROI_LOCATION, *roi, 0),
        mission_item(9, mav.MAV_CMD_NAV_WAYPOINT, *wp2, 12),
        mission_item(10, mav.MAV_CMD_DO_JUMP, params=(9, 1, 0, 0)),  # fly wp2 once more
        mission_item(11, mav.MAV_CMD_DO_SET_ROI_NONE),
        mission_item(
            12,
            mav.MAV_CMD_DO_MOUNT_CONTROL,
            alt_m=mav.MAV_MOUNT_MODE_MAVLINK_TARGETING,
            params=(-30.0, 0, 0, 0),
        ),
        mission_item(13, mav.MAV_CMD_NAV_LAND, *land, 0),
    ]
    _upload(sim, items)
    assert ap.set_mode(CopterMode.GUIDED)[0] and ap.arm()[0]
    assert ap.start_mission()[0] and ap.mode is CopterMode.AUTO
    seen = {"speed": [], "yaw_at_hold": None, "pitch_at_hold": None, "roi_yaw_err": []}

    def watch(snap) -> None:
        v = snap.vehicle.v_world
        if ap.executor.nav_index in (4, 9):
            seen["speed"].append(math.hypot(v[0], v[1]))
        if ap.executor.nav_index == 4 and ap.executor._hold_until is not None:  # holding at wp 4
            seen["yaw_at_hold"] = sim.vehicle.yaw_rad
            seen["pitch_at_hold"] = snap.gimbal.pitch_rad
        if ap.executor.nav_index == 9 and ap.yaw_mode == "roi":
            d = ap.roi_world - ap.p_est
            seen["roi_yaw_err"].append(
                abs((math.atan2(d[1], d[0]) - sim.vehicle.yaw_rad + math.pi) % (2 * math.pi) - math.pi)
            )

    sim.add_listener(watch)
    assert sim.run_for(200.0, until=lambda: not ap.armed)
    reached = list(ap.reached)
    assert reached == [1, 4, 7, 9, 9, 13]  # nav items in order, wp 9 twice (DO_JUMP), then the end
    assert max(seen["speed"]) == pytest.approx(3.0, abs=0.25)  # DO_CHANGE_SPEED
    # the DO_/CONDITION_ items after wp 4 act while flying to it: facing south, looking up
    assert seen["yaw_at_hold"] == pytest.approx(-math.pi / 2, abs=0.05)  # CONDITION_YAW 180 = south
    assert seen["pitch_at_hold"] == pytest.approx(math.pi / 2, abs=0.02)
    assert np.median(seen["roi_yaw_err"][-50:]) < 0.1  # facing the ROI
    assert ap.cam_trigg_dist_m == 2.5 and ap.status().camera_trigger_distance_m == 2.5
    assert sim.vehicle.gimbal.pitch.target == pytest.approx(math.radians(-30))
    land_world = ap.origin.to_world(*land, 0.0)
    assert np.hypot(*(sim.vehicle.p_world[:2] - land_world[:2])) < 1.5
    assert sim.vehicle.on_ground and ap.landed
    assert "Mission complete" in _texts(sim)


def test_rtl_climbs_returns_and_lands_at_home() -> None:
    sim = _sim()
    ap = sim.autopilot
    sim.run_for(4.0)
    ap.params.set("RTL_ALT", 2000)  # 20 m
    ap.set_mode(CopterMode.GUIDED)
    ap.arm()
    ap.takeoff(6.0)
    sim.run_for(10.0)
    ap.guided_goto(ap.home_world + np.array([30.0, -20.0, 6.0]))
    sim.run_for(20.0)
    max_alt = []
    sim.add_listener(lambda s: max_alt.append(s.vehicle.p_world[2]))
    assert ap.set_mode(CopterMode.RTL)[0]
    assert sim.run_for(120.0, until=lambda: not ap.armed)
    assert max(max_alt) == pytest.approx(20.0, abs=1.5)
    assert np.hypot(*(sim.vehicle.p_world[:2] - ap.home_world[:2])) < 1.5
    assert sim.vehicle.on_ground


def test_loiter_brake_land_and_mission_restart() -> None:
    sim = _sim()
    ap = sim.autopilot
    sim.run_for(4.0)
    _upload(
        sim,
        [
            mission_item(0, mav.MAV_CMD_NAV_WAYPOINT),
            mission_item(1, mav.MAV_CMD_NAV_TAKEOFF, alt_m=5),
            mission_item(2, mav.MAV_CMD_NAV_WAYPOINT, *_latlon(sim, 30, 0), 5),
            mission_item(3, mav.MAV_CMD_NAV_WAYPOINT, *_latlon(sim, 0, 0), 5),
        ],
    )
    ap.set_mode(CopterMode.GUIDED)
    ap.arm()
    ap.start_mission()
    assert sim.run_for(60.0, until=lambda: ap.executor.complete)
    assert ap.mode is CopterMode.AUTO and not ap.landed  # holds at the last waypoint
    assert ap.start_mission()[0]  # a completed mission restarts from the beginning
    assert ap.executor.nav_index == 1
    assert sim.run_for(20.0, until=lambda: np.linalg.norm(sim.vehicle.v_world) > 3.0)
    assert ap.executor.nav_index == 2
    assert ap.set_mode(CopterMode.BRAKE)[0]
    speed0 = np.linalg.norm(sim.vehicle.v_world)
    sim.run_for(3.0)
    assert speed0 > 2.0 and np.linalg.norm(sim.vehicle.v_world) < 0.3  # stopped within 3 s
    assert ap.set_mode(CopterMode.LOITER)[0]
    hold = sim.vehicle.p_world.copy()
    sim.run_for(10.0)
    assert np.linalg.norm(sim.vehicle.p_world - hold) < 0.5
    assert ap.set_mode(CopterMode.LAND)[0]
    assert sim.run_for(30.0, until=lambda: not ap.armed)
    assert np.hypot(*(sim.vehicle.p_world[:2] - hold[:2])) < 1.0


def test_stabilize_without_pilot_comes_down_and_disarm_in_flight_needs_force() -> None:
    sim = _sim()
    ap = sim.autopilot
    sim.run_for(4.0)
    ap.set_mode(CopterMode.GUIDED)
    ap.arm()
    ap.takeoff(5.0)
    sim.run_for(10.0)
    ok, reason = ap.disarm()
    assert not ok and "flying" in reason
    assert ap.set_mode(CopterMode.STABILIZE)[0]  # no RC: throttle at minimum
    sim.run_for(10.0)
    assert sim.vehicle.on_ground and ap.landed
