"""A small pymavlink ground station for tests (and scripts) that talk to the SITL: a reader
thread that keeps every message, a heartbeat thread, commands with retries, and the mission
upload/download protocol with client-side retries (so it copes with packet loss).

    with Sitl(SimConfig(...)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready()
        gcs.set_mode("GUIDED"); gcs.arm(); gcs.takeoff(10)
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict, deque
from collections.abc import Callable, Iterable

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.mission import MissionItem
from sim.autopilot.modes import CopterMode


class GcsTimeoutError(TimeoutError):
    pass


class GroundStation:
    def __init__(
        self,
        host: str,
        port: int,
        *,
        system_id: int = 255,
        heartbeat_hz: float = 1.0,
        signing_key: bytes | None = None,
    ):
        self.conn = mavutil.mavlink_connection(
            f"udpout:{host}:{port}",
            source_system=system_id,
            source_component=mav.MAV_COMP_ID_MISSIONPLANNER,
            dialect="ardupilotmega",
        )
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.heartbeat_hz = heartbeat_hz
        self.heartbeats_enabled = threading.Event()
        self.heartbeats_enabled.set()
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        self._latest: dict[str, mav.MAVLink_message] = {}
        self._queues: dict[str, deque] = defaultdict(lambda: deque(maxlen=5000))
        self.statustexts: list[str] = []
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._read, daemon=True, name="gcs-read"),
            threading.Thread(target=self._beat, daemon=True, name="gcs-heartbeat"),
        ]
        self.target_system, self.target_component = 1, 1

    # ------------------------------------------------------------------ plumbing
    def start(self) -> GroundStation:
        self.send(self.conn.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        for t in self._threads:
            t.start()
        return self

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=3)
        self.conn.close()

    def __enter__(self) -> GroundStation:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def send(self, msg: mav.MAVLink_message) -> None:
        with self._send_lock:
            self.conn.mav.send(msg)

    def _beat(self) -> None:
        while not self._stop.wait(1.0 / self.heartbeat_hz):
            if self.heartbeats_enabled.is_set():
                self.send(
                    self.conn.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                )

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except OSError:
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            with self._cond:
                self._latest[kind] = msg
                self._queues[kind].append(msg)
                if kind == "STATUSTEXT":
                    self.statustexts.append(msg.text)
                self._cond.notify_all()

    # ------------------------------------------------------------------ waiting
    def latest(self, kind: str) -> mav.MAVLink_message | None:
        with self._cond:
            return self._latest.get(kind)

    def drain(self, kind: str) -> list[mav.MAVLink_message]:
        with self._cond:
            out = list(self._queues[kind])
            self._queues[kind].clear()
            return out

    def wait_msg(
        self, kind: str, pred: Callable[[mav.MAVLink_message], bool] = lambda m: True, timeout: float = 10.0
    ) -> mav.MAVLink_message:
        """The next queued message of a type matching pred (older ones are consumed)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                q = self._queues[kind]
                while q:
                    m = q.popleft()
                    if pred(m):
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    raise GcsTimeoutError(f"no {kind} within {timeout:.0f} s")
                self._cond.wait(left)

    def wait_until(self, pred: Callable[[], bool], timeout: float, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise GcsTimeoutError(f"{what} not met within {timeout:.0f} s")
                self._cond.wait(min(left, 0.2))

    def wait_statustext(self, fragment: str, timeout: float = 10.0) -> str:
        self.wait_until(
            lambda: any(fragment in t for t in self.statustexts), timeout, f"STATUSTEXT {fragment!r}"
        )
        return next(t for t in self.statustexts if fragment in t)

    # ------------------------------------------------------------------ vehicle state
    @property
    def heartbeat(self) -> mav.MAVLink_message | None:
        return self.latest("HEARTBEAT")

    @property
    def armed(self) -> bool:
        hb = self.heartbeat
        return bool(hb and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        hb = self.heartbeat
        return CopterMode(hb.custom_mode).name if hb is not None else ""

    @property
    def relative_alt_m(self) -> float:
        m = self.latest("GLOBAL_POSITION_INT")
        return m.relative_alt / 1000.0 if m is not None else float("nan")

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Heartbeat seen and pre-arm checks passing (SYS_STATUS PREARM_CHECK healthy)."""

        def ready() -> bool:
            s = self._latest.get("SYS_STATUS")
            return s is not None and bool(s.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)

        self.wait_until(ready, timeout, "pre-arm checks passing")

    def wait_disarmed(self, timeout: float) -> None:
        self.wait_until(
            lambda: self._latest.get("HEARTBEAT") is not None and not self.armed, timeout, "disarmed"
        )

    # ------------------------------------------------------------------ commands
    def command(
        self,
        command: int,
        *params: float,
        timeout: float = 3.0,
        retries: int = 3,
        use_int: bool = False,
        frame: int = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    ) -> int:
        """Send COMMAND_LONG (or COMMAND_INT), retrying until its COMMAND_ACK; the result."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            if use_int:
                msg = self.conn.mav.command_int_encode(
                    self.target_system,
                    self.target_component,
                    frame,
                    command,
                    0,
                    0,
                    *p[:4],
                    int(p[4]),
                    int(p[5]),
                    p[6],
                )
            else:
                msg = self.conn.mav.command_long_encode(
                    self.target_system, self.target_component, command, attempt, *p
                )
            self.send(msg)
            try:
                return self.wait_msg("COMMAND_ACK", lambda m: m.command == command, timeout).result
            except GcsTimeoutError:
                continue
        raise GcsTimeoutError(f"no COMMAND_ACK for command {command}")

    def set_mode(self, mode: str | int | CopterMode) -> int:
        number = CopterMode[mode].value if isinstance(mode, str) else int(mode)
        return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    def arm(self, force: bool = False) -> int:
        return self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)

    def disarm(self, force: bool = False) -> int:
        return self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def takeoff(self, alt_m: float) -> int:
        return self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)

    def set_param(self, name: str, value: float, timeout: float = 3.0) -> float:
        """PARAM_SET; the value the vehicle reports back."""
        for _ in range(3):
            self.send(
                self.conn.mav.param_set_encode(
                    self.target_system, self.target_component, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32
                )
            )
            try:
                return self.wait_msg("PARAM_VALUE", lambda m: m.param_id == name, timeout).param_value
            except GcsTimeoutError:
                continue
        raise GcsTimeoutError(f"no PARAM_VALUE for {name}")

    # ------------------------------------------------------------------ missions
    def upload(
        self,
        items: Iterable[MissionItem],
        mission_type: int = mav.MAV_MISSION_TYPE_MISSION,
        timeout: float = 60.0,
        retry_s: float = 0.5,
        legacy: bool = False,
    ) -> int:
        """Upload with retries (resend COUNT until the first request, resend the item whose
        request was answered if nothing follows); the final MISSION_ACK type."""
        items = list(items)
        deadline = time.monotonic() + timeout
        self.drain("MISSION_REQUEST_INT")
        self.drain("MISSION_REQUEST")
        self.drain("MISSION_ACK")
        count_msg = self.conn.mav.mission_count_encode(
            self.target_system, self.target_component, len(items), mission_type
        )
        last_sent: mav.MAVLink_message = count_msg
        self.send(count_msg)
        while time.monotonic() < deadline:
            try:
                msg = self._next_mission_msg(retry_s)
            except GcsTimeoutError:
                self.send(last_sent)  # our message or its answer was lost: say it again
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.mission_type == mission_type:
                    return msg.type
                continue
            if msg.mission_type != mission_type or not 0 <= msg.seq < len(items):
                continue
            it = items[msg.seq]
            if legacy or msg.get_type() == "MISSION_REQUEST":
                last_sent = self.conn.mav.mission_item_encode(
                    self.target_system,
                    self.target_component,
                    msg.seq,
                    it.frame,
                    it.command,
                    it.current,
                    it.autocontinue,
                    it.param1,
                    it.param2,
                    it.param3,
                    it.param4,
                    it.x * 1e-7,
                    it.y * 1e-7,
                    it.z,
                    mission_type,
                )
            else:
                last_sent = self.conn.mav.mission_item_int_encode(
                    self.target_system,
                    self.target_component,
                    msg.seq,
                    it.frame,
                    it.command,
                    it.current,
                    it.autocontinue,
                    it.param1,
                    it.param2,
                    it.param3,
                    it.param4,
                    it.x,
                    it.y,
                    it.z,
                    mission_type,
                )
            self.send(last_sent)
        raise GcsTimeoutError(f"mission upload of {len(items)} items did not finish in {timeout:.0f} s")

    def _next_mission_msg(self, timeout: float) -> mav.MAVLink_message:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for kind in ("MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    if self._queues[kind]:
                        return self._queues[kind].popleft()
                left = deadline - time.monotonic()
                if left <= 0:
                    raise GcsTimeoutError("no mission protocol message")
                self._cond.wait(left)

    def download(
        self, mission_type: int = mav.MAV_MISSION_TYPE_MISSION, timeout: float = 20.0
    ) -> list[MissionItem]:
        deadline = time.monotonic() + timeout
        self.drain("MISSION_COUNT")
        self.drain("MISSION_ITEM_INT")
        ts, tc = self.target_system, self.target_component
        count = None
        while count is None and time.monotonic() < deadline:
            self.send(self.conn.mav.mission_request_list_encode(ts, tc, mission_type))
            try:
                count = self.wait_msg("MISSION_COUNT", lambda m: m.mission_type == mission_type, 1.0).count
            except GcsTimeoutError:
                continue
        items: list[MissionItem] = []
        while count is not None and len(items) < count and time.monotonic() < deadline:
            seq = len(items)
            self.send(self.conn.mav.mission_request_int_encode(ts, tc, seq, mission_type))
            try:
                m = self.wait_msg(
                    "MISSION_ITEM_INT", lambda m, s=seq: m.seq == s and m.mission_type == mission_type, 1.0
                )
            except GcsTimeoutError:
                continue
            items.append(
                MissionItem(
                    m.seq,
                    m.frame,
                    m.command,
                    m.current,
                    m.autocontinue,
                    m.param1,
                    m.param2,
                    m.param3,
                    m.param4,
                    m.x,
                    m.y,
                    m.z,
                    m.mission_type,
                )
            )
        if count is None or len(items) < count:
            raise GcsTimeoutError("mission download did not finish")
        self.send(self.conn.mav.mission_ack_encode(ts, tc, mav.MAV_MISSION_ACCEPTED, mission_type))
        return items


def mission_item(
    seq: int,
    command: int,
    lat_deg: float = 0.0,
    lon_deg: float = 0.0,
    alt_m: float = 0.0,
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    frame: int = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mission_type: int = mav.MAV_MISSION_TYPE_MISSION,
) -> MissionItem:
    """A MISSION_ITEM_INT-style item (altitude relative to home by default)."""
    return MissionItem(
        seq,
        frame,
        command,
        1 if seq == 0 else 0,
        1,
        *params,
        round(lat_deg * 1e7),
        round(lon_deg * 1e7),
        alt_m,
        mission_type,
    )
