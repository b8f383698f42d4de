"""Mission items (MAVLink MISSION_ITEM_INT fields) and the vehicle's stored plans: the
mission, the geofence and the rally points, each a list by `mission_type`.

As in ArduPilot, item 0 of the mission is the home position: whatever is uploaded there is
kept for download with home's coordinates, and AUTO starts at item 1.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mav


class MissionType(enum.IntEnum):
    MISSION = mav.MAV_MISSION_TYPE_MISSION
    FENCE = mav.MAV_MISSION_TYPE_FENCE
    RALLY = mav.MAV_MISSION_TYPE_RALLY


NAV_COMMANDS = frozenset(
    {
        mav.MAV_CMD_NAV_WAYPOINT,
        mav.MAV_CMD_NAV_SPLINE_WAYPOINT,
        mav.MAV_CMD_NAV_LOITER_UNLIM,
        mav.MAV_CMD_NAV_LOITER_TIME,
        mav.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mav.MAV_CMD_NAV_LAND,
        mav.MAV_CMD_NAV_TAKEOFF,
        mav.MAV_CMD_NAV_DELAY,
    }
)
DO_COMMANDS = frozenset(
    {
        mav.MAV_CMD_DO_JUMP,
        mav.MAV_CMD_DO_CHANGE_SPEED,
        mav.MAV_CMD_DO_SET_ROI_LOCATION,
        mav.MAV_CMD_DO_SET_ROI_NONE,
        mav.MAV_CMD_DO_SET_ROI,
        mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
        mav.MAV_CMD_DO_MOUNT_CONTROL,
        mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
        mav.MAV_CMD_DO_SET_HOME,
    }
)
CONDITION_COMMANDS = frozenset({mav.MAV_CMD_CONDITION_YAW, mav.MAV_CMD_CONDITION_DELAY})
MISSION_COMMANDS = NAV_COMMANDS | DO_COMMANDS | CONDITION_COMMANDS
FENCE_COMMANDS = frozenset(
    {
        mav.MAV_CMD_NAV_FENCE_RETURN_POINT,
        mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    }
)
RALLY_COMMANDS = frozenset({mav.MAV_CMD_NAV_RALLY_POINT})
ALLOWED_COMMANDS = {
    MissionType.MISSION: MISSION_COMMANDS,
    MissionType.FENCE: FENCE_COMMANDS,
    MissionType.RALLY: RALLY_COMMANDS,
}

GLOBAL_FRAMES = frozenset(
    {
        mav.MAV_FRAME_GLOBAL,
        mav.MAV_FRAME_GLOBAL_INT,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
RELATIVE_FRAMES = frozenset(
    {
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,  # no terrain model: relative to home
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
SUPPORTED_FRAMES = GLOBAL_FRAMES | {mav.MAV_FRAME_MISSION}
MAX_ITEMS = 700  # ArduPilot's limit on a 2 MB board is similar


@dataclass(frozen=True)
class MissionItem:
    """One item as in MISSION_ITEM_INT: x, y are degE7 in global frames."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MissionType.MISSION

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    @property
    def has_location(self) -> bool:
        return self.x != 0 or self.y != 0

    @property
    def relative_alt(self) -> bool:
        return self.frame in RELATIVE_FRAMES

    def with_seq(self, seq: int) -> MissionItem:
        return replace(self, seq=seq)


class MissionValidationError(ValueError):
    def __init__(self, result: int, message: str):
        super().__init__(message)
        self.result = result  # MAV_MISSION_RESULT


def validate_item(item: MissionItem, mission_type: MissionType) -> None:
    """Raise MissionValidationError with the MAV_MISSION_RESULT for an unusable item."""
    if item.command not in ALLOWED_COMMANDS[mission_type]:
        raise MissionValidationError(
            mav.MAV_MISSION_UNSUPPORTED, f"item {item.seq}: command {item.command} not supported"
        )
    if item.frame not in SUPPORTED_FRAMES:
        raise MissionValidationError(
            mav.MAV_MISSION_UNSUPPORTED_FRAME, f"item {item.seq}: frame {item.frame} not supported"
        )
    for i, p in enumerate((item.param1, item.param2, item.param3, item.param4), start=1):
        if math.isinf(p):
            raise MissionValidationError(
                getattr(mav, f"MAV_MISSION_INVALID_PARAM{i}"), f"item {item.seq}: param{i} is infinite"
            )
    if not math.isfinite(item.z):
        raise MissionValidationError(mav.MAV_MISSION_INVALID_PARAM7, f"item {item.seq}: z is not finite")
    if item.frame in GLOBAL_FRAMES and item.has_location:
        if not -90e7 <= item.x <= 90e7:
            raise MissionValidationError(
                mav.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: latitude out of range"
            )
        if not -180e7 <= item.y <= 180e7:
            raise MissionValidationError(
                mav.MAV_MISSION_INVALID_PARAM6_Y, f"item {item.seq}: longitude out of range"
            )


class MissionStore:
    """The three plan lists. Replacing a list is atomic (a finished upload)."""

    def __init__(self) -> None:
        self._lists: dict[MissionType, list[MissionItem]] = {t: [] for t in MissionType}
        self.version = {t: 0 for t in MissionType}  # bumps on every change

    def items(self, mission_type: MissionType) -> list[MissionItem]:
        return self._lists[mission_type]

    def replace(self, mission_type: MissionType, items: list[MissionItem]) -> None:
        self._lists[mission_type] = [it.with_seq(i) for i, it in enumerate(items)]
        self.version[mission_type] += 1

    def clear(self, mission_type: MissionType) -> None:
        self.replace(mission_type, [])
