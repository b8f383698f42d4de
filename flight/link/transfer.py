"""The ground side of the MAVLink mission protocol: upload, download (read-back), clear, for
missions, geofences and rally points (mission_type), with retries on a lossy link.

Upload: MISSION_COUNT, then answer each MISSION_REQUEST_INT (or legacy MISSION_REQUEST) with
the requested item until MISSION_ACK. On silence the last message is sent again (COUNT until
the first request, then the last requested item), up to `max_retries` times in a row. An error
ACK is a rejection of the last item sent and names it. The result is then read back and
compared item by item, so a completed upload is also a verified one.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from flight.link.connection import VehicleLink
from flight.link.errors import LinkLostError, MissionRejectedError, MissionTransferError
from flight.mission.items import GLOBAL_FRAMES, MissionItem, command_name
from flight.mission.mavlink_items import from_int_fields, to_int_fields

TYPE_NAMES = {
    mav.MAV_MISSION_TYPE_MISSION: "mission",
    mav.MAV_MISSION_TYPE_FENCE: "fence",
    mav.MAV_MISSION_TYPE_RALLY: "rally points",
}
RESULT_NAMES = {
    v: k.removeprefix("MAV_MISSION_")
    for k, v in vars(mav).items()
    if k.startswith("MAV_MISSION_") and not k.startswith("MAV_MISSION_TYPE") and isinstance(v, int)
}
# Frames that mean the same on ArduPilot/PX4 (the _INT variants are deprecated aliases).
_FRAME_ALIAS = {5: 0, 6: 3, 11: 10}
# ArduPilot packs some parameters into integers when it stores a mission.
_STORED_LOSSY_ABS = {
    mav.MAV_CMD_CONDITION_YAW: 1.0,
    mav.MAV_CMD_NAV_WAYPOINT: 1.0,
    mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: 1.0,
    mav.MAV_CMD_DO_MOUNT_CONTROL: 1.0,
}

Progress = Callable[[int, int], None]
DOWNLOAD_WINDOW = 8  # item requests in flight during a read-back


def _send_item(link: VehicleLink, seq: int, item: MissionItem, mission_type: int, as_int: bool) -> None:
    f = to_int_fields(item)
    if as_int:
        link.mav.mission_item_int_send(
            link.target_system,
            link.target_component,
            seq,
            f["frame"],
            f["command"],
            1 if seq == 0 else 0,
            f["autocontinue"],
            f["param1"],
            f["param2"],
            f["param3"],
            f["param4"],
            f["x"],
            f["y"],
            f["z"],
            mission_type,
        )
    else:
        x = item.x if math.isfinite(item.x) else 0.0
        y = item.y if math.isfinite(item.y) else 0.0
        link.mav.mission_item_send(
            link.target_system,
            link.target_component,
            seq,
            f["frame"],
            f["command"],
            1 if seq == 0 else 0,
            f["autocontinue"],
            f["param1"],
            f["param2"],
            f["param3"],
            f["param4"],
            x,
            y,
            f["z"],
            mission_type,
        )


def _for_type(mission_type: int) -> Callable[[object], bool]:
    return lambda m: getattr(m, "mission_type", 0) == mission_type


def upload(
    link: VehicleLink,
    items: list[MissionItem],
    mission_type: int = mav.MAV_MISSION_TYPE_MISSION,
    progress: Progress | None = None,
) -> None:
    """Upload a list (item 0 first). Raises MissionRejectedError (the vehicle refused an item) or
    MissionTransferError / LinkLostError (the transfer stalled); the vehicle then keeps its old list
    or, on ArduPilot, possibly a partial one (callers clear it; see `safe_upload`)."""
    what = f"upload of the {TYPE_NAMES.get(mission_type, mission_type)}"
    n = len(items)
    cfg = link.cfg
    link.mav.mission_count_send(link.target_system, link.target_component, n, mission_type)
    last_seq: int | None = None
    as_int = True
    silent = 0
    sent_last = False
    types = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
    while True:
        msg = link.wait_for(types, cfg.item_timeout_s, _for_type(mission_type))
        if msg is None:
            silent += 1
            if silent > cfg.max_retries and sent_last:
                return  # every item went out and the final ACK got lost: the read-back decides
            if silent > cfg.max_retries:
                where = (
                    "before the first item was requested"
                    if last_seq is None
                    else f"after item {last_seq} of {n}"
                )
                raise LinkLostError(
                    f"{what}: no answer from the vehicle for {silent * cfg.item_timeout_s:.1f} s {where}"
                )
            if last_seq is None:
                link.mav.mission_count_send(link.target_system, link.target_component, n, mission_type)
            else:
                _send_item(link, last_seq, items[last_seq], mission_type, as_int)
            continue
        silent = 0
        kind = msg.get_type()
        if kind == "MISSION_ACK":
            if msg.type == mav.MAV_MISSION_ACCEPTED:
                if n == 0 or sent_last:
                    return
                continue  # a stale ACK of an earlier exchange
            result = RESULT_NAMES.get(msg.type, str(msg.type))
            if last_seq is None:
                raise MissionRejectedError(what, f"the vehicle refused the list of {n} items ({result})")
            it = items[last_seq]
            raise MissionRejectedError(
                what, f"the vehicle rejected item {last_seq} of {n}, {it.describe()} ({result})", seq=last_seq
            )
        seq = int(msg.seq)
        if not 0 <= seq < n:
            raise MissionTransferError(what, f"the vehicle asked for item {seq}, the list has {n}")
        as_int = kind == "MISSION_REQUEST_INT"
        _send_item(link, seq, items[seq], mission_type, as_int)
        last_seq = seq
        sent_last = sent_last or seq == n - 1
        if progress is not None:
            progress(seq + 1, n)


def download(
    link: VehicleLink, mission_type: int = mav.MAV_MISSION_TYPE_MISSION, progress: Progress | None = None
) -> list[MissionItem]:
    """Read a list back from the vehicle (MISSION_REQUEST_LIST, then each item)."""
    what = f"read-back of the {TYPE_NAMES.get(mission_type, mission_type)}"
    cfg = link.cfg
    count = None
    for _ in range(cfg.max_retries + 1):
        link.mav.mission_request_list_send(link.target_system, link.target_component, mission_type)
        msg = link.wait_for(("MISSION_COUNT",), cfg.item_timeout_s, _for_type(mission_type))
        if msg is not None:
            count = int(msg.count)
            break
    if count is None:
        raise LinkLostError(f"{what}: no MISSION_COUNT after {cfg.max_retries + 1} requests")
    got: dict[int, MissionItem] = {}
    asked: dict[int, float] = {}
    silent = 0
    while len(got) < count:
        now = time.monotonic()
        window = [q for q in range(count) if q not in got][:DOWNLOAD_WINDOW]
        for q in window:  # several requests in flight: the vehicle answers each on its own
            if now - asked.get(q, -math.inf) >= cfg.item_timeout_s:
                link.mav.mission_request_int_send(link.target_system, link.target_component, q, mission_type)
                asked[q] = now
        msg = link.wait_for(
            ("MISSION_ITEM_INT", "MISSION_ACK"),
            cfg.item_timeout_s,
            lambda m: _for_type(mission_type)(m) and (m.get_type() == "MISSION_ACK" or 0 <= m.seq < count),
        )
        if msg is None:
            silent += 1
            if silent > cfg.max_retries:
                raise LinkLostError(
                    f"{what}: no answer for item {window[0]} of {count} after {cfg.max_retries + 1} requests"
                )
            continue
        silent = 0
        if msg.get_type() == "MISSION_ACK":
            first = window[0] if window else count
            raise MissionTransferError(
                what,
                f"the vehicle aborted at item {first} of {count} ({RESULT_NAMES.get(msg.type, msg.type)})",
                seq=first,
            )
        if msg.seq not in got:
            got[msg.seq] = from_int_fields(msg)
            if progress is not None:
                progress(len(got), count)
    out = [got[q] for q in range(count)]
    link.mav.mission_ack_send(
        link.target_system, link.target_component, mav.MAV_MISSION_ACCEPTED, mission_type
    )
    return out


def clear(link: VehicleLink, mission_type: int = mav.MAV_MISSION_TYPE_MISSION) -> bool:
    """MISSION_CLEAR_ALL; True when the vehicle acknowledged it."""
    for _ in range(link.cfg.max_retries + 1):
        link.mav.mission_clear_all_send(link.target_system, link.target_component, mission_type)
        msg = link.wait_for(("MISSION_ACK",), link.cfg.item_timeout_s, _for_type(mission_type))
        if msg is not None:
            return msg.type == mav.MAV_MISSION_ACCEPTED
    return False


def _close(a: float, b: float, abs_tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return (math.isnan(a) or a == 0.0) and (math.isnan(b) or b == 0.0)
    return abs(a - b) <= abs_tol + 1e-4 * max(abs(a), abs(b))


def differences(sent: list[MissionItem], got: list[MissionItem], skip_first: bool) -> list[str]:
    """Where a read-back list differs from what was sent (ArduPilot's storage rounding allowed)."""
    if len(sent) != len(got):
        return [f"the vehicle holds {len(got)} items, {len(sent)} were sent"]
    out = []
    for seq, (a, b) in enumerate(zip(sent, got, strict=True)):
        if skip_first and seq == 0:
            continue
        fa, fb = to_int_fields(a), to_int_fields(b)
        if fa["command"] != fb["command"] or _FRAME_ALIAS.get(fa["frame"], fa["frame"]) != _FRAME_ALIAS.get(
            fb["frame"], fb["frame"]
        ):
            out.append(
                f"item {seq}: sent {command_name(a.command)} frame {a.frame}, "
                f"vehicle has {command_name(b.command)} frame {b.frame}"
            )
            continue
        lossy = _STORED_LOSSY_ABS.get(a.command, 0.0)
        bad = [k for k in ("param1", "param2", "param3", "param4") if not _close(fa[k], fb[k], lossy)]
        if a.frame in GLOBAL_FRAMES:
            if abs(fa["x"] - fb["x"]) > 1 or abs(fa["y"] - fb["y"]) > 1:
                bad.append("position")
        elif fa["x"] != fb["x"] or fa["y"] != fb["y"]:
            bad.append("x/y")
        if not _close(fa["z"], fb["z"], 0.011):
            bad.append("z")
        if bad:
            out.append(f"item {seq} ({command_name(a.command)}): {', '.join(bad)} differ")
    return out


def upload_verified(
    link: VehicleLink, items: list[MissionItem], mission_type: int, progress: Progress | None = None
) -> float:
    """Upload, read back and compare; on any failure clear the list on the vehicle (so nothing
    half-uploaded can be flown) and raise. Returns the seconds it took."""
    t0 = time.monotonic()
    what = f"upload of the {TYPE_NAMES.get(mission_type, mission_type)}"
    try:
        upload(link, items, mission_type, progress)
        got = download(link, mission_type)
    except Exception:
        with contextlib.suppress(Exception):  # the link may be gone; the original error is what matters
            clear(link, mission_type)
        raise
    diffs = differences(
        items, got, skip_first=mission_type == mav.MAV_MISSION_TYPE_MISSION and link.state.is_ardupilot
    )
    if diffs:
        clear(link, mission_type)
        raise MissionTransferError(what, "read-back does not match: " + "; ".join(diffs[:5]))
    return time.monotonic() - t0
