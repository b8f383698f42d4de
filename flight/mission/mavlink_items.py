"""MissionItem <-> MAVLink MISSION_ITEM_INT.

Global frames carry latitude/longitude as int32 degrees x 1e7, local frames x/y as int32
metres x 1e4, and frames without a position (MAV_FRAME_MISSION) param5/param6 as plain int32;
z is always a float32, as are param1-4.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flight.mission.items import GLOBAL_FRAMES, LOCAL_FRAMES, MissionItem

INT32_MAX = 2**31 - 1


def _scale(frame: int) -> float:
    if frame in GLOBAL_FRAMES:
        return 1e7
    if frame in LOCAL_FRAMES:
        return 1e4
    return 1.0


def _to_int(v: float, scale: float, what: str) -> int:
    if not math.isfinite(v):
        return 0  # MISSION_ITEM_INT cannot carry NaN in x/y
    out = round(v * scale)
    if abs(out) > INT32_MAX:
        raise ValueError(f"{what} {v} does not fit MISSION_ITEM_INT")
    return out


def to_int_fields(item: MissionItem) -> dict:
    """The MISSION_ITEM_INT fields of an item (without seq, targets and mission_type)."""
    s = _scale(item.frame)
    return {
        "frame": int(item.frame),
        "command": int(item.command),
        "param1": float(np.float32(item.param1)),
        "param2": float(np.float32(item.param2)),
        "param3": float(np.float32(item.param3)),
        "param4": float(np.float32(item.param4)),
        "x": _to_int(item.x, s, "x"),
        "y": _to_int(item.y, s, "y"),
        "z": float(np.float32(item.z)),
        "autocontinue": 1 if item.autocontinue else 0,
    }


def from_int_fields(msg: object) -> MissionItem:
    """A MissionItem from a MISSION_ITEM_INT message (or anything with its fields)."""
    frame = int(msg.frame)  # type: ignore[attr-defined]
    s = _scale(frame)
    return MissionItem(
        command=int(msg.command),
        frame=frame,  # type: ignore[attr-defined]
        param1=float(msg.param1),
        param2=float(msg.param2),  # type: ignore[attr-defined]
        param3=float(msg.param3),
        param4=float(msg.param4),  # type: ignore[attr-defined]
        x=int(msg.x) / s,
        y=int(msg.y) / s,
        z=float(msg.z),  # type: ignore[attr-defined]
        autocontinue=bool(msg.autocontinue),  # type: ignore[attr-defined]
    )


def wire_equivalent(item: MissionItem) -> MissionItem:
    """The item as it comes back after a trip through MISSION_ITEM_INT."""
    f = to_int_fields(item)

    class _M:
        pass

    m = _M()
    for k, v in f.items():
        setattr(m, k, v)
    return from_int_fields(m)


def mission_item_int_messages(
    items: list[MissionItem],
    target_system: int,
    target_component: int,
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
) -> list[mavlink.MAVLink_mission_item_int_message]:
    """The MISSION_ITEM_INT messages of a list, numbered from 0."""
    out = []
    for seq, item in enumerate(items):
        f = to_int_fields(item)
        out.append(
            mavlink.MAVLink_mission_item_int_message(
                target_system,
                target_component,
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
        )
    return out


def same_on_wire(a: MissionItem, b: MissionItem) -> bool:
    """True when two items are identical as MISSION_ITEM_INT (NaN equals NaN)."""
    fa, fb = to_int_fields(a), to_int_fields(b)
    for k, va in fa.items():
        vb = fb[k]
        if isinstance(va, float) and math.isnan(va):
            if not (isinstance(vb, float) and math.isnan(vb)):
                return False
        elif va != vb:
            return False
    return True
