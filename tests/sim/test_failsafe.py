"""Each failsafe fires, is announced by STATUSTEXT, and the vehicle ends landed at home:
low and critical battery, lost ground station, geofence (cylinder, altitude, uploaded
polygon), GPS denied too long; arming is refused without a GPS fix, with the reason."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.server import MavlinkConfig
from sim.clock import ClockConfig, ClockMode
from sim.config import FaultConfig, SimConfig
from sim.sitl import Sitl
from sim.testing import GroundStation, mission_item

pytestmark = pytest.mark.timeout(240)
RTL, LAND = 6, 9


def _config(port: int, speedup: float = 12.0, battery_soc: float = 1.0, **faults) -> SimConfig:
    cfg = SimConfig(
        clock=ClockConfig(mode=ClockMode.LOCKSTEP, speedup=speedup),
        mavlink=MavlinkConfig(port=port),
        faults=FaultConfig(**faults),
    )
    cfg.vehicle.battery.initial_soc = battery_soc
    return cfg


def _fly_out(
    gcs: GroundStation, sitl: Sitl, offset_enu: tuple[float, float, float], alt: float = 10.0
) -> None:
    """Take off in GUIDED and go to home + offset (ENU, m)."""
    gcs.wait_ready()
    assert gcs.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
    assert gcs.arm() == mav.MAV_RESULT_ACCEPTED
    assert gcs.takeoff(alt) == mav.MAV_RESULT_ACCEPTED
    gcs.wait_until(lambda: gcs.relative_alt_m > alt - 1.0, 60, "take-off")
    e, n, up = offset_enu
    gcs.send(
        gcs.conn.mav.set_position_target_local_ned_encode(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b110111111000, n, e, -(alt + up), 0, 0, 0, 0, 0, 0, 0, 0
        )
    )


def _landed_at_home(gcs: GroundStation, sitl: Sitl, timeout: float = 150.0) -> None:
    gcs.wait_disarmed(timeout)
    sim = sitl.simulation
    home = sim.autopilot.home_world
    assert np.hypot(*(sim.vehicle.p_world[:2] - home[:2])) < 2.0
    assert sim.vehicle.on_ground


def _mode_seen(gcs: GroundStation, mode: int, timeout: float = 60.0) -> None:
    gcs.wait_msg("HEARTBEAT", lambda m: m.custom_mode == mode, timeout=timeout)


def test_arming_refused_without_gps_fix(udp_port: int) -> None:
    with Sitl(_config(udp_port, gps_loss=True)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_msg("HEARTBEAT", timeout=10)
        status = gcs.wait_msg("SYS_STATUS", timeout=10)
        assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
        assert not status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_SENSOR_GPS
        assert gcs.arm() == mav.MAV_RESULT_FAILED
        assert "PreArm: Need 3D Fix" in gcs.wait_statustext("PreArm")
        assert not gcs.armed
        assert gcs.wait_msg("GPS_RAW_INT", timeout=5).fix_type < 2


def test_low_then_critical_battery(udp_port: int) -> None:
    with Sitl(_config(udp_port, battery_soc=0.3)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        assert gcs.set_param("BATT_LOW_TIMER", 2) == 2
        _fly_out(gcs, sitl, (20.0, 10.0, 0.0))
        gcs.wait_until(lambda: np.linalg.norm(sitl.simulation.vehicle.p_world[:2]) > 18, 60, "out at 20 m")
        assert gcs.set_param("SIM_BATT_DRAIN", 25) == 25  # fault: the battery empties fast
        gcs.wait_statustext("Battery 1 is low", 60)
        assert gcs.wait_statustext("Battery Failsafe", 5) == "Battery Failsafe: RTL"
        gcs.wait_statustext("Battery 1 is critical", 60)
        gcs.wait_statustext("Battery Failsafe: LAND", 5)
        _mode_seen(gcs, LAND)
        gcs.wait_disarmed(150)
        texts = gcs.statustexts
        assert texts.index("Battery Failsafe: RTL") < texts.index("Battery Failsafe: LAND")
        assert gcs.latest("BATTERY_STATUS").charge_state == mav.MAV_BATTERY_CHARGE_STATE_CRITICAL


def test_low_battery_returns_home(udp_port: int) -> None:
    with Sitl(_config(udp_port, battery_soc=0.25)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        assert gcs.set_param("BATT_LOW_TIMER", 2) == 2
        _fly_out(gcs, sitl, (25.0, -15.0, 0.0))
        gcs.wait_until(lambda: np.linalg.norm(sitl.simulation.vehicle.p_world[:2]) > 25, 60, "out")
        gcs.set_param("SIM_BATT_DRAIN", 12)
        gcs.wait_statustext("Battery 1 is low", 60)
        gcs.set_param("SIM_BATT_DRAIN", 1)  # enough left to get home
        _mode_seen(gcs, RTL, 10)
        _landed_at_home(gcs, sitl)
        assert gcs.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
        assert gcs.arm() == mav.MAV_RESULT_FAILED  # no re-arming on a low battery
        gcs.wait_statustext("PreArm: Battery failsafe", 5)


def test_ground_station_lost_returns_home(udp_port: int) -> None:
    with (
        Sitl(_config(udp_port, speedup=8.0)) as sitl,
        GroundStation(sitl.host, sitl.port, heartbeat_hz=25) as gcs,
    ):
        assert gcs.set_param("FS_GCS_ENABLE", 1) == 1
        assert gcs.set_param("FS_GCS_TIMEOUT", 5) == 5
        _fly_out(gcs, sitl, (-20.0, 20.0, 0.0))
        gcs.wait_until(lambda: np.linalg.norm(sitl.simulation.vehicle.p_world[:2]) > 25, 60, "out")
        assert sitl.simulation.autopilot.mode.name == "GUIDED"  # 25 Hz heartbeats keep it happy
        gcs.heartbeats_enabled.clear()
        gcs.wait_statustext("GCS Failsafe", 30)
        _mode_seen(gcs, RTL)
        gcs.heartbeats_enabled.set()
        gcs.wait_statustext("GCS Failsafe Cleared", 30)
        _landed_at_home(gcs, sitl)


@pytest.mark.parametrize("fence", ["cylinder", "altitude", "polygon"])
def test_fence_breach_returns_home(udp_port: int, fence: str) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready()
        if fence == "cylinder":
            gcs.set_param("FENCE_TYPE", 2)
            gcs.set_param("FENCE_RADIUS", 30)
            target = (45.0, 0.0, 0.0)
        elif fence == "altitude":
            gcs.set_param("FENCE_TYPE", 1)
            gcs.set_param("FENCE_ALT_MAX", 15)
            target = (5.0, 0.0, 15.0)  # climb to 25 m
        else:
            gcs.set_param("FENCE_TYPE", 4)
            origin = sitl.config.origin
            verts = [
                origin.to_geodetic(np.array([e, n, 0.0]))
                for e, n in [(-20, -20), (20, -20), (20, 20), (-20, 20)]
            ]
            items = [
                mission_item(
                    i,
                    mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                    lat,
                    lon,
                    params=(4, 0, 0, 0),
                    mission_type=mav.MAV_MISSION_TYPE_FENCE,
                )
                for i, (lat, lon, _) in enumerate(verts)
            ]
            assert gcs.upload(items, mav.MAV_MISSION_TYPE_FENCE) == mav.MAV_MISSION_ACCEPTED
            target = (0.0, 35.0, 0.0)
        assert gcs.set_param("FENCE_ENABLE", 1) == 1
        status = gcs.wait_msg(
            "SYS_STATUS", lambda m: m.onboard_control_sensors_enabled & mav.MAV_SYS_STATUS_GEOFENCE
        )
        assert status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_GEOFENCE
        _fly_out(gcs, sitl, target)
        text = gcs.wait_statustext("Fence Breach", 60)
        assert {"cylinder": "circle", "altitude": "altitude max", "polygon": "polygon"}[fence] in text
        _mode_seen(gcs, RTL)
        if fence == "altitude":  # RTL returns below the ceiling
            gcs.wait_until(lambda: gcs.relative_alt_m < 14.0, 60, "below the fence ceiling")
        _landed_at_home(gcs, sitl)
        sim = sitl.simulation
        assert not sim.autopilot.failsafes.fence_breached


def test_gps_denied_too_long_returns_home(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.set_param("FS_DR_ENABLE", 2)
        gcs.set_param("FS_DR_TIMEOUT", 8)
        _fly_out(gcs, sitl, (15.0, 15.0, 0.0))
        gcs.wait_until(lambda: np.linalg.norm(sitl.simulation.vehicle.p_world[:2]) > 19, 60, "out")
        gcs.set_param("SIM_GPS_DISABLE", 1)
        gcs.wait_statustext("GPS: lost fix", 20)
        gcs.wait_statustext("Dead Reckoning Failsafe", 30)
        _mode_seen(gcs, RTL)
        gcs.set_param("SIM_GPS_DISABLE", 0)
        _landed_at_home(gcs, sitl)
