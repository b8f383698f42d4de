"""Telemetry: the MAVLink messages the vehicle streams, their default rates, and the
scheduler that SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM adjust. Rates are in simulated
time (as ArduPilot SITL with a speed-up)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav
from scipy.spatial.transform import Rotation

from sim.autopilot.behaviours import Land, ReturnToLaunch, Takeoff
from sim.autopilot.frames import attitude_ned_frd, compass_deg, enu_to_ned, euler_ned, flu_to_frd
from sim.autopilot.mission import MissionType
from sim.autopilot.modes import AUTONOMOUS, CopterMode
from sim.vehicle.dynamics import GRAVITY_M_S2

if TYPE_CHECKING:
    from sim.autopilot.core import Autopilot

FIRMWARE_VERSION = (4, 5, 7)  # reported as ArduCopter V4.5.7
CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | mav.MAV_PROTOCOL_CAPABILITY_COMPONENT_IMPLEMENTS_GIMBAL_MANAGER
)

# Default stream rates (Hz); 0 = only on request.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "GPS_RAW_INT": 2.0,
    "GLOBAL_POSITION_INT": 4.0,
    "LOCAL_POSITION_NED": 4.0,
    "ATTITUDE": 4.0,
    "ATTITUDE_QUATERNION": 2.0,
    "HIGHRES_IMU": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "BATTERY_STATUS": 1.0,
    "HOME_POSITION": 0.5,
    "VFR_HUD": 2.0,
    "MISSION_CURRENT": 1.0,
    "GIMBAL_DEVICE_ATTITUDE_STATUS": 1.0,
    "SYSTEM_TIME": 0.2,
}

# REQUEST_DATA_STREAM groups (ArduPilot's SRx_ streams)
DATA_STREAMS: dict[int, tuple[str, ...]] = {
    mav.MAV_DATA_STREAM_RAW_SENSORS: ("HIGHRES_IMU",),
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT"),
    mav.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    mav.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE", "ATTITUDE_QUATERNION"),
    mav.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    mav.MAV_DATA_STREAM_EXTRA3: ("BATTERY_STATUS", "EXTENDED_SYS_STATE", "GIMBAL_DEVICE_ATTITUDE_STATUS"),
}
DATA_STREAMS[mav.MAV_DATA_STREAM_ALL] = tuple(n for names in DATA_STREAMS.values() for n in names)

SENSORS_PRESENT = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY
    | mav.MAV_SYS_STATUS_PREARM_CHECK
)


def msg_id(name: str) -> int:
    return getattr(mav, f"MAVLINK_MSG_ID_{name}")


MSG_NAMES = {msg_id(n): n for n in DEFAULT_RATES_HZ} | {msg_id("AUTOPILOT_VERSION"): "AUTOPILOT_VERSION"}


class TelemetryBuilder:
    """Builds each telemetry message from the autopilot's current state."""

    def __init__(self, ap: Autopilot, link_loss_pct: Callable[[], float]):
        self.ap = ap
        self.link_loss_pct = link_loss_pct
        self.builders: dict[str, Callable[[], mav.MAVLink_message]] = {
            "HEARTBEAT": self.heartbeat,
            "SYS_STATUS": self.sys_status,
            "GPS_RAW_INT": self.gps_raw_int,
            "GLOBAL_POSITION_INT": self.global_position_int,
            "LOCAL_POSITION_NED": self.local_position_ned,
            "ATTITUDE": self.attitude,
            "ATTITUDE_QUATERNION": self.attitude_quaternion,
            "HIGHRES_IMU": self.highres_imu,
            "EXTENDED_SYS_STATE": self.extended_sys_state,
            "BATTERY_STATUS": self.battery_status,
            "HOME_POSITION": self.home_position,
            "VFR_HUD": self.vfr_hud,
            "MISSION_CURRENT": self.mission_current,
            "AUTOPILOT_VERSION": self.autopilot_version,
            "GIMBAL_DEVICE_ATTITUDE_STATUS": self.gimbal_attitude,
            "SYSTEM_TIME": self.system_time,
        }

    # ------------------------------------------------------------------ time
    @property
    def time_boot_ms(self) -> int:
        return int(self.ap.t_s * 1000) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return self.ap.t_ns // 1000

    # ------------------------------------------------------------------ messages
    def heartbeat(self) -> mav.MAVLink_message:
        ap = self.ap
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.mode in AUTONOMOUS:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.mode is CopterMode.AUTO:
            base |= mav.MAV_MODE_FLAG_AUTO_ENABLED
        if ap.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if ap.failsafes.active and ap.armed:
            state = mav.MAV_STATE_CRITICAL
        else:
            state = mav.MAV_STATE_ACTIVE if ap.armed else mav.MAV_STATE_STANDBY
        return mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(ap.mode), state, 3
        )

    def sys_status(self) -> mav.MAVLink_message:
        ap = self.ap
        bat = ap.vehicle.battery
        health = SENSORS_PRESENT & ~(mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_PREARM_CHECK)
        if ap.gps_ok:
            health |= mav.MAV_SYS_STATUS_SENSOR_GPS
        if ap.armed or not ap.prearm_failures():
            health |= mav.MAV_SYS_STATUS_PREARM_CHECK
        if ap.failsafes.battery_low:
            health &= ~mav.MAV_SYS_STATUS_SENSOR_BATTERY
        present = enabled = SENSORS_PRESENT
        if ap.params["FENCE_ENABLE"]:
            present |= mav.MAV_SYS_STATUS_GEOFENCE
            enabled |= mav.MAV_SYS_STATUS_GEOFENCE
            if not ap.failsafes.fence_breached:
                health |= mav.MAV_SYS_STATUS_GEOFENCE
        return mav.MAVLink_sys_status_message(
            present,
            enabled,
            health,
            250,
            int(bat.voltage_v * 1000),
            int(bat.current_a * 100),
            round(bat.remaining_pct),
            int(self.link_loss_pct() * 100),
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def gps_raw_int(self) -> mav.MAVLink_message:
        ap = self.ap
        fix = ap.vehicle.gps.latest
        if fix.fix_type >= 2:
            lat, lon, alt = ap.origin.to_geodetic(fix.p_world)
            v = fix.v_world
            speed = math.hypot(v[0], v[1])
            cog = int(compass_deg(math.atan2(v[1], v[0])) * 100) % 36000 if speed > 0.2 else 0
            lat_i, lon_i, alt_mm = round(lat * 1e7), round(lon * 1e7), int(alt * 1000)
        else:
            lat_i = lon_i = alt_mm = cog = 0
            speed = 0.0
        hdop = min(int(fix.hdop * 100), 65535)
        return mav.MAVLink_gps_raw_int_message(
            self.time_usec,
            fix.fix_type,
            lat_i,
            lon_i,
            alt_mm,
            hdop,
            hdop,
            int(speed * 100),
            cog,
            fix.satellites,
            alt_mm,
            int(fix.hdop * 600),
            int(fix.hdop * 1000),
            30,
            0,
            0,
        )

    def global_position_int(self) -> mav.MAVLink_message:
        ap = self.ap
        lat, lon, alt = ap.origin.to_geodetic(ap.p_est)
        v = enu_to_ned(ap.v_est)
        rel_mm = int((ap.p_est[2] - ap.home_world[2]) * 1000)
        hdg = int(compass_deg(ap.yaw_now) * 100) % 36000
        return mav.MAVLink_global_position_int_message(
            self.time_boot_ms,
            round(lat * 1e7),
            round(lon * 1e7),
            int(alt * 1000),
            rel_mm,
            int(v[0] * 100),
            int(v[1] * 100),
            int(v[2] * 100),
            hdg,
        )

    def local_position_ned(self) -> mav.MAVLink_message:
        ap = self.ap
        p, v = enu_to_ned(ap.p_est), enu_to_ned(ap.v_est)
        return mav.MAVLink_local_position_ned_message(self.time_boot_ms, *map(float, p), *map(float, v))

    def attitude(self) -> mav.MAVLink_message:
        veh = self.ap.vehicle
        roll, pitch, yaw = euler_ned(veh.rotation)
        w = flu_to_frd(veh.s[10:13])
        return mav.MAVLink_attitude_message(self.time_boot_ms, roll, pitch, yaw, *map(float, w))

    def attitude_quaternion(self) -> mav.MAVLink_message:
        veh = self.ap.vehicle
        x, y, z, w = attitude_ned_frd(veh.rotation).as_quat()
        rates = flu_to_frd(veh.s[10:13])
        return mav.MAVLink_attitude_quaternion_message(
            self.time_boot_ms, w, x, y, z, *map(float, rates), [0.0] * 4
        )

    def highres_imu(self) -> mav.MAVLink_message:
        veh = self.ap.vehicle
        state = veh.vehicle_state()
        specific_force = state.R_world_body.inv().apply(state.a_world + np.array([0.0, 0.0, GRAVITY_M_S2]))
        acc, gyro = flu_to_frd(specific_force), flu_to_frd(state.omega_body)
        alt = float(self.ap.origin.alt_m + veh.s[2])
        pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return mav.MAVLink_highres_imu_message(
            self.time_usec,
            *map(float, acc),
            *map(float, gyro),
            0.21,
            0.0,
            0.42,
            pressure_hpa,
            0.0,
            alt,
            25.0,
            0b1101111111111,
            0,
        )

    def extended_sys_state(self) -> mav.MAVLink_message:
        ap = self.ap
        b = ap.executor.behaviour if ap.mode is CopterMode.AUTO else ap.behaviour
        if not ap.armed or (ap.landed and not isinstance(b, Takeoff)):
            state = mav.MAV_LANDED_STATE_ON_GROUND
        elif isinstance(b, Takeoff) and not b.done:
            state = mav.MAV_LANDED_STATE_TAKEOFF
        elif isinstance(b, Land) or (isinstance(b, ReturnToLaunch) and b.stage == "land"):
            state = mav.MAV_LANDED_STATE_LANDING
        else:
            state = mav.MAV_LANDED_STATE_IN_AIR
        return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, state)

    def battery_status(self) -> mav.MAVLink_message:
        ap = self.ap
        bat = ap.vehicle.battery
        cells = [min(int(v * 1000), 65534) for v in bat.cell_voltages_v][:10]
        voltages = cells + [65535] * (10 - len(cells))
        if ap.failsafes.battery_critical:
            charge = mav.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif ap.failsafes.battery_low:
            charge = mav.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            charge = mav.MAV_BATTERY_CHARGE_STATE_OK
        return mav.MAVLink_battery_status_message(
            0,
            mav.MAV_BATTERY_FUNCTION_ALL,
            mav.MAV_BATTERY_TYPE_LIPO,
            32767,
            voltages,
            int(bat.current_a * 100),
            int(bat.consumed_mah),
            -1,
            round(bat.remaining_pct),
            0,
            charge,
            [0, 0, 0, 0],
            0,
            0,
        )

    def home_position(self) -> mav.MAVLink_message:
        ap = self.ap
        lat, lon, alt = ap.home_geodetic()
        p = enu_to_ned(ap.home_world)
        return mav.MAVLink_home_position_message(
            round(lat * 1e7),
            round(lon * 1e7),
            int(alt * 1000),
            *map(float, p),
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self.time_usec,
        )

    def vfr_hud(self) -> mav.MAVLink_message:
        ap = self.ap
        veh = ap.vehicle
        air = float(np.linalg.norm(veh.s[3:6] - veh.s[13:16]))
        ground = math.hypot(ap.v_est[0], ap.v_est[1])
        throttle = (
            round(100 * veh.controller.last_thrust_n / veh.cfg.airframe.max_total_thrust_n) if ap.armed else 0
        )
        _, _, alt = ap.origin.to_geodetic(ap.p_est)
        return mav.MAVLink_vfr_hud_message(
            air, ground, int(compass_deg(ap.yaw_now)) % 360, throttle, alt, float(ap.v_est[2])
        )

    def mission_current(self) -> mav.MAVLink_message:
        ap = self.ap
        n = len(ap.missions.items(MissionType.MISSION))
        seq = ap.executor.nav_index if n else 0
        if n <= 1:
            state = mav.MISSION_STATE_NO_MISSION
        elif ap.executor.complete:
            state = mav.MISSION_STATE_COMPLETE
        elif ap.mode is CopterMode.AUTO:
            state = mav.MISSION_STATE_ACTIVE
        else:
            state = mav.MISSION_STATE_PAUSED if seq > 1 else mav.MISSION_STATE_NOT_STARTED
        return mav.MAVLink_mission_current_message(seq, n, state, 1 if ap.mode is CopterMode.AUTO else 0)

    def autopilot_version(self) -> mav.MAVLink_message:
        major, minor, patch = FIRMWARE_VERSION
        sw = (major << 24) | (minor << 16) | (patch << 8) | mav.FIRMWARE_VERSION_TYPE_OFFICIAL
        return mav.MAVLink_autopilot_version_message(
            CAPABILITIES, sw, 0, 0, 0, b"bridgesc", b"\0" * 8, b"\0" * 8, 0, 0, 0x42524944, [0] * 18
        )

    def gimbal_attitude(self) -> mav.MAVLink_message:
        veh = self.ap.vehicle
        g = veh.gimbal_state()
        # Head orientation in the vehicle-yaw frame (NED axes, heading removed): pitch up, yaw right.
        q = Rotation.from_euler("ZYX", [-g.yaw_rad, g.pitch_rad, 0.0]).as_quat()
        flags = (
            mav.GIMBAL_DEVICE_FLAGS_ROLL_LOCK
            | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
            | mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
        )
        return mav.MAVLink_gimbal_device_attitude_status_message(
            0,
            0,
            self.time_boot_ms,
            flags,
            [q[3], q[0], q[1], q[2]],
            0.0,
            float(g.pitch_rate_rad_s),
            float(-g.yaw_rate_rad_s),
            0,
            float("nan"),
            float("nan"),
            1,
        )

    def system_time(self) -> mav.MAVLink_message:
        return mav.MAVLink_system_time_message(self.time_usec, self.time_boot_ms)


class StreamScheduler:
    """Which messages stream at which interval (simulated seconds)."""

    def __init__(self, rates_hz: dict[str, float]):
        self.defaults = {n: (1.0 / r if r > 0 else 0.0) for n, r in rates_hz.items()}
        self.interval_s = dict(self.defaults)
        self._next_s = {n: 0.0 for n in rates_hz}

    def set_interval(self, name: str, interval_s: float) -> None:
        """interval 0 = default, < 0 = off."""
        if interval_s == 0:
            interval_s = self.defaults.get(name, 0.0)
        self.interval_s[name] = max(interval_s, 0.0) if interval_s > 0 else 0.0
        self._next_s.setdefault(name, 0.0)

    def set_rate(self, name: str, rate_hz: float) -> None:
        self.interval_s[name] = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self._next_s.setdefault(name, 0.0)

    def due(self, t_s: float) -> list[str]:
        out = []
        for name, interval in self.interval_s.items():
            if interval > 0 and t_s >= self._next_s[name]:
                out.append(name)
                nxt = self._next_s[name] + interval
                self._next_s[name] = nxt if nxt > t_s else t_s + interval
        return out
