"""The MAVLink 2 face of the autopilot: system 1, component 1 over UDP. Decodes what
ground stations send (commands, mission and parameter protocols, guided targets, heartbeats)
into `Autopilot` calls, and sends heartbeats, telemetry streams, STATUSTEXT, COMMAND_ACK,
mission progress. Malformed input is counted and answered (UNSUPPORTED / DENIED), never
fatal; with a signing key, unsigned or wrongly signed packets are dropped and counted."""

from __future__ import annotations

import hashlib
import logging
import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, Field, field_validator
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.core import FORCE_MAGIC, Autopilot
from sim.autopilot.frames import enu_yaw_from_compass, ned_to_enu
from sim.autopilot.link import Address, LinkFaults, UdpLink
from sim.autopilot.mission import MissionItem, MissionType
from sim.autopilot.modes import CopterMode
from sim.autopilot.telemetry import (
    DATA_STREAMS,
    DEFAULT_RATES_HZ,
    MSG_NAMES,
    StreamScheduler,
    TelemetryBuilder,
)
from sim.autopilot.transfer import MissionTransfer

log = logging.getLogger(__name__)

SIGNING_EPOCH_S = 1420070400  # 2015-01-01, MAVLink 2 signing timestamps count 10 us from here
PARAMS_PER_CYCLE = 8  # PARAM_REQUEST_LIST is answered gradually, like ArduPilot


class MavlinkConfig(BaseModel):
    host: str = "127.0.0.1"  # bind address ("0.0.0.0" to accept remote ground stations)
    port: int = Field(14555, ge=0, le=65535)  # 0 = any free port
    outs: list[str] = Field(default_factory=list)  # "host:port" that get telemetry unasked
    system_id: int = Field(1, ge=1, le=255)
    signing_passphrase: str | None = None  # key = sha256(passphrase), as MAVProxy's `signing setup`
    signing_key_hex: str | None = None  # or the 32-byte key in hex
    stream_rates_hz: dict[str, float] = Field(default_factory=dict)  # overrides of DEFAULT_RATES_HZ
    faults: LinkFaults = Field(default_factory=LinkFaults)

    @field_validator("outs")
    @classmethod
    def _check_outs(cls, outs: list[str]) -> list[str]:
        for o in outs:
            host, _, port = o.rpartition(":")
            if not host or not port.isdigit():
                raise ValueError(f"out address {o!r} is not host:port")
        return outs

    @field_validator("signing_key_hex")
    @classmethod
    def _check_key(cls, key: str | None) -> str | None:
        if key is not None and (len(key) != 64 or any(c not in "0123456789abcdefABCDEF" for c in key)):
            raise ValueError("signing_key_hex must be 64 hex digits (32 bytes)")
        return key

    def signing_key(self) -> bytes | None:
        if self.signing_key_hex:
            return bytes.fromhex(self.signing_key_hex)
        if self.signing_passphrase:
            return hashlib.sha256(self.signing_passphrase.encode()).digest()
        return None

    def out_addresses(self) -> list[Address]:
        return [(h, int(p)) for h, _, p in (o.rpartition(":") for o in self.outs)]


@dataclass
class ServerStats:
    messages_in: int = 0
    bad_packets: int = 0  # CRC, framing, unknown ids
    rejected_signature: int = 0  # unsigned or wrongly signed while signing is on
    ignored_other_target: int = 0
    handler_errors: int = 0
    commands: int = 0


