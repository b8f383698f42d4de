"""ArduCopter flight modes (custom_mode numbers in HEARTBEAT and DO_SET_MODE)."""

from __future__ import annotations

import enum


class CopterMode(enum.IntEnum):
    STABILIZE = 0
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    BRAKE = 17


#: modes that need a position estimate to be entered
NEEDS_POSITION = frozenset(
    {CopterMode.AUTO, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL, CopterMode.BRAKE}
)
#: modes the vehicle may be armed in (ArduCopter refuses AUTO, RTL, LAND and BRAKE)
ARMABLE = frozenset({CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LOITER})
#: modes in which the autopilot flies by itself (MAV_MODE_FLAG_AUTO/GUIDED in HEARTBEAT)
AUTONOMOUS = frozenset(
    {CopterMode.AUTO, CopterMode.GUIDED, CopterMode.RTL, CopterMode.LAND, CopterMode.BRAKE}
)
