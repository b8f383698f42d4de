"""The MAVLink 2 server against a real pymavlink client on a random UDP port: heartbeat,
telemetry and its rates, commands and their ACKs, parameters, robustness to garbage, and
message signing."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.server import MavlinkConfig
from sim.clock import ClockConfig, ClockMode
from sim.config import SimConfig
from sim.sitl import Sitl
from sim.testing import GroundStation

pytestmark = pytest.mark.timeout(180)


def _config(port: int, speedup: float = 8.0, **mavlink) -> SimConfig:
    return SimConfig(
        clock=ClockConfig(mode=ClockMode.LOCKSTEP, speedup=speedup),
        mavlink=MavlinkConfig(port=port, **mavlink),
    )


def test_heartbeat_identity_and_telemetry(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        hb = gcs.wait_msg("HEARTBEAT", timeout=10)
        assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == 0  # STABILIZE
        assert hb.get_msgbuf()[0] == mavutil.mavlink.PROTOCOL_MARKER_V2  # MAVLink 2
        gcs.wait_ready()
        for kind in (
            "SYS_STATUS",
            "GLOBAL_POSITION_INT",
            "LOCAL_POSITION_NED",
            "ATTITUDE",
            "ATTITUDE_QUATERNION",
            "GPS_RAW_INT",
            "HIGHRES_IMU",
            "EXTENDED_SYS_STATE",
            "BATTERY_STATUS",
            "HOME_POSITION",
            "VFR_HUD",
            "GIMBAL_DEVICE_ATTITUDE_STATUS",
        ):
            gcs.wait_msg(kind, timeout=10)
        gps = gcs.latest("GPS_RAW_INT")
        assert gps.fix_type == 3 and gps.satellites_visible >= 6
        origin = sitl.config.origin
        pos = gcs.latest("GLOBAL_POSITION_INT")
        assert pos.lat * 1e-7 == pytest.approx(origin.lat_deg, abs=1e-4)
        assert pos.lon * 1e-7 == pytest.approx(origin.lon_deg, abs=1e-4)
        assert abs(pos.relative_alt) < 1500
        imu = gcs.latest("HIGHRES_IMU")
        assert imu.zacc == pytest.approx(-9.81, abs=0.05)  # FRD specific force at rest
        sys_status = gcs.latest("SYS_STATUS")
        assert sys_status.voltage_battery == pytest.approx(16700, abs=300)
        assert sys_status.battery_remaining == 100
        bat = gcs.latest("BATTERY_STATUS")
        assert (
            bat.voltages[:4] == pytest.approx([sys_status.voltage_battery / 4] * 4, abs=5)
            and bat.voltages[4] == 65535
        )
        assert gcs.latest("EXTENDED_SYS_STATE").landed_state == mav.MAV_LANDED_STATE_ON_GROUND
        home = gcs.latest("HOME_POSITION")
        assert home.latitude * 1e-7 == pytest.approx(origin.lat_deg, abs=1e-4)


def test_commands_streams_and_requests(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready()
        ok = mav.MAV_RESULT_ACCEPTED
        assert gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ok
        ver = gcs.wait_msg("AUTOPILOT_VERSION", timeout=5)
        assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert gcs.command(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == ok
        # 20 Hz attitude, position stream off, then back to the default rate
        assert gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 50_000) == ok
        gcs.send(gcs.conn.mav.request_data_stream_encode(1, 1, mav.MAV_DATA_STREAM_POSITION, 0, 0))
        time.sleep(0.5)
        gcs.drain("ATTITUDE")
        gcs.drain("GLOBAL_POSITION_INT")
        time.sleep(1.5)
        att = gcs.drain("ATTITUDE")
        span_s = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
        assert (len(att) - 1) / span_s == pytest.approx(20.0, rel=0.15)  # simulated-time rate
        assert len(gcs.drain("GLOBAL_POSITION_INT")) <= 1
        assert gcs.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE) == ok
        assert gcs.wait_msg("MESSAGE_INTERVAL", timeout=5).interval_us == 50_000
        assert gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0) == ok
        gcs.wait_msg("GLOBAL_POSITION_INT", timeout=5)
        # modes, arming, take-off, gimbal, land
        assert gcs.set_mode("GUIDED") == ok
        assert gcs.wait_msg("HEARTBEAT", lambda m: m.custom_mode == 4, timeout=5)
        assert gcs.arm() == ok
        gcs.wait_until(lambda: gcs.armed, 5, "armed")
        assert gcs.takeoff(8.0) == ok
        assert gcs.takeoff(8.0) == mav.MAV_RESULT_FAILED  # already flying
        gcs.wait_until(lambda: gcs.relative_alt_m > 7.0, 30, "take-off")
        ext = gcs.latest("EXTENDED_SYS_STATE")
        assert ext.landed_state in (mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_TAKEOFF)
        assert gcs.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 90.0, 0.0, math.nan, math.nan, 0) == ok
        gcs.wait_until(
            lambda: sitl.simulation.vehicle.gimbal.state().pitch_rad > math.radians(89), 20, "gimbal up"
        )
        assert (
            gcs.command(
                mav.MAV_CMD_DO_MOUNT_CONTROL, -45.0, 0, 30.0, 0, 0, 0, mav.MAV_MOUNT_MODE_MAVLINK_TARGETING
            )
            == ok
        )
        gcs.wait_until(
            lambda: abs(sitl.simulation.vehicle.gimbal.state().yaw_rad + math.radians(30)) < 0.01,
            20,
            "gimbal yaw (right = clockwise)",
        )
        assert gcs.command(mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 3.0) == ok
        assert gcs.command(mav.MAV_CMD_CONDITION_YAW, 90.0, 30.0, 1, 0) == ok  # face east
        gcs.wait_until(lambda: abs(gcs.latest("ATTITUDE").yaw - math.pi / 2) < 0.05, 20, "yaw east")
        gcs.wait_msg("VFR_HUD", lambda m: abs(m.heading - 90) <= 2, timeout=10)  # compass heading
        assert gcs.command(mav.MAV_CMD_NAV_LAND) == ok
        gcs.wait_disarmed(60)
        assert "Disarming motors" in gcs.statustexts


def test_bad_commands_are_answered_not_fatal(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready()
        assert gcs.command(31337) == mav.MAV_RESULT_UNSUPPORTED
        assert (
            gcs.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 42)
            == mav.MAV_RESULT_DENIED
        )
        assert gcs.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, math.nan) == (
            mav.MAV_RESULT_DENIED
        )
        assert gcs.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, math.nan) == mav.MAV_RESULT_DENIED
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 7) == mav.MAV_RESULT_DENIED
        assert gcs.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1000) == mav.MAV_RESULT_DENIED
        assert gcs.command(mav.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, 123.0, 0, 10) == mav.MAV_RESULT_DENIED
        assert (
            gcs.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == mav.MAV_RESULT_FAILED
        )  # not armed
        # COMMAND_INT too, and a command for another system gets no answer
        assert gcs.command(mav.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, 0, 0, 10, use_int=True) == (
            mav.MAV_RESULT_FAILED
        )  # not flying
        gcs.send(
            gcs.conn.mav.command_long_encode(7, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        )
        time.sleep(1.0)
        assert not gcs.armed and sitl.simulation.server.stats.ignored_other_target >= 1
        # garbage, truncated and corrupted packets
        good = gcs.conn.mav.command_long_encode(
            1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
        )
        raw = good.pack(mavutil.mavlink.MAVLink(None, 255, 190))
        corrupt = bytearray(raw)
        corrupt[12] ^= 0xFF
        junk = [
            b"\x00" * 10,
            bytes(range(256)) * 4,
            raw[:9],
            raw[:-3],
            bytes(corrupt),
            b"\xfd" * 300,
            b"\xfe\x09" + b"\x00" * 50,
            b"",
        ]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for j in junk * 5:
                s.sendto(j, (sitl.host, sitl.port))
        time.sleep(1.0)
        stats = sitl.simulation.server.stats
        assert stats.bad_packets >= 10
        assert not gcs.armed  # nothing in the junk armed it
        sitl.check()
        gcs.drain("HEARTBEAT")
        gcs.wait_msg("HEARTBEAT", timeout=5)  # still alive
        assert gcs.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
        assert gcs.arm() == mav.MAV_RESULT_ACCEPTED


def test_parameters(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_msg("HEARTBEAT", timeout=10)
        store = sitl.simulation.autopilot.params
        gcs.send(gcs.conn.mav.param_request_list_encode(1, 1))
        gcs.wait_until(
            lambda: len({m.param_index for m in list(gcs._queues["PARAM_VALUE"])}) == len(store),
            20,
            "all parameters",
        )
        values = {m.param_id: m for m in gcs.drain("PARAM_VALUE")}
        for name in (
            "WPNAV_SPEED",
            "RTL_ALT",
            "FENCE_ENABLE",
            "FENCE_RADIUS",
            "FENCE_ALT_MAX",
            "BATT_LOW_VOLT",
            "BATT_CRT_VOLT",
            "FS_GCS_ENABLE",
            "FS_GCS_TIMEOUT",
        ):
            assert name in values and values[name].param_count == len(store)
        assert values["WPNAV_SPEED"].param_value == 500
        gcs.send(gcs.conn.mav.param_request_read_encode(1, 1, b"RTL_ALT", -1))
        assert gcs.wait_msg("PARAM_VALUE", lambda m: m.param_id == "RTL_ALT", 5).param_value == 1500
        gcs.send(gcs.conn.mav.param_request_read_encode(1, 1, b"", store.index("FENCE_RADIUS")))
        assert gcs.wait_msg("PARAM_VALUE", lambda m: m.param_id == "FENCE_RADIUS", 5).param_value == 300
        assert gcs.set_param("WPNAV_SPEED", 750) == 750
        assert store["WPNAV_SPEED"] == 750
        assert sitl.simulation.autopilot.nav_limits().speed_xy_m_s == 7.5  # it changes behaviour
        assert gcs.set_param("WPNAV_SPEED", 1e9) == 750  # out of range: refused, old value reported
        gcs.wait_statustext("WPNAV_SPEED")
        assert gcs.set_param("RTL_ALT", math.nan) == 1500
        assert gcs.set_param("RTL_ALT", -5) == 1500
        assert gcs.set_param("FENCE_ENABLE", 1) == 1
        assert gcs.set_param("FRAME_CLASS", 2) == 1  # read-only
        gcs.send(gcs.conn.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, mav.MAV_PARAM_TYPE_REAL32))
        gcs.send(gcs.conn.mav.param_request_read_encode(1, 1, b"", 30000))  # no such index
        time.sleep(0.5)
        sitl.check()
        assert gcs.set_param("ANGLE_MAX", 2000) == 2000


def test_signing_ignores_unsigned_commands(udp_port: int) -> None:
    cfg = _config(udp_port, signing_passphrase="bridge inspection")
    key = cfg.mavlink.signing_key()
    with Sitl(cfg) as sitl:
        with GroundStation(sitl.host, sitl.port) as plain:
            plain.wait_msg("HEARTBEAT", timeout=10)  # the vehicle's signed messages still decode
            hb = plain.latest("HEARTBEAT")
            assert hb._header.incompat_flags & mavutil.mavlink.MAVLINK_IFLAG_SIGNED
            plain.wait_until(lambda: plain.latest("SYS_STATUS") is not None, 10, "SYS_STATUS")
            time.sleep(1.0)  # the pre-arm checks pass by now
            for _ in range(3):
                plain.send(
                    plain.conn.mav.command_long_encode(
                        1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                    )
                )
            time.sleep(1.0)
            assert not plain.drain("COMMAND_ACK")  # ignored, not even refused
            assert not sitl.simulation.autopilot.armed
            assert sitl.simulation.server.stats.rejected_signature >= 3
        wrong = GroundStation(sitl.host, sitl.port, system_id=254, signing_key=b"\x01" * 32).start()
        try:
            wrong.send(
                wrong.conn.mav.command_long_encode(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
            )
            time.sleep(1.0)
            assert not wrong.drain("COMMAND_ACK")
        finally:
            wrong.close()
        with GroundStation(sitl.host, sitl.port, system_id=253, signing_key=key) as signed:
            signed.wait_ready()
            assert signed.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
            assert signed.arm() == mav.MAV_RESULT_ACCEPTED
            signed.wait_until(lambda: signed.armed, 5, "armed")


def test_guided_targets_global_and_velocity(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready()
        gcs.set_mode("GUIDED")
        gcs.arm()
        gcs.takeoff(6.0)
        gcs.wait_until(lambda: gcs.relative_alt_m > 5.0, 30, "take-off")
        sim = sitl.simulation
        lat, lon, _ = sitl.config.origin.to_geodetic(np.array([12.0, -8.0, 0.0]))
        gcs.send(
            gcs.conn.mav.set_position_target_global_int_encode(
                0,
                1,
                1,
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                0b110111111000,
                round(lat * 1e7),
                round(lon * 1e7),
                9.0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )
        )
        target = np.array([12.0, -8.0, 9.0]) + sim.autopilot.home_world * [0, 0, 1]
        gcs.wait_until(
            lambda: np.linalg.norm(sim.autopilot.p_est - target) < 0.5, 40, "global target reached"
        )
        # velocity in NED: 2 m/s north for a few seconds, then it stops by itself (3 s timeout)
        gcs.send(
            gcs.conn.mav.set_position_target_local_ned_encode(
                0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        gcs.wait_until(lambda: sim.vehicle.v_world[1] > 1.8, 20, "flying north")
        gcs.wait_until(lambda: np.linalg.norm(sim.vehicle.v_world) < 0.2, 30, "stopped after the timeout")
        # yaw target in the local message: compass 90 = east
        gcs.send(
            gcs.conn.mav.set_position_target_local_ned_encode(
                0,
                1,
                1,
                mav.MAV_FRAME_LOCAL_OFFSET_NED,
                0b100111111000,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                math.pi / 2,
                0,
            )
        )
        gcs.wait_until(lambda: abs(sim.vehicle.yaw_rad) < 0.05, 20, "facing east")


def test_link_latency_is_injected(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready()
        t0 = time.monotonic()
        assert (
            gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
            == mav.MAV_RESULT_ACCEPTED
        )
        fast = time.monotonic() - t0
        sitl.simulation.call_soon(
            lambda: sitl.simulation.inject(sitl.config.faults.model_copy(update={"latency_ms": 300.0}))
        )
        time.sleep(0.5)
        t0 = time.monotonic()
        assert (
            gcs.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION, timeout=5.0)
            == mav.MAV_RESULT_ACCEPTED
        )
        slow = time.monotonic() - t0
        assert slow > 0.6 > fast  # 300 ms each way


def test_slow_listeners_degrade_the_speed_not_the_link(udp_port: int) -> None:
    """In wall-clock mode a slow listener (a 20 Hz renderer taking 60 ms a frame) makes the
    simulation fall behind real time; the link stays alive and the achieved factor is known."""
    cfg = SimConfig(clock=ClockConfig(mode=ClockMode.WALL, speedup=1.0), mavlink=MavlinkConfig(port=udp_port))
    calls = []

    def renderer(snap) -> None:
        if len(calls) % 10 == 0:
            time.sleep(0.06)
        calls.append(snap.t_ns)

    with Sitl(cfg, listeners=(renderer,)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_msg("HEARTBEAT", timeout=10)
        time.sleep(6.0)
        beats = gcs.drain("HEARTBEAT")
        assert len(beats) >= 5  # >= 1 Hz of wall time although simulated time runs slower
        gcs.wait_ready(30)
        assert gcs.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED  # and commands are answered
        rtf = sitl.simulation.clock.real_time_factor
        assert 0.5 < rtf < 1.0
        assert np.all(np.diff(calls) == 5_000_000)  # no step skipped