class MavlinkServer:
    def __init__(self, config: MavlinkConfig, autopilot: Autopilot, rng: np.random.Generator):
        self.cfg = config
        self.ap = autopilot
        self.sysid = config.system_id
        self.compid = mav.MAV_COMP_ID_AUTOPILOT1
        self.stats = ServerStats()
        self.link = UdpLink(config.host, config.port, config.out_addresses(), config.faults, rng)
        self.key = config.signing_key()
        self.encoder = self._new_mavlink()
        if self.key:
            self.encoder.signing.sign_outgoing = True
        self._parsers: dict[Address, mav.MAVLink] = {}
        self.telemetry = TelemetryBuilder(autopilot, lambda: self.link.faults.loss_pct)
        self.streams = StreamScheduler(DEFAULT_RATES_HZ | config.stream_rates_hz)
        self.transfer = MissionTransfer(
            autopilot.missions, self._send, self._mission_replaced, self._home_item
        )
        self._param_queue: deque[tuple[int, Address | None]] = deque()
        self._last_heartbeat_wall = 0.0
        self._recent_cmd: dict[tuple[Address, int], tuple[float, int]] = {}
        self._last_home = autopilot.home_world.copy()

    @property
    def address(self) -> Address:
        return self.link.address

    def _new_mavlink(self) -> mav.MAVLink:
        m = mav.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        m.robust_parsing = True
        if self.key:
            m.signing.secret_key = self.key
            m.signing.link_id = 0
            m.signing.timestamp = int((time.time() - SIGNING_EPOCH_S) * 100_000)
            m.signing.allow_unsigned_callback = _allow_unsigned
        return m

    def close(self) -> None:
        self.link.close()

    # ------------------------------------------------------------------ output
    def _send(self, msg: mav.MAVLink_message, to: Address | None = None) -> None:
        self.link.send(msg.pack(self.encoder), to)

    def send_statustext(self, severity: int, text: str) -> None:
        self._send(mav.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0))

    def _ack(self, command: int, result: int, peer: Address, msg) -> None:
        self._send(
            mav.MAVLink_command_ack_message(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
            peer,
        )

    # ------------------------------------------------------------------ the cycle
    def update(self, t_s: float) -> None:
        """Handle what arrived, then send what is due (called every autopilot cycle)."""
        for data, peer in self.link.receive():
            self._datagram(data, peer)
        self.transfer.poll()
        ap = self.ap
        while ap.events:
            ev = ap.events.popleft()
            self.send_statustext(ev.severity, ev.text)
        while ap.reached:
            self._send(mav.MAVLink_mission_item_reached_message(ap.reached.popleft()))
        if ap.mission_current_changed:
            ap.mission_current_changed = False
            self._send(self.telemetry.mission_current())
        if not np.array_equal(ap.home_world, self._last_home):
            self._last_home = ap.home_world.copy()
            self._send(self.telemetry.home_position())
        due = self.streams.due(t_s)
        now = time.monotonic()
        if "HEARTBEAT" not in due and now - self._last_heartbeat_wall > 1.0:
            due.append("HEARTBEAT")  # keep the link alive when the simulation runs slow
        for name in due:
            if name == "HEARTBEAT":
                self._last_heartbeat_wall = now
            self._send(self.telemetry.builders[name]())
        for _ in range(min(PARAMS_PER_CYCLE, len(self._param_queue))):
            index, peer = self._param_queue.popleft()
            self._send_param(index, peer)
        self.link.flush()

    def _datagram(self, data: bytes, peer: Address) -> None:
        parser = self._parsers.get(peer)
        if parser is None:
            parser = self._parsers[peer] = self._new_mavlink()
        # One datagram carries whole packets: never let a truncated one swallow the next.
        parser.buf, parser.buf_index = bytearray(), 0
        parser.expected_length = mav.HEADER_LEN_V1 + 2
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # the parser itself must never take the vehicle down
            self.stats.bad_packets += 1
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                if "signature" in str(getattr(msg, "reason", "")):
                    self.stats.rejected_signature += 1
                else:
                    self.stats.bad_packets += 1
                continue
            self.stats.messages_in += 1
            try:
                self._dispatch(msg, peer)
            except Exception as exc:  # a malformed message: count it, answer if it was a command
                self.stats.handler_errors += 1
                log.warning("error handling %s from %s: %s", msg.get_type(), peer, exc)
                if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                    self._ack(msg.command, mav.MAV_RESULT_DENIED, peer, msg)

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", None)
        tc = getattr(msg, "target_component", 0)
        if ts is None:
            return True
        ok = ts in (0, self.sysid) and tc in (0, self.compid)
        if not ok:
            self.stats.ignored_other_target += 1
        return ok

    # ------------------------------------------------------------------ dispatch
    def _dispatch(self, msg, peer: Address) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == mav.MAV_TYPE_GCS or msg.get_srcSystem() == int(self.ap.params["SYSID_MYGCS"]):
                self.ap.last_gcs_heartbeat_s = self.ap.t_s
            return
        handler = _HANDLERS.get(kind)
        if handler is None or not self._for_us(msg):
            return
        handler(self, msg, peer)

    # commands ---------------------------------------------------------
    def _command(self, msg, peer: Address, is_int: bool) -> None:
        self.stats.commands += 1
        key = (peer, msg.command)
        confirmation = getattr(msg, "confirmation", 0)
        recent = self._recent_cmd.get(key)
        now = time.monotonic()
        if confirmation > 0 and recent is not None and now - recent[0] < 3.0:
            self._ack(msg.command, recent[1], peer, msg)  # a retransmission: do not run it twice
            return
        result = self._run_command(msg, peer, is_int)
        self._recent_cmd[key] = (now, result)
        if result is not None:
            self._ack(msg.command, result, peer, msg)

    def _run_command(self, msg, peer: Address, is_int: bool) -> int | None:
        ap = self.ap
        c = msg.command
        p1, p2, p3, p4 = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
        if is_int:
            x, y, z, frame = msg.x, msg.y, float(msg.z), msg.frame
            lat, lon = x * 1e-7, y * 1e-7
        else:
            x, y, z, frame = (
                float(msg.param5),
                float(msg.param6),
                float(msg.param7),
                mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            )
            lat, lon = x, y
        ok = mav.MAV_RESULT_ACCEPTED

        def result(success_reason: tuple[bool, str], fail: int = mav.MAV_RESULT_FAILED) -> int:
            return ok if success_reason[0] else fail

        if c == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p2 - FORCE_MAGIC) < 0.5
            if p1 == 1.0:
                return result(ap.arm(force=force))
            if p1 == 0.0:
                return result(ap.disarm(force=force))
            return mav.MAV_RESULT_DENIED
        if c == mav.MAV_CMD_DO_SET_MODE:
            if not int(p1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mav.MAV_RESULT_UNSUPPORTED
            if not math.isfinite(p2) or int(p2) not in CopterMode._value2member_map_:
                return mav.MAV_RESULT_DENIED
            return result(ap.set_mode(int(p2)))
        if c == mav.MAV_CMD_NAV_TAKEOFF:
            if not math.isfinite(z):
                return mav.MAV_RESULT_DENIED
            return result(ap.takeoff(z))
        if c == mav.MAV_CMD_NAV_LAND:
            return result(ap.set_mode(CopterMode.LAND))
        if c == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return result(ap.set_mode(CopterMode.RTL))
        if c == mav.MAV_CMD_MISSION_START:
            first = int(p1) if math.isfinite(p1) and p1 > 0 else 0
            return result(ap.start_mission(first))
        if c == mav.MAV_CMD_DO_SET_MISSION_CURRENT:
            if not math.isfinite(p1) or p1 < 0:
                return mav.MAV_RESULT_DENIED
            return result(ap.set_mission_current(int(p1)), mav.MAV_RESULT_DENIED)
        if c == mav.MAV_CMD_CONDITION_YAW:
            return result(
                ap.condition_yaw(p1, p2, int(p3) if math.isfinite(p3) else 0, bool(p4)), mav.MAV_RESULT_DENIED
            )
        if c == mav.MAV_CMD_DO_REPOSITION:
            return self._reposition(p1, p2, p4, lat, lon, z, frame)
        if c in (
            mav.MAV_CMD_DO_CHANGE_SPEED,
            mav.MAV_CMD_DO_SET_ROI_LOCATION,
            mav.MAV_CMD_DO_SET_ROI_NONE,
            mav.MAV_CMD_DO_SET_ROI,
            mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
            mav.MAV_CMD_DO_MOUNT_CONTROL,
            mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
            mav.MAV_CMD_DO_SET_HOME,
        ):
            if c == mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
                flags = float(msg.x) if is_int else float(msg.param5)
                return result(
                    ap.run_do_command(c, (p1, p2, p3, p4, flags, 0, 0), frame, is_int=False),
                    mav.MAV_RESULT_DENIED,
                )
            if c == mav.MAV_CMD_DO_MOUNT_CONTROL:
                return result(
                    ap.run_do_command(c, (p1, p2, p3, p4, 0, 0, z), frame, is_int=False),
                    mav.MAV_RESULT_DENIED,
                )
            return result(
                ap.run_do_command(c, (p1, p2, p3, p4, lat, lon, z), frame, is_int=False),
                mav.MAV_RESULT_DENIED,
            )
        if c == mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
            return ok
        if c == mav.MAV_CMD_DO_FENCE_ENABLE:
            if p1 not in (0.0, 1.0):
                return mav.MAV_RESULT_DENIED
            return result(ap.set_param("FENCE_ENABLE", p1))
        if c == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = MSG_NAMES.get(int(p1)) if math.isfinite(p1) else None
            if name is None or name == "AUTOPILOT_VERSION" or not math.isfinite(p2):
                return mav.MAV_RESULT_DENIED if name is None else mav.MAV_RESULT_UNSUPPORTED
            self.streams.set_interval(name, p2 * 1e-6 if p2 > 0 else p2)
            return ok
        if c == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = MSG_NAMES.get(int(p1)) if math.isfinite(p1) else None
            if name is None:
                return mav.MAV_RESULT_DENIED
            interval = self.streams.interval_s.get(name, 0.0)
            self._send(
                mav.MAVLink_message_interval_message(int(p1), round(interval * 1e6) if interval else -1), peer
            )
            return ok
        if c == mav.MAV_CMD_REQUEST_MESSAGE:
            name = MSG_NAMES.get(int(p1)) if math.isfinite(p1) else None
            if name is None:
                return mav.MAV_RESULT_DENIED
            self._send(self.telemetry.builders[name](), peer)
            return ok
        if c == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send(self.telemetry.autopilot_version(), peer)
            return ok
        if c == mav.MAV_CMD_GET_HOME_POSITION:
            self._send(self.telemetry.home_position(), peer)
            return ok
        return mav.MAV_RESULT_UNSUPPORTED

    def _reposition(
        self, speed: float, flags: float, yaw: float, lat: float, lon: float, alt: float, frame: int
    ) -> int:
        ap = self.ap
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)) or not (
            -90 <= lat <= 90 and -180 <= lon <= 180
        ):
            return mav.MAV_RESULT_DENIED
        change_mode = bool(int(flags) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        change_mode = change_mode and ap.mode is not CopterMode.GUIDED
        if change_mode and not ap.set_mode(CopterMode.GUIDED)[0]:
            return mav.MAV_RESULT_FAILED
        target = ap.position_from(frame, lat, lon, alt)
        yaw_enu = enu_yaw_from_compass(math.degrees(yaw)) if math.isfinite(yaw) else None
        ok, _ = ap.guided_goto(target, yaw_enu, speed if math.isfinite(speed) and speed > 0 else None)
        return mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_FAILED

    # guided targets -----------------------------------------------------
    def _position_target_local(self, msg, peer: Address) -> None:
        ap = self.ap
        mask = msg.type_mask
        frame = msg.coordinate_frame
        if frame not in (
            mav.MAV_FRAME_LOCAL_NED,
            mav.MAV_FRAME_LOCAL_OFFSET_NED,
            mav.MAV_FRAME_BODY_NED,
            mav.MAV_FRAME_BODY_OFFSET_NED,
        ):
            return
        pos = ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float))
        vel = ned_to_enu(np.array([msg.vx, msg.vy, msg.vz], dtype=float))
        if frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
            c, s = math.cos(ap.yaw_now), math.sin(ap.yaw_now)
            # body-yaw frame (x forward, y right, z down) -> ENU
            rot = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
            pos = rot @ np.array([msg.x, msg.y, msg.z], dtype=float)
            vel = rot @ np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        if frame in (mav.MAV_FRAME_LOCAL_OFFSET_NED, mav.MAV_FRAME_BODY_OFFSET_NED):
            pos = ap.p_est + pos
        self._guided_target(mask, pos, vel, msg.yaw, msg.yaw_rate)

    def _position_target_global(self, msg, peer: Address) -> None:
        ap = self.ap
        if msg.coordinate_frame not in (
            mav.MAV_FRAME_GLOBAL_INT,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
            mav.MAV_FRAME_GLOBAL,
            mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        ):
            return
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        pos = (
            ap.position_from(msg.coordinate_frame, lat, lon, float(msg.alt))
            if (-90 <= lat <= 90 and -180 <= lon <= 180)
            else np.full(3, np.nan)
        )
        vel = ned_to_enu(np.array([msg.vx, msg.vy, msg.vz], dtype=float))
        self._guided_target(msg.type_mask, pos, vel, msg.yaw, msg.yaw_rate)

    def _guided_target(
        self, mask: int, pos: np.ndarray, vel: np.ndarray, yaw: float, yaw_rate: float
    ) -> None:
        ap = self.ap
        ignore_pos = mask & 0b111 == 0b111
        ignore_vel = mask & 0b111000 == 0b111000
        yaw_enu = (
            None
            if mask & mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE or not math.isfinite(yaw)
            else (math.pi / 2 - yaw)
        )
        yaw_rate_enu = (
            None
            if mask & mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE or not math.isfinite(yaw_rate)
            else -yaw_rate
        )
        if not ignore_pos:
            ok, reason = ap.guided_goto(pos, yaw_enu)
        elif not ignore_vel:
            ok, reason = ap.guided_velocity(vel, yaw_enu, yaw_rate_enu)
        else:
            return
        if not ok:
            log.debug("guided target refused: %s", reason)

    # parameters ---------------------------------------------------------
    def _send_param(self, index: int, peer: Address | None) -> None:
        store = self.ap.params
        name = store.names[index]
        spec = store.specs[name]
        self._send(
            mav.MAVLink_param_value_message(name.encode(), float(store[name]), spec.type, len(store), index),
            peer,
        )

    def _param_request_list(self, msg, peer: Address) -> None:
        self._param_queue.extend((i, peer) for i in range(len(self.ap.params)))

    def _param_request_read(self, msg, peer: Address) -> None:
        store = self.ap.params
        if msg.param_index >= 0:
            if msg.param_index < len(store):
                self._send_param(msg.param_index, peer)
            return
        name = _param_name(msg.param_id)
        if name in store:
            self._send_param(store.index(name), peer)

    def _param_set(self, msg, peer: Address) -> None:
        store = self.ap.params
        name = _param_name(msg.param_id)
        if name not in store:
            return
        self.ap.set_param(name, float(msg.param_value))
        self._send_param(store.index(name), None)  # every GCS learns the (possibly unchanged) value

    # missions -----------------------------------------------------------
    def _home_item(self) -> MissionItem:
        lat, lon, alt = self.ap.home_geodetic()
        return MissionItem(
            0,
            mav.MAV_FRAME_GLOBAL,
            mav.MAV_CMD_NAV_WAYPOINT,
            0,
            1,
            0,
            0,
            0,
            0,
            round(lat * 1e7),
            round(lon * 1e7),
            float(alt),
        )

    def _mission_replaced(self, mission_type: MissionType) -> None:
        self.ap.mission_uploaded(mission_type)

    def _mission_set_current(self, msg, peer: Address) -> None:
        self.ap.set_mission_current(int(msg.seq))
        self._send(self.telemetry.mission_current())

    # misc ---------------------------------------------------------------
    def _set_mode_msg(self, msg, peer: Address) -> None:
        if msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.ap.set_mode(int(msg.custom_mode))

    def _request_data_stream(self, msg, peer: Address) -> None:
        names = DATA_STREAMS.get(msg.req_stream_id, ())
        for name in names:
            self.streams.set_rate(name, float(msg.req_message_rate) if msg.start_stop else 0.0)

    def _timesync(self, msg, peer: Address) -> None:
        if msg.tc1 == 0:
            self._send(mav.MAVLink_timesync_message(self.ap.t_ns, msg.ts1), peer)

    def _ping(self, msg, peer: Address) -> None:
        if msg.target_system == 0:
            self._send(
                mav.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()),
                peer,
            )


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()


