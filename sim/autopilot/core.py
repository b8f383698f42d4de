"""The autopilot's flight logic, ArduCopter-like: modes, arming and pre-arm checks, the land
detector, home, mission execution, failsafes, heading and gimbal control.

It knows nothing of MAVLink framing: sim/autopilot/server.py turns messages into calls of
this class, and anyone (tests, a scripted demo) can fly the vehicle through it directly.
Time is simulated time (s since the start); nothing here reads the wall clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, Field
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.auto import MissionExecutor
from sim.autopilot.behaviours import (
    Behaviour,
    BrakeThenHold,
    FlyVelocity,
    GoTo,
    Hold,
    Land,
    ReturnToLaunch,
    Takeoff,
    stop_position,
)
from sim.autopilot.failsafe import FailsafeMonitor
from sim.autopilot.fence import FenceError, FenceGeometry
from sim.autopilot.mission import GLOBAL_FRAMES, RELATIVE_FRAMES, MissionItem, MissionStore, MissionType
from sim.autopilot.modes import ARMABLE, NEEDS_POSITION, CopterMode
from sim.autopilot.mount import MountControl
from sim.autopilot.navigation import NavLimits, YawController, heading_to, make_target
from sim.autopilot.params import ParamError, ParamStore
from sim.state import AutopilotStatus
from sim.vehicle.geodesy import GeodeticOrigin
from sim.vehicle.vehicle import FlightSetpoint, SetpointKind, Vehicle

SEVERITY = {
    "emergency": mav.MAV_SEVERITY_EMERGENCY,
    "alert": mav.MAV_SEVERITY_ALERT,
    "critical": mav.MAV_SEVERITY_CRITICAL,
    "error": mav.MAV_SEVERITY_ERROR,
    "warning": mav.MAV_SEVERITY_WARNING,
    "notice": mav.MAV_SEVERITY_NOTICE,
    "info": mav.MAV_SEVERITY_INFO,
    "debug": mav.MAV_SEVERITY_DEBUG,
}
FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: arm without checks / disarm in flight


class AutopilotConfig(BaseModel):
    rate_hz: int = Field(50, ge=10, le=400)  # flight logic, I/O and telemetry scheduling
    status_rate_hz: int = Field(10, ge=1, le=400)  # AutopilotStatus refresh for listeners
    params: dict[str, float] = Field(default_factory=dict)  # initial parameter values
    land_detect_time_s: float = Field(1.0, gt=0)
    land_detect_thrust_ratio: float = Field(0.75, gt=0, lt=1)  # of hover thrust
    land_detect_speed_m_s: float = Field(0.5, gt=0)
    takeoff_detect_climb_m: float = Field(0.3, gt=0)
    prearm_gps_min_satellites: int = Field(6, ge=4)
    prearm_gps_max_hdop: float = Field(2.0, gt=0)
    prearm_reminder_s: float = Field(30.0, gt=0)


@dataclass
class StatusText:
    severity: int
    text: str


class Autopilot:
    def __init__(
        self,
        config: AutopilotConfig,
        vehicle: Vehicle,
        origin: GeodeticOrigin,
        params: ParamStore | None = None,
        start_ns: int = 0,
    ):
        self.cfg = config
        self.start_ns = start_ns  # absolute time (ns since the Unix epoch) of t_s = 0
        self.vehicle = vehicle
        self.origin = origin
        self.params = params or ParamStore()
        for name, value in config.params.items():
            self.params.set(name, value, force=True)
        self.mode = CopterMode.STABILIZE
        self.armed = False
        self.landed = True
        self.t_s = 0.0
        self.home_world = np.zeros(3)
        self.home_set = False
        self.missions = MissionStore()
        self.executor = MissionExecutor(self)
        self.behaviour: Behaviour | None = None
        self.yaw = YawController(vehicle.yaw_rad)
        self.yaw_mode = "hold"  # hold | travel | roi | fixed
        self.mount = MountControl(vehicle.gimbal)
        self.roi_world: np.ndarray | None = None
        self.speed_override_m_s: float | None = None
        self.cam_trigg_dist_m = 0.0
        self.failsafes = FailsafeMonitor(self)
        self.last_gcs_heartbeat_s: float | None = None
        self.events: deque[StatusText] = deque(maxlen=200)
        self.reached: deque[int] = deque(maxlen=200)
        self.mission_current_changed = False
        self._low_thrust_since: float | None = None
        self._arm_z = 0.0
        self._landed_since = 0.0
        self._gps_ok_prev = False
        self._landed_by_landing = False
        self._home_changed = False
        self._last_prearm_reminder = -math.inf
        self.p_est = vehicle.p_est.copy()
        self.v_est = vehicle.v_est.copy()
        self.params.on_change(self._on_param_change)
        self._apply_params()

    # ------------------------------------------------------------------ helpers
    def announce(self, text: str, severity: str = "info") -> None:
        self.events.append(StatusText(SEVERITY[severity], text[:50]))

    def nav_limits(self) -> NavLimits:
        p = self.params
        return NavLimits(
            speed_xy_m_s=(self.speed_override_m_s or p["WPNAV_SPEED"] / 100.0),
            speed_up_m_s=p["WPNAV_SPEED_UP"] / 100.0,
            speed_down_m_s=p["WPNAV_SPEED_DN"] / 100.0,
            accel_xy_m_s2=p["WPNAV_ACCEL"] / 100.0,
            accel_z_m_s2=p["WPNAV_ACCEL_Z"] / 100.0,
            jerk_m_s3=p["WPNAV_JERK"],
            yaw_rate_rad_s=math.radians(p["ATC_SLEW_YAW"] / 100.0),
        )

    def mission_items(self) -> list[MissionItem]:
        return self.missions.items(MissionType.MISSION)

    def stop_point(self) -> np.ndarray:
        return stop_position(self)

    @property
    def position_ok(self) -> bool:
        """The estimate is usable for position control (GPS fused, or dead reckoning)."""
        return self.vehicle.estimator.initialised

    @property
    def gps_ok(self) -> bool:
        return self.vehicle.estimator.gps_fused(self.t_s)

    @property
    def t_ns(self) -> int:
        return self.start_ns + round(self.t_s * 1e9)

    @property
    def yaw_now(self) -> float:
        return self.vehicle.yaw_rad

    def rtl_altitude_m(self) -> float:
        """Return altitude above home: RTL_ALT or higher if already higher (plus RTL_CLIMB_MIN),
        kept below the fence ceiling."""
        p = self.params
        alt = float(self.p_est[2] - self.home_world[2])
        target = max(p["RTL_ALT"] / 100.0, alt + p["RTL_CLIMB_MIN"] / 100.0)
        if p["FENCE_ENABLE"] and int(p["FENCE_TYPE"]) & 1:
            target = min(target, p["FENCE_ALT_MAX"] - p["FENCE_MARGIN"])
        return max(target, 2.0)

    def item_position(self, it: MissionItem, default_xy: np.ndarray | None = None) -> np.ndarray:
        """World ENU point of a mission item (lat/lon 0 = the default position's x, y)."""
        return self.position_from(it.frame, it.x * 1e-7, it.y * 1e-7, it.z, default_xy)

    def position_from(
        self, frame: int, lat_deg: float, lon_deg: float, alt_m: float, default_xy: np.ndarray | None = None
    ) -> np.ndarray:
        base = self.p_est if default_xy is None else default_xy
        home_lat, home_lon, home_alt = self.home_geodetic()
        alt_amsl = home_alt + alt_m if frame in RELATIVE_FRAMES or frame == mav.MAV_FRAME_MISSION else alt_m
        if lat_deg == 0.0 and lon_deg == 0.0:
            p = np.array([float(base[0]), float(base[1]), 0.0])
            p[2] = self.origin.to_world(home_lat, home_lon, alt_amsl)[2]
            return p
        return self.origin.to_world(lat_deg, lon_deg, alt_amsl)

    def home_geodetic(self) -> tuple[float, float, float]:
        return self.origin.to_geodetic(self.home_world)

    # ------------------------------------------------------------------ parameters
    def _on_param_change(self, name: str, value: float) -> None:
        self._apply_params()

    def _apply_params(self) -> None:
        p, v = self.params, self.vehicle
        v.controller.set_angle_max(p["ANGLE_MAX"] / 100.0)
        v.gps.lost = bool(p["SIM_GPS_DISABLE"])
        v.battery.drain_factor = p["SIM_BATT_DRAIN"]
        wind = v.wind.cfg.model_copy(
            update={
                "speed_m_s": p["SIM_WIND_SPD"],
                "from_deg": p["SIM_WIND_DIR"],
                "turbulence_m_s": p["SIM_WIND_TURB"],
            }
        )
        if wind != v.wind.cfg:
            v.wind.set_config(wind)

    def set_param(self, name: str, value: float) -> tuple[bool, str]:
        try:
            self.params.set(name, value)
        except ParamError as exc:
            self.announce(f"Param: {exc}", "warning")
            return False, str(exc)
        return True, ""

    # ------------------------------------------------------------------ arming
    def prearm_failures(self) -> list[str]:
        if not self.params["ARMING_CHECK"]:
            return []
        out = []
        fix = self.vehicle.gps.latest
        if fix.fix_type < 3:
            out.append("PreArm: Need 3D Fix")
        elif fix.satellites < self.cfg.prearm_gps_min_satellites:
            out.append(f"PreArm: GPS: need {self.cfg.prearm_gps_min_satellites} satellites")
        elif fix.hdop > self.cfg.prearm_gps_max_hdop:
            out.append("PreArm: High GPS HDOP")
        if not self.position_ok:
            out.append("PreArm: Need Position Estimate")
        arm_volt = self.params["BATT_ARM_VOLT"] or self.params["BATT_LOW_VOLT"]
        if arm_volt > 0 and self.vehicle.battery.voltage_v < arm_volt:
            out.append("PreArm: Battery 1 below minimum arming voltage")
        if self.failsafes.battery_low:
            out.append("PreArm: Battery failsafe")
        if self.params["FENCE_ENABLE"] and self.failsafes.current_fence_breaches():
            out.append("PreArm: Fence: vehicle outside fence")
        return out

    def arm(self, force: bool = False) -> tuple[bool, str]:
        if self.armed:
            return True, ""
        if self.mode not in ARMABLE:
            reason = f"Arm: Mode not armable ({self.mode.name})"
            self.announce(reason, "critical")
            return False, reason
        if not force:
            failures = self.prearm_failures()
            if failures:
                for f in failures:
                    self.announce(f, "critical")
                return False, failures[0]
        self.armed = True
        self.landed = True
        self._arm_z = float(self.p_est[2])
        self._landed_since = self.t_s
        self.vehicle.controller.reset()
        if self.position_ok:
            self.set_home(self.p_est.copy())
        self.yaw.reset(self.yaw_now)
        self.announce("Arming motors", "info")
        if self.mode is CopterMode.GUIDED:
            self.behaviour = None
        return True, ""

    def disarm(self, force: bool = False) -> tuple[bool, str]:
        if not self.armed:
            return True, ""
        if not self.landed and not force:
            reason = "Disarm: vehicle is flying (force with 21196)"
            self.announce(reason, "warning")
            return False, reason
        self.armed = False
        self.landed = self.landed or force
        self.behaviour = None
        self.announce("Disarming motors", "info")
        return True, ""

    def set_home(self, p_world: np.ndarray) -> None:
        self.home_world = np.asarray(p_world, dtype=float).copy()
        self.home_set = True
        self._home_changed = True

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: int | CopterMode, reason: str | None = None) -> tuple[bool, str]:
        try:
            mode = CopterMode(int(mode))
        except ValueError:
            return False, f"Mode {mode} not supported"
        if mode in NEEDS_POSITION and not self.position_ok:
            msg = f"Mode change to {mode.name} failed: requires position"
            self.announce(msg, "warning")
            return False, msg
        flying = self.armed and not self.landed
        if mode is CopterMode.AUTO:
            ok, msg = self._check_auto_start()
            if not ok:
                self.announce(msg, "warning")
                return False, msg
        if reason:
            self.announce(f"{reason}: {mode.name}", "critical")
        self.mode = mode
        self.behaviour = None
        limits = self.nav_limits()
        if mode is CopterMode.GUIDED:
            self.yaw_mode = "travel" if int(self.params["WP_YAW_BEHAVIOR"]) else "hold"
            if flying:
                self.behaviour = BrakeThenHold(self.p_est, self.v_est, limits)
        elif mode is CopterMode.LOITER:
            self.yaw_mode = "hold"
            if flying:
                self.behaviour = BrakeThenHold(self.p_est, self.v_est, limits)
        elif mode is CopterMode.BRAKE:
            self.yaw_mode = "hold"
            if flying:
                self.behaviour = BrakeThenHold(self.p_est, self.v_est, limits, decel_scale=2.0)
        elif mode is CopterMode.RTL:
            self.yaw_mode = "travel" if int(self.params["WP_YAW_BEHAVIOR"]) in (1, 3) else "hold"
            self.roi_world = None
            self.mount.point_at(None)
            if flying:
                self.behaviour = ReturnToLaunch(self)
        elif mode is CopterMode.LAND:
            self.yaw_mode = "hold"
            if flying:
                self.behaviour = Land(self)
        elif mode is CopterMode.AUTO:
            self.yaw_mode = "roi" if self.roi_world is not None else "travel"
            self.executor.start(None if not self.executor.complete else 1)
        else:  # STABILIZE
            self.yaw_mode = "hold"
        self.yaw.reset(self.yaw_now)
        return True, ""

    def _check_auto_start(self) -> tuple[bool, str]:
        items = self.mission_items()
        if len(items) < 2:
            return False, "Auto: no mission"
        if self.armed and self.landed:
            first = self._first_nav_from(max(1, self.executor.nav_index if not self.executor.complete else 1))
            if first is None or items[first].command != mav.MAV_CMD_NAV_TAKEOFF:
                return False, "Auto: Missing Takeoff Cmd"
        return True, ""

    def _first_nav_from(self, i: int) -> int | None:
        from sim.autopilot.mission import NAV_COMMANDS

        items = self.mission_items()
        while i < len(items):
            if items[i].command in NAV_COMMANDS:
                return i
            i += 1
        return None

    # ------------------------------------------------------------------ commands
    def takeoff(self, alt_above_home_m: float) -> tuple[bool, str]:
        if not math.isfinite(alt_above_home_m):
            return False, "Takeoff: altitude not finite"
        if self.mode is not CopterMode.GUIDED:
            return False, "Takeoff: only in GUIDED"
        if not self.armed:
            return False, "Takeoff: not armed"
        if not self.landed or isinstance(self.behaviour, Takeoff):
            return False, "Takeoff: already flying"
        self.behaviour = Takeoff(self, max(alt_above_home_m, 1.0))
        self.announce(f"Takeoff to {max(alt_above_home_m, 1.0):.1f} m", "info")
        return True, ""

    def start_mission(self, first: int = 0) -> tuple[bool, str]:
        """MAV_CMD_MISSION_START: switch to AUTO and run the mission from `first` (0 = start)."""
        if first > 0:
            self.executor.nav_index = first
            self.executor.complete = False
        elif self.executor.complete or self.executor.nav_index < 1:
            self.executor.nav_index = 1
            self.executor.complete = False
        if self.mode is CopterMode.AUTO:
            self.executor.start(self.executor.nav_index)
            return True, ""
        return self.set_mode(CopterMode.AUTO)

    def set_mission_current(self, seq: int) -> tuple[bool, str]:
        items = self.mission_items()
        if not 0 <= seq < max(len(items), 1):
            return False, f"Mission: no item {seq}"
        seq = max(seq, 1)
        self.executor.nav_index = seq
        self.executor.complete = False
        if self.mode is CopterMode.AUTO:
            self.executor.start(seq)
        else:
            self.on_mission_current(seq)
        return True, ""

    def guided_goto(
        self, p_world: np.ndarray, yaw_rad: float | None = None, speed_m_s: float | None = None
    ) -> tuple[bool, str]:
        if self.mode is not CopterMode.GUIDED:
            return False, "Guided: not in GUIDED"
        if not self.armed or self.landed:
            return False, "Guided: take off first"
        if not np.all(np.isfinite(p_world)):
            return False, "Guided: target not finite"
        start = (
            self.stop_point()
            if not isinstance(self.behaviour, GoTo)
            else self.behaviour.track.start + (self.behaviour.track.s * self.behaviour.track.u)
        )
        v_now = float(np.linalg.norm(self.v_est))
        self.behaviour = GoTo(
            start,
            p_world,
            self.nav_limits(),
            self.params["WPNAV_RADIUS"] / 100.0,
            initial_speed=v_now if isinstance(self.behaviour, GoTo) else 0.0,
            speed_override=speed_m_s,
        )
        if yaw_rad is not None and math.isfinite(yaw_rad):
            self.yaw_mode = "fixed"
            self.yaw.set_target(yaw_rad)
        elif self.yaw_mode == "fixed":
            self.yaw_mode = "travel" if int(self.params["WP_YAW_BEHAVIOR"]) else "hold"
        return True, ""

    def guided_velocity(
        self, v_world: np.ndarray, yaw_rad: float | None = None, yaw_rate_rad_s: float | None = None
    ) -> tuple[bool, str]:
        if self.mode is not CopterMode.GUIDED:
            return False, "Guided: not in GUIDED"
        if not self.armed or self.landed:
            return False, "Guided: take off first"
        if not np.all(np.isfinite(v_world)):
            return False, "Guided: velocity not finite"
        v_now = self.behaviour.v if isinstance(self.behaviour, FlyVelocity) else self.v_est
        self.behaviour = FlyVelocity(v_world, self.t_s, v_now)
        if yaw_rad is not None and math.isfinite(yaw_rad):
            self.yaw_mode = "fixed"
            self.yaw.set_target(yaw_rad)
        elif yaw_rate_rad_s is not None and math.isfinite(yaw_rate_rad_s):
            self.yaw_mode = "fixed"
            self.yaw.set_target(
                self.yaw.current + yaw_rate_rad_s * FlyVelocity.TIMEOUT_S,
                abs(yaw_rate_rad_s),
                1 if yaw_rate_rad_s > 0 else -1,
            )
        return True, ""

    def condition_yaw(
        self, angle_deg: float, rate_deg_s: float, direction: int, relative: bool
    ) -> tuple[bool, str]:
        """CONDITION_YAW: compass angle (or offset, clockwise positive) at a rate."""
        if not math.isfinite(angle_deg):
            return False, "CONDITION_YAW: angle not finite"
        if relative:
            sign = -1 if direction >= 0 else 1  # clockwise = negative ENU yaw
            target = self.yaw.target + sign * math.radians(abs(angle_deg))
        else:
            target = math.pi / 2 - math.radians(angle_deg)
        rate = math.radians(rate_deg_s) if math.isfinite(rate_deg_s) and rate_deg_s > 0 else None
        self.yaw_mode = "fixed"
        self.yaw.set_target(target, rate, -direction if direction in (-1, 1) else 0)
        return True, ""

    def yaw_on_new_waypoint(self) -> None:
        """ArduCopter resets the heading mode at each new waypoint (not for ROI, nor for a
        CONDITION_YAW heading with WP_YAW_BEHAVIOR 0)."""
        if self.yaw_mode == "roi":
            return
        behaviour = int(self.params["WP_YAW_BEHAVIOR"])
        if self.yaw_mode == "fixed" and behaviour == 0:
            return
        self.yaw_mode = "travel" if behaviour else "hold"
        self.yaw.rate_rad_s = 0.0

    def set_roi(self, p_world: np.ndarray | None) -> None:
        self.roi_world = None if p_world is None else np.asarray(p_world, dtype=float).copy()
        self.mount.point_at(self.roi_world)
        if self.roi_world is not None:
            self.yaw_mode = "roi"
        elif self.yaw_mode == "roi":
            self.yaw_mode = "travel" if int(self.params["WP_YAW_BEHAVIOR"]) else "hold"

    def set_speed(self, speed_m_s: float) -> tuple[bool, str]:
        if not math.isfinite(speed_m_s):
            return False, "DO_CHANGE_SPEED: speed not finite"
        if speed_m_s <= 0:
            return True, ""  # -1/0: no change
        self.speed_override_m_s = min(speed_m_s, 20.0)
        b = self.executor.behaviour if self.mode is CopterMode.AUTO else self.behaviour
        if isinstance(b, GoTo):
            b.track.v_max = self.speed_override_m_s
        return True, ""

    def run_do_command(
        self, command: int, p: tuple, frame: int = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, is_int: bool = False
    ) -> tuple[bool, str]:
        """DO_ commands shared by missions and COMMAND_LONG/INT. p = (param1..4, x, y, z);
        x, y are degE7 when is_int, else degrees."""
        p1, p2, p3, _p4, x, y, z = p
        lat, lon = (x * 1e-7, y * 1e-7) if is_int else (float(x), float(y))
        if command == mav.MAV_CMD_DO_CHANGE_SPEED:
            return self.set_speed(float(p2))
        if command == mav.MAV_CMD_DO_SET_ROI_LOCATION or (
            command == mav.MAV_CMD_DO_SET_ROI and int(p1) == mav.MAV_ROI_LOCATION
        ):
            if not all(math.isfinite(v) for v in (lat, lon, z)) or not (
                -90 <= lat <= 90 and -180 <= lon <= 180
            ):
                return False, "ROI: location invalid"
            f = frame if frame in GLOBAL_FRAMES else mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
            self.set_roi(self.position_from(f, lat, lon, float(z)))
            return True, ""
        if command == mav.MAV_CMD_DO_SET_ROI_NONE or (command == mav.MAV_CMD_DO_SET_ROI and int(p1) == 0):
            self.set_roi(None)
            return True, ""
        if command == mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
            flags = int(p[4]) if not is_int else int(x)
            earth = bool(
                flags & (mav.GIMBAL_MANAGER_FLAGS_YAW_LOCK | mav.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME)
            )
            self.roi_world = None
            self.mount.set_angles(_finite(p1), _finite(p2), earth)
            if self.yaw_mode == "roi":
                self.yaw_mode = "travel" if int(self.params["WP_YAW_BEHAVIOR"]) else "hold"
            return True, ""
        if command == mav.MAV_CMD_DO_MOUNT_CONTROL:
            mode = int(z) if math.isfinite(z) else mav.MAV_MOUNT_MODE_MAVLINK_TARGETING
            if mode in (mav.MAV_MOUNT_MODE_RETRACT, mav.MAV_MOUNT_MODE_NEUTRAL):
                self.mount.neutral()
            elif mode == mav.MAV_MOUNT_MODE_MAVLINK_TARGETING:
                self.mount.set_angles(_finite(p1), _finite(p3), False)
            elif mode == mav.MAV_MOUNT_MODE_GPS_POINT:
                self.mount.point_at(self.roi_world)
            else:
                return False, f"DO_MOUNT_CONTROL: mount mode {mode} not supported"
            return True, ""
        if command == mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST:
            if not math.isfinite(p1) or p1 < 0:
                return False, "DO_SET_CAM_TRIGG_DIST: distance invalid"
            self.cam_trigg_dist_m = float(p1)
            self.params.set("CAM1_TRIGG_DIST", min(float(p1), 1000.0))
            return True, ""
        if command == mav.MAV_CMD_DO_SET_HOME:
            if int(p1) == 1 or (lat == 0 and lon == 0):
                if not self.position_ok:
                    return False, "Set home: no position"
                self.set_home(self.p_est.copy())
            else:
                if not (-90 <= lat <= 90 and -180 <= lon <= 180) or not math.isfinite(z):
                    return False, "Set home: location invalid"
                self.set_home(self.origin.to_world(lat, lon, float(z)))
            return True, ""
        if command == mav.MAV_CMD_DO_JUMP:
            return True, ""
        return False, f"command {command} not supported"

    def on_mission_current(self, seq: int) -> None:
        self.mission_current_changed = True

    def on_item_reached(self, seq: int) -> None:
        self.reached.append(seq)

    def mission_uploaded(self, mission_type: MissionType) -> None:
        """A new plan replaced the stored one."""
        if mission_type is MissionType.FENCE:
            try:
                self.failsafes.fence_geometry = FenceGeometry.from_items(
                    self.missions.items(MissionType.FENCE), self.origin
                )
            except FenceError as exc:
                self.announce(f"Fence: {exc}", "error")
                self.failsafes.fence_geometry = FenceGeometry()
        elif mission_type is MissionType.MISSION:
            self.executor.complete = False
            n = len(self.mission_items())
            if self.mode is CopterMode.AUTO and not self.landed:
                self.executor.start(min(max(self.executor.nav_index, 1), max(n - 1, 1)))
            elif self.executor.nav_index >= n:
                self.executor.nav_index = 1

    # ------------------------------------------------------------------ the cycle
    def update(self, t_s: float, dt_s: float) -> FlightSetpoint:
        """One autopilot cycle at simulated time t_s; the setpoint holds until the next."""
        self.t_s = t_s
        v = self.vehicle
        self.p_est, self.v_est = v.p_est.copy(), v.v_est.copy()
        self._gps_events()
        self._land_detector(dt_s)
        self.failsafes.update()
        setpoint = self._flight(dt_s)
        self._auto_disarm()
        self.mount.update(self.p_est, self.yaw_now)
        self._prearm_reminder()
        return setpoint

    def _gps_events(self) -> None:
        ok = self.gps_ok
        if ok and not self.home_set:
            self.set_home(self.p_est.copy())
        if ok != self._gps_ok_prev and self.home_set:
            self.announce(
                "GPS: 3D fix" if ok else "GPS: lost fix, dead reckoning", "info" if ok else "warning"
            )
        self._gps_ok_prev = ok

    def _land_detector(self, dt_s: float) -> None:
        fc = self.vehicle.controller
        if not self.armed:
            self.landed = True
            self._low_thrust_since = None
            return
        if self.landed:
            climbing = isinstance(self.behaviour, Takeoff) or (
                self.mode is CopterMode.AUTO and isinstance(self.executor.behaviour, Takeoff)
            )
            if climbing and self.p_est[2] - self._arm_z > self.cfg.takeoff_detect_climb_m:
                self.landed = False
            return
        low_thrust = fc.last_thrust_n < self.cfg.land_detect_thrust_ratio * fc.hover_thrust_n
        slow = float(np.linalg.norm(self.v_est)) < self.cfg.land_detect_speed_m_s
        if low_thrust and slow:
            if self._low_thrust_since is None:
                self._low_thrust_since = self.t_s
            elif self.t_s - self._low_thrust_since >= self.cfg.land_detect_time_s:
                active = self.executor.behaviour if self.mode is CopterMode.AUTO else self.behaviour
                self._landed_by_landing = isinstance(active, (Land, ReturnToLaunch))
                self.landed = True
                self._landed_since = self.t_s
                self._arm_z = float(self.p_est[2])
                self._low_thrust_since = None
                fc.reset()
        else:
            self._low_thrust_since = None

    def _auto_disarm(self) -> None:
        """Disarm right after a landing (LAND, RTL, a mission's land), else after DISARM_DELAY
        on the ground without taking off."""
        if not self.armed or not self.landed:
            return
        if self._landed_by_landing or self.mode is CopterMode.LAND:
            self._landed_by_landing = False
            self.disarm()
            return
        delay = self.params["DISARM_DELAY"]
        active = self.executor.behaviour if self.mode is CopterMode.AUTO else self.behaviour
        if delay > 0 and not isinstance(active, Takeoff) and self.t_s - self._landed_since >= delay:
            self.announce("Auto disarm: landed", "info")
            self.disarm()

    def _flight(self, dt_s: float) -> FlightSetpoint:
        if not self.armed:
            return FlightSetpoint(SetpointKind.MOTORS_OFF)
        if self.mode is CopterMode.AUTO:
            target = self.executor.update(dt_s)
            behaviour = self.executor.behaviour
        elif self.behaviour is not None:
            target = self.behaviour.update(self, dt_s)
            behaviour = self.behaviour
        else:
            target, behaviour = None, None
        if self.landed and not isinstance(behaviour, Takeoff):
            return FlightSetpoint(SetpointKind.IDLE)
        if self.mode is CopterMode.STABILIZE or target is None:
            if self.mode is CopterMode.STABILIZE:
                # No pilot: throttle at minimum, level attitude (the vehicle comes down).
                return FlightSetpoint(SetpointKind.LEVEL, thrust_n=0.0, yaw_rad=self.yaw.current)
            target = (self.p_est.copy(), np.zeros(3), np.zeros(3))
            self.behaviour = Hold(self.p_est)
        yaw, yaw_rate = self._yaw(dt_s, behaviour)
        p, vel, acc = target
        return FlightSetpoint(SetpointKind.TRACK, make_target(p, vel, acc, yaw, yaw_rate))

    def _yaw(self, dt_s: float, behaviour: Behaviour | None) -> tuple[float, float]:
        lim = self.nav_limits()
        if self.yaw_mode == "roi" and self.roi_world is not None:
            h = heading_to(self.p_est, self.roi_world)
            if h is not None:
                self.yaw.set_target(h)
        elif self.yaw_mode == "travel" and behaviour is not None and behaviour.travel_heading is not None:
            self.yaw.set_target(behaviour.travel_heading)
        return self.yaw.update(dt_s, lim.yaw_rate_rad_s)

    def _prearm_reminder(self) -> None:
        if self.armed or self.t_s - self._last_prearm_reminder < self.cfg.prearm_reminder_s:
            return
        self._last_prearm_reminder = self.t_s
        failures = self.prearm_failures()
        if failures and self.t_s > self.vehicle.cfg.gps.time_to_first_fix_s + 2.0:
            self.announce(failures[0], "critical")

    # ------------------------------------------------------------------ status
    def status(self) -> AutopilotStatus:
        bat = self.vehicle.battery
        fix = self.vehicle.gps.latest
        lat, lon, alt = self.origin.to_geodetic(self.p_est) if self.position_ok else (math.nan,) * 3
        seq = self.executor.nav_index if self.mission_items() else -1
        return AutopilotStatus(
            mode=self.mode.name,
            armed=self.armed,
            mission_seq=seq,
            battery_voltage_v=bat.voltage_v,
            battery_remaining_pct=bat.remaining_pct,
            gps_fix_type=fix.fix_type,
            satellites=fix.satellites,
            lat_deg=lat,
            lon_deg=lon,
            alt_amsl_m=alt,
            camera_trigger_distance_m=self.cam_trigg_dist_m,
            landed=self.landed,
        )


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
