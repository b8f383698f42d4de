"""Autopilot parameters: an ArduCopter-like subset with ranges, served over the MAVLink
parameter protocol. Units are ArduPilot's (cm, cm/s, cdeg, ms where ArduPilot uses them)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

REAL32 = mav.MAV_PARAM_TYPE_REAL32
INT8 = mav.MAV_PARAM_TYPE_INT8
INT16 = mav.MAV_PARAM_TYPE_INT16
INT32 = mav.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    minimum: float
    maximum: float
    type: int = REAL32
    doc: str = ""


# fmt: off
PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("SYSID_THISMAV", 1, 1, 255, INT16, "system id of this vehicle"),
    ParamSpec("SYSID_MYGCS", 255, 1, 255, INT16, "GCS whose heartbeat counts (so does any GCS-type one)"),
    ParamSpec("FRAME_CLASS", 1, 0, 15, INT8, "1 = quad"),
    ParamSpec("FRAME_TYPE", 1, 0, 18, INT8, "1 = X"),
    ParamSpec("ARMING_CHECK", 1, 0, 0x7FFFF, INT32, "1 = all pre-arm checks, 0 = none"),
    ParamSpec("DISARM_DELAY", 10, 0, 127, INT8, "s landed and idle before an automatic disarm (0 = never)"),
    ParamSpec("ANGLE_MAX", 3000, 1000, 8000, INT16, "cdeg, maximum lean angle"),
    ParamSpec("WPNAV_SPEED", 500, 20, 2000, REAL32, "cm/s, horizontal speed in AUTO/GUIDED"),
    ParamSpec("WPNAV_SPEED_UP", 250, 10, 1000, REAL32, "cm/s, climb speed"),
    ParamSpec("WPNAV_SPEED_DN", 150, 10, 500, REAL32, "cm/s, descent speed"),
    ParamSpec("WPNAV_ACCEL", 250, 50, 500, REAL32, "cm/s/s, horizontal acceleration"),
    ParamSpec("WPNAV_ACCEL_Z", 100, 50, 500, REAL32, "cm/s/s, vertical acceleration"),
    ParamSpec("WPNAV_JERK", 1.0, 0.5, 20, REAL32, "m/s/s/s, jerk limit of the track"),
    ParamSpec("WPNAV_RADIUS", 200, 5, 1000, REAL32, "cm, waypoint acceptance radius"),
    ParamSpec("WP_YAW_BEHAVIOR", 2, 0, 3, INT8, "0 keep, 1 face next wp, 2 same except RTL, 3 course"),
    ParamSpec("ATC_SLEW_YAW", 6000, 500, 18000, REAL32, "cdeg/s, yaw slew rate in autonomous modes"),
    ParamSpec("LOIT_SPEED", 500, 20, 2000, REAL32, "cm/s"),
    ParamSpec("RTL_ALT", 1500, 200, 300000, INT32, "cm above home to return at"),
    ParamSpec("RTL_ALT_FINAL", 0, 0, 100000, INT32, "cm above home to end RTL at (0 = land)"),
    ParamSpec("RTL_LOIT_TIME", 5000, 0, 60000, INT32, "ms to loiter above home before descending"),
    ParamSpec("RTL_SPEED", 0, 0, 2000, REAL32, "cm/s (0 = WPNAV_SPEED)"),
    ParamSpec("RTL_CLIMB_MIN", 0, 0, 3000, INT16, "cm to climb at least when RTL starts"),
    ParamSpec("LAND_SPEED", 50, 30, 200, INT16, "cm/s, final descent speed"),
    ParamSpec("LAND_SPEED_HIGH", 0, 0, 500, INT16, "cm/s above LAND_ALT_LOW (0 = WPNAV_SPEED_DN)"),
    ParamSpec("LAND_ALT_LOW", 1000, 100, 10000, INT16, "cm, switch to LAND_SPEED below this"),
    ParamSpec("PILOT_TKOFF_ALT", 0, 0, 1000, REAL32, "cm, unused (no RC)"),
    ParamSpec("FENCE_ENABLE", 0, 0, 1, INT8, "geofence on/off"),
    ParamSpec("FENCE_TYPE", 7, 0, 15, INT8, "bits: 1 max altitude, 2 circle, 4 polygon, 8 min altitude"),
    ParamSpec("FENCE_ACTION", 1, 0, 5, INT8, "0 report, 1 RTL (LAND if already in RTL), 2 LAND"),
    ParamSpec("FENCE_ALT_MAX", 100, 10, 1000, REAL32, "m above home"),
    ParamSpec("FENCE_ALT_MIN", -10, -100, 100, REAL32, "m above home"),
    ParamSpec("FENCE_RADIUS", 300, 30, 10000, REAL32, "m, circular fence around home"),
    ParamSpec("FENCE_MARGIN", 2, 1, 10, REAL32, "m"),
    ParamSpec("BATT_MONITOR", 4, 0, 30, INT8, "4 = voltage and current"),
    ParamSpec("BATT_CAPACITY", 5000, 0, 100000, INT32, "mAh"),
    ParamSpec("BATT_LOW_VOLT", 14.0, 0, 60, REAL32, "V, low-battery failsafe below this (0 = off)"),
    ParamSpec("BATT_CRT_VOLT", 13.2, 0, 60, REAL32, "V, critical-battery failsafe below this (0 = off)"),
    ParamSpec("BATT_LOW_MAH", 0, 0, 100000, REAL32, "mAh remaining for low battery (0 = off)"),
    ParamSpec("BATT_CRT_MAH", 0, 0, 100000, REAL32, "mAh remaining for critical battery (0 = off)"),
    ParamSpec("BATT_LOW_TIMER", 10, 0, 120, INT8, "s below a threshold before the failsafe fires"),
    ParamSpec("BATT_FS_LOW_ACT", 2, 0, 5, INT8, "0 none, 1 LAND, 2 RTL"),
    ParamSpec("BATT_FS_CRT_ACT", 1, 0, 5, INT8, "0 none, 1 LAND, 2 RTL"),
    ParamSpec("BATT_ARM_VOLT", 0, 0, 60, REAL32, "V needed to arm (0 = BATT_LOW_VOLT)"),
    ParamSpec("FS_GCS_ENABLE", 0, 0, 7, INT8, "0 off, 1 RTL, 2 continue AUTO else RTL, 5 LAND"),
    ParamSpec("FS_GCS_TIMEOUT", 5, 2, 120, REAL32, "s without a ground-station heartbeat"),
    # ArduCopter defaults FS_DR_ENABLE to 2 (RTL); 0 here so that under-deck passes are not cut short.
    ParamSpec("FS_DR_ENABLE", 0, 0, 6, INT8, "GPS-denied (dead reckoning) failsafe: 0 off, 1 LAND, 2 RTL"),
    ParamSpec("FS_DR_TIMEOUT", 30, 0, 120, INT8, "s of dead reckoning before FS_DR_ENABLE acts"),
    ParamSpec("GPS_TYPE", 1, 0, 25, INT8, "1 = auto"),
    ParamSpec("INS_GYROFFS_X", 0.0012, -1, 1, REAL32, "rad/s, calibrated"),
    ParamSpec("INS_GYROFFS_Y", -0.0008, -1, 1, REAL32, "rad/s, calibrated"),
    ParamSpec("INS_GYROFFS_Z", 0.0004, -1, 1, REAL32, "rad/s, calibrated"),
    ParamSpec("INS_ACCOFFS_X", 0.031, -3.5, 3.5, REAL32, "m/s/s, calibrated"),
    ParamSpec("INS_ACCOFFS_Y", -0.024, -3.5, 3.5, REAL32, "m/s/s, calibrated"),
    ParamSpec("INS_ACCOFFS_Z", 0.110, -3.5, 3.5, REAL32, "m/s/s, calibrated"),
    ParamSpec("COMPASS_OFS_X", 12.0, -400, 400, REAL32, "mGauss, calibrated"),
    ParamSpec("COMPASS_OFS_Y", -35.0, -400, 400, REAL32, "mGauss, calibrated"),
    ParamSpec("COMPASS_OFS_Z", 8.0, -400, 400, REAL32, "mGauss, calibrated"),
    ParamSpec("MNT1_PITCH_MIN", -90, -180, 0, REAL32, "deg, gimbal pitch limit (read-only)"),
    ParamSpec("MNT1_PITCH_MAX", 90, 0, 180, REAL32, "deg, gimbal pitch limit, up (read-only)"),
    ParamSpec("CAM1_TRIGG_DIST", 0, 0, 1000, REAL32, "m between camera triggers (DO_SET_CAM_TRIGG_DIST)"),
    # Simulation faults (ArduPilot SITL names where it has one).
    ParamSpec("SIM_GPS_DISABLE", 0, 0, 1, INT8, "1 = GPS lost"),
    ParamSpec("SIM_WIND_SPD", 0, 0, 30, REAL32, "m/s mean wind"),
    ParamSpec("SIM_WIND_DIR", 0, 0, 360, REAL32, "deg, direction the wind blows from"),
    ParamSpec("SIM_WIND_TURB", 0, 0, 10, REAL32, "m/s turbulence sigma"),
    ParamSpec("SIM_BATT_DRAIN", 1, 0, 1000, REAL32, "battery drain factor"),
    ParamSpec("SIM_LINK_LOSS", 0, 0, 100, REAL32, "% of packets dropped each way"),
    ParamSpec("SIM_LINK_LAT_MS", 0, 0, 5000, REAL32, "ms of added link latency each way"),
)
# fmt: on

READ_ONLY = frozenset({"SYSID_THISMAV", "FRAME_CLASS", "FRAME_TYPE", "MNT1_PITCH_MIN", "MNT1_PITCH_MAX"})


class ParamError(ValueError):
    pass


class ParamStore:
    """Values by name, in a fixed order (the param_index of the protocol)."""

    def __init__(self, specs: tuple[ParamSpec, ...] = PARAM_SPECS):
        self.specs = {s.name: s for s in specs}
        self.names = [s.name for s in specs]
        self._values = {s.name: float(s.default) for s in specs}
        self._listeners: list[Callable[[str, float], None]] = []

    def __len__(self) -> int:
        return len(self.names)

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str) -> float:
        return self._values[name]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def on_change(self, fn: Callable[[str, float], None]) -> None:
        self._listeners.append(fn)

    def set(self, name: str, value: float, *, force: bool = False) -> float:
        """Set a value after checking name, finiteness, range and type; returns the stored
        value (integers are rounded). Raises ParamError with the reason."""
        spec = self.specs.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name!r}")
        if name in READ_ONLY and not force:
            raise ParamError(f"{name} is read-only")
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{name}: value {value} is not finite")
        if not spec.minimum <= value <= spec.maximum:
            raise ParamError(f"{name}: {value:g} outside [{spec.minimum:g}, {spec.maximum:g}]")
        if spec.type != REAL32:
            value = float(round(value))
        old = self._values[name]
        self._values[name] = value
        if value != old:
            for fn in self._listeners:
                fn(name, value)
        return value