def _allow_unsigned(mav_obj, msg_id: int) -> bool:
    """With signing on, only RADIO_STATUS may come unsigned (as ArduPilot)."""
    return msg_id == mav.MAVLINK_MSG_ID_RADIO_STATUS


_HANDLERS = {
    "COMMAND_LONG": lambda s, m, p: s._command(m, p, False),
    "COMMAND_INT": lambda s, m, p: s._command(m, p, True),
    "SET_MODE": MavlinkServer._set_mode_msg,
    "MISSION_COUNT": lambda s, m, p: s.transfer.on_count(m, p),
    "MISSION_ITEM_INT": lambda s, m, p: s.transfer.on_item(m, p, True),
    "MISSION_ITEM": lambda s, m, p: s.transfer.on_item(m, p, False),
    "MISSION_REQUEST_LIST": lambda s, m, p: s.transfer.on_request_list(m, p),
    "MISSION_REQUEST_INT": lambda s, m, p: s.transfer.on_request(m, p, True),
    "MISSION_REQUEST": lambda s, m, p: s.transfer.on_request(m, p, False),
    "MISSION_CLEAR_ALL": lambda s, m, p: s.transfer.on_clear_all(m, p),
    "MISSION_ACK": lambda s, m, p: s.transfer.on_ack(m, p),
    "MISSION_SET_CURRENT": MavlinkServer._mission_set_current,
    "PARAM_REQUEST_LIST": MavlinkServer._param_request_list,
    "PARAM_REQUEST_READ": MavlinkServer._param_request_read,
    "PARAM_SET": MavlinkServer._param_set,
    "SET_POSITION_TARGET_LOCAL_NED": MavlinkServer._position_target_local,
    "SET_POSITION_TARGET_GLOBAL_INT": MavlinkServer._position_target_global,
    "REQUEST_DATA_STREAM": MavlinkServer._request_data_stream,
    "TIMESYNC": MavlinkServer._timesync,
    "PING": MavlinkServer._ping,
}
