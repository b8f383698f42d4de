"""A MAVLink connection to one vehicle (ArduPilot or PX4) through pymavlink.

    link = VehicleLink.connect("udpin:0.0.0.0:14550", LinkConfig())
    link.pump(0.5)                   # read what arrived, keep the state, send our heartbeat
    link.state.mode, link.state.battery_pct, ...
    link.command(MAV_CMD_..., p1, ...)   # COMMAND_LONG with retries, returns on COMMAND_ACK

Connection strings are pymavlink's: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT,
/dev/ttyUSB0 (with baud), ... Everything is single-threaded: waiting pumps the link.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from flight.config import LinkConfig
from flight.link.errors import CommandFailedError, LinkError, LinkLostError

RESULT_NAMES = {
    v: k.removeprefix("MAV_RESULT_")
    for k, v in vars(mav).items()
    if k.startswith("MAV_RESULT_") and isinstance(v, int)
}
# Generic mode names -> what each firmware calls them.
PX4_MODE_NAMES = {
    "AUTO": "MISSION",
    "GUIDED": "LOITER",
    "LOITER": "LOITER",
    "RTL": "RTL",
    "LAND": "LAND",
    "BRAKE": "LOITER",
    "SMART_RTL": "RTL",
}
STREAM_MESSAGES_HZ = {  # what the monitor needs
    "GLOBAL_POSITION_INT": 10.0,
    "ATTITUDE": 10.0,
    "SYS_STATUS": 2.0,
    "GPS_RAW_INT": 2.0,
    "MISSION_CURRENT": 2.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
}


@dataclass
class VehicleState:
    """What the vehicle last told us (NaN / None until it has)."""

    last_heartbeat_s: float = -math.inf  # time.monotonic()
    autopilot: int = 0  # MAV_AUTOPILOT
    vehicle_type: int = 0  # MAV_TYPE
    base_mode: int = 0
    custom_mode: int = 0
    mode: str = ""
    armed: bool = False
    system_status: int = 0
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_amsl_m: float = math.nan
    relative_alt_m: float = math.nan
    v_ned_m_s: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    roll_rad: float = math.nan
    pitch_rad: float = math.nan
    yaw_ned_rad: float = math.nan
    battery_voltage_v: float = math.nan
    battery_pct: float = math.nan
    gps_fix_type: int = 0
    satellites: int = 0
    home: tuple[float, float, float] | None = None  # lat, lon, AMSL
    mission_current: int = -1
    mission_total: int = -1
    last_reached: int = -1
    landed_state: int = 0  # MAV_LANDED_STATE (0 unknown)
    position_time_s: float = -math.inf
    statustext: collections.deque = field(default_factory=lambda: collections.deque(maxlen=20))

    @property
    def is_ardupilot(self) -> bool:
        return self.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA

    @property
    def is_px4(self) -> bool:
        return self.autopilot == mav.MAV_AUTOPILOT_PX4

    @property
    def on_ground(self) -> bool:
        if self.landed_state == mav.MAV_LANDED_STATE_ON_GROUND:
            return True
        if self.landed_state in (
            mav.MAV_LANDED_STATE_IN_AIR,
            mav.MAV_LANDED_STATE_TAKEOFF,
            mav.MAV_LANDED_STATE_LANDING,
        ):
            return False
        return not self.armed  # no EXTENDED_SYS_STATE: a disarmed copter is on the ground


Listener = Callable[[object], None]


class VehicleLink:
    def __init__(self, conn: mavutil.mavfile, cfg: LinkConfig, url: str):
        self.conn = conn
        self.cfg = cfg
        self.url = url
        self.state = VehicleState()
        self.target_system = 0
        self.target_component = 0
        self._last_gcs_heartbeat = -math.inf
        self._listeners: list[Listener] = []
        self._queue: collections.deque = collections.deque(maxlen=2000)  # for wait_for()

    # ------------------------------------------------------------------ setup
    @classmethod
    def connect(cls, url: str, cfg: LinkConfig | None = None) -> VehicleLink:
        """Open the connection and wait for an autopilot's heartbeat."""
        cfg = cfg or LinkConfig()
        try:
            conn = mavutil.mavlink_connection(
                url,
                source_system=cfg.source_system,
                source_component=cfg.source_component,
                dialect="ardupilotmega",
                autoreconnect=True,
            )
        except Exception as exc:  # pymavlink raises a variety of OSError/ValueError subclasses
            raise LinkError(f"cannot open '{url}': {exc}") from exc
        link = cls(conn, cfg, url)
        deadline = time.monotonic() + cfg.connect_timeout_s
        while time.monotonic() < deadline:
            link.pump(0.2)
            if link.target_system:
                link.request_streams()
                return link
        conn.close()
        raise LinkLostError(f"no heartbeat from an autopilot on '{url}' within {cfg.connect_timeout_s:.0f} s")

    def close(self) -> None:
        self.conn.close()

    def add_listener(self, fn: Listener) -> None:
        """fn(msg) for every message received from the vehicle."""
        self._listeners.append(fn)

    def remove_listener(self, fn: Listener) -> None:
        if fn in self._listeners:
            self._listeners.remove(fn)

    @property
    def mav(self):
        return self.conn.mav

    # ----------------------------------------------------------------- inbound
    def pump(self, duration_s: float = 0.0) -> None:
        """Handle everything that arrives within duration_s (at least one poll)."""
        end = time.monotonic() + duration_s
        while True:
            self._heartbeat_out()
            remaining = end - time.monotonic()
            msg = self.conn.recv_match(blocking=remaining > 0, timeout=max(min(remaining, 0.1), 0.0))
            if msg is not None:
                self._handle(msg)
                continue
            if time.monotonic() >= end:
                return

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        src = msg.get_srcSystem()
        s = self.state
        if kind == "HEARTBEAT":
            if msg.type == mav.MAV_TYPE_GCS or msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
                return  # another ground station
            if not self.target_system:
                self.target_system, self.target_component = src, msg.get_srcComponent()
            if src != self.target_system:
                return
            s.last_heartbeat_s = time.monotonic()
            s.autopilot, s.vehicle_type = msg.autopilot, msg.type
            s.base_mode, s.custom_mode, s.system_status = msg.base_mode, msg.custom_mode, msg.system_status
            s.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            s.mode = mavutil.mode_string_v10(msg)
        elif self.target_system and src != self.target_system:
            return
        elif kind == "GLOBAL_POSITION_INT":
            s.lat_deg, s.lon_deg = msg.lat * 1e-7, msg.lon * 1e-7
            s.alt_amsl_m, s.relative_alt_m = msg.alt * 1e-3, msg.relative_alt * 1e-3
            s.v_ned_m_s = (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01)
            s.position_time_s = time.monotonic()
        elif kind == "ATTITUDE":
            s.roll_rad, s.pitch_rad, s.yaw_ned_rad = msg.roll, msg.pitch, msg.yaw
        elif kind == "SYS_STATUS":
            if msg.voltage_battery != 65535:
                s.battery_voltage_v = msg.voltage_battery * 1e-3
            if msg.battery_remaining >= 0:
                s.battery_pct = float(msg.battery_remaining)
        elif kind == "BATTERY_STATUS":
            if msg.battery_remaining >= 0:
                s.battery_pct = float(msg.battery_remaining)
        elif kind == "GPS_RAW_INT":
            s.gps_fix_type, s.satellites = msg.fix_type, msg.satellites_visible
        elif kind == "HOME_POSITION":
            s.home = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif kind == "MISSION_CURRENT":
            s.mission_current = msg.seq
            total = getattr(msg, "total", 65535)
            if total != 65535:
                s.mission_total = total
        elif kind == "MISSION_ITEM_REACHED":
            s.last_reached = msg.seq
        elif kind == "EXTENDED_SYS_STATE":
            s.landed_state = msg.landed_state
        elif kind == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
            s.statustext.append((time.monotonic(), msg.severity, text.rstrip("\x00")))
        self._queue.append(msg)
        for fn in self._listeners:
            fn(msg)

    def _heartbeat_out(self) -> None:
        now = time.monotonic()
        if now - self._last_gcs_heartbeat >= 1.0:
            self._last_gcs_heartbeat = now
            self.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)

    def heartbeat_age_s(self) -> float:
        return time.monotonic() - self.state.last_heartbeat_s

    def check_alive(self) -> None:
        age = self.heartbeat_age_s()
        if age > self.cfg.heartbeat_timeout_s:
            raise LinkLostError(
                f"no heartbeat from vehicle {self.target_system} on '{self.url}' for {age:.1f} s"
            )

    def wait_for(
        self, types: tuple[str, ...], timeout_s: float, predicate: Callable[[object], bool] | None = None
    ):
        """The next message of one of `types` (matching `predicate`) within timeout_s, or None."""
        self._queue.clear()
        end = time.monotonic() + timeout_s
        while True:
            while self._queue:
                m = self._queue.popleft()
                if m.get_type() in types and (predicate is None or predicate(m)):
                    return m
            remaining = end - time.monotonic()
            if remaining <= 0:
                return None
            self._heartbeat_out()
            msg = self.conn.recv_match(blocking=True, timeout=min(remaining, 0.05))
            if msg is not None:
                self._handle(msg)

    # ---------------------------------------------------------------- commands
    def command(
        self,
        command: int,
        *params: float,
        name: str | None = None,
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> int:
        """COMMAND_LONG with up to `retries` re-sends (confirmation counting up); returns the
        MAV_RESULT, raises CommandFailedError if it is not ACCEPTED or never acknowledged."""
        p = list(params) + [0.0] * (7 - len(params))
        label = name or f"MAV_CMD {command}"
        timeout_s = timeout_s or self.cfg.command_timeout_s
        tries = (self.cfg.max_retries if retries is None else retries) + 1
        for confirmation in range(tries):
            self.mav.command_long_send(
                self.target_system, self.target_component, command, min(confirmation, 255), *p
            )
            ack = self.wait_for(("COMMAND_ACK",), timeout_s, lambda m: m.command == command)
            if ack is None:
                continue
            if ack.result == mav.MAV_RESULT_IN_PROGRESS:
                ack = self.wait_for(
                    ("COMMAND_ACK",),
                    timeout_s * 5,
                    lambda m: m.command == command and m.result != mav.MAV_RESULT_IN_PROGRESS,
                )
                if ack is None:
                    continue
            if ack.result != mav.MAV_RESULT_ACCEPTED:
                raise CommandFailedError(
                    label, RESULT_NAMES.get(ack.result, str(ack.result)), self.last_statustext()
                )
            return ack.result
        raise CommandFailedError(label, "no COMMAND_ACK", f"{tries} tries over {tries * timeout_s:.0f} s")

    def last_statustext(self, within_s: float = 3.0) -> str:
        now = time.monotonic()
        recent = [t for (ts, _sev, t) in self.state.statustext if now - ts <= within_s]
        return recent[-1] if recent else ""

    def request_streams(self) -> None:
        """Ask for the messages the monitor needs (SET_MESSAGE_INTERVAL, and ArduPilot's streams)."""
        for name, hz in STREAM_MESSAGES_HZ.items():
            msg_id = getattr(mav, f"MAVLINK_MSG_ID_{name}")
            self.mav.command_long_send(
                self.target_system,
                self.target_component,
                mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                msg_id,
                1e6 / hz,
                0,
                0,
                0,
                0,
                0,
            )
        if self.state.is_ardupilot:
            self.mav.request_data_stream_send(
                self.target_system, self.target_component, mav.MAV_DATA_STREAM_ALL, 4, 1
            )

    def request_message(self, name: str) -> None:
        msg_id = getattr(mav, f"MAVLINK_MSG_ID_{name}")
        self.mav.command_long_send(
            self.target_system,
            self.target_component,
            mav.MAV_CMD_REQUEST_MESSAGE,
            0,
            msg_id,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    # ------------------------------------------------------------------- modes
    def mode_number(self, name: str) -> tuple[int, int, int]:
        """(base_mode flags, custom main, custom sub) for a generic mode name."""
        if self.state.is_px4:
            px4 = PX4_MODE_NAMES.get(name, name)
            if px4 not in mavutil.px4_map:
                raise LinkError(f"mode {name} has no PX4 equivalent")
            return mavutil.px4_map[px4]
        mapping = self.conn.mode_mapping() or mavutil.mode_mapping_byname(mav.MAV_TYPE_QUADROTOR)
        if name not in mapping:
            raise LinkError(f"vehicle has no mode {name} (modes: {', '.join(sorted(mapping))})")
        return mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mapping[name], 0

    def set_mode(self, name: str, timeout_s: float = 5.0) -> None:
        """Switch mode (MAV_CMD_DO_SET_MODE) and wait until the heartbeat shows it."""
        base, main, sub = self.mode_number(name)
        self.command(mav.MAV_CMD_DO_SET_MODE, base, main, sub, name=f"set mode {name}")
        want = PX4_MODE_NAMES.get(name, name) if self.state.is_px4 else name
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.state.mode == want or self.state.mode.endswith(want):
                return
            self.pump(0.1)
        raise CommandFailedError(
            f"set mode {name}", "not confirmed by heartbeat", f"mode is {self.state.mode}"
        )

    def arm(self, timeout_s: float = 5.0) -> None:
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, name="arm", retries=2)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not self.state.armed:
            self.pump(0.1)
        if not self.state.armed:
            raise CommandFailedError("arm", "not confirmed by heartbeat", self.last_statustext())

    # -------------------------------------------------------------- parameters
    def get_param(self, name: str, timeout_s: float | None = None) -> float | None:
        timeout_s = timeout_s or self.cfg.item_timeout_s
        for _ in range(self.cfg.max_retries + 1):
            self.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
            m = self.wait_for(("PARAM_VALUE",), timeout_s, lambda m: _param_id(m) == name)
            if m is not None:
                return float(m.param_value)
        return None

    def set_param(self, name: str, value: float, timeout_s: float | None = None) -> None:
        timeout_s = timeout_s or self.cfg.item_timeout_s
        for _ in range(self.cfg.max_retries + 1):
            self.mav.param_set_send(
                self.target_system,
                self.target_component,
                name.encode(),
                float(value),
                mav.MAV_PARAM_TYPE_REAL32,
            )
            m = self.wait_for(("PARAM_VALUE",), timeout_s, lambda m: _param_id(m) == name)
            if m is not None:
                if abs(float(m.param_value) - float(value)) > 1e-3 * max(1.0, abs(value)):
                    raise CommandFailedError(f"set {name}={value}", f"vehicle kept {m.param_value}")
                return
        raise CommandFailedError(f"set {name}={value}", "no PARAM_VALUE", f"{self.cfg.max_retries + 1} tries")


def _device_and_baud(url: str) -> tuple[str, int]:
    """pymavlink's device string and baud rate: `serial:/dev/ttyUSB0:57600` and MAVProxy's
    `/dev/ttyUSB0,57600` are accepted besides pymavlink's own forms (udpin:, udpout:, tcp:, ...)."""
    baud = 57600
    if url.startswith("serial:"):
        rest = url.removeprefix("serial:")
        dev, _, b = rest.rpartition(":")
        if dev and b.isdigit():
            return dev, int(b)
        return rest, baud
    if "," in url and url.split(":", 1)[0] not in ("udp", "udpin", "udpout", "tcp", "tcpin", "udpbcast"):
        dev, _, b = url.rpartition(",")
        if b.isdigit():
            return dev, int(b)
    return url, baud


def _param_id(m) -> str:
    raw = m.param_id
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).split("\x00", 1)[0]
