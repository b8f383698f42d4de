"""MAVLink mission items (the MISSION_ITEM fields, positions in degrees) and the plan bundle
they travel in: mission, geofence and rally points of one sortie, with the planned home.

`MissionItem` is firmware-neutral. On the wire (flight/mission/mavlink_items.py) positions
become int32 degrees x 1e7; in QGroundControl's .plan and in .waypoints they stay floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

CMD = mavlink  # MAV_CMD_* constants
FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL  # 0: AMSL altitude
FRAME_MISSION = mavlink.MAV_FRAME_MISSION  # 2: no position
FRAME_GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT  # 3: altitude above home
GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}
LOCAL_FRAMES = {1, 4, 7, 8, 9}

NAV_COMMANDS_WITH_POSITION = {
    mavlink.MAV_CMD_NAV_WAYPOINT,
    mavlink.MAV_CMD_NAV_LOITER_UNLIM,
    mavlink.MAV_CMD_NAV_LOITER_TURNS,
    mavlink.MAV_CMD_NAV_LOITER_TIME,
    mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_TAKEOFF,
    mavlink.MAV_CMD_NAV_LOITER_TO_ALT,
    mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT,
}

CMD_NAMES = {
    v: k.removeprefix("MAV_CMD_")
    for k, v in vars(mavlink).items()
    if k.startswith("MAV_CMD_") and isinstance(v, int)
}


def command_name(cmd: int) -> str:
    return CMD_NAMES.get(int(cmd), f"MAV_CMD {cmd}")


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM: param1-4, then x/y/z (latitude, longitude in degrees and altitude in
    metres for global frames; param5-7 otherwise). NaN means 'unset' (QGC writes null)."""

    command: int
    frame: int = FRAME_MISSION
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True

    @property
    def params(self) -> tuple[float, float, float, float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z)

    @property
    def name(self) -> str:
        return command_name(self.command)

    @property
    def has_position(self) -> bool:
        return (
            self.command in NAV_COMMANDS_WITH_POSITION
            and self.frame in GLOBAL_FRAMES
            and not (self.x == 0.0 and self.y == 0.0)
            and math.isfinite(self.x)
            and math.isfinite(self.y)
        )

    def describe(self) -> str:
        if self.has_position:
            return f"{self.name} at {self.x:.7f}, {self.y:.7f}, {self.z:.2f} m"
        return f"{self.name} ({', '.join(f'{p:g}' for p in self.params[:4])})"


@dataclass
class FencePolygon:
    vertices: list[tuple[float, float]]  # (lat_deg, lon_deg)
    inclusion: bool = True


@dataclass
class FenceCircle:
    center: tuple[float, float]  # (lat_deg, lon_deg)
    radius_m: float
    inclusion: bool = True


@dataclass
class PlanBundle:
    """What one .plan holds: the mission of one sortie, the geofence and the rally points."""

    items: list[MissionItem]
    home: tuple[float, float, float]  # lat_deg, lon_deg, AMSL m (plannedHomePosition)
    fence_polygons: list[FencePolygon] = field(default_factory=list)
    fence_circles: list[FenceCircle] = field(default_factory=list)
    rally_points: list[tuple[float, float, float]] = field(default_factory=list)  # lat, lon, alt above home
    firmware_type: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    vehicle_type: int = mavlink.MAV_TYPE_QUADROTOR
    cruise_speed_m_s: float = 15.0
    hover_speed_m_s: float = 5.0
    ground_station: str = "bridgescan"
    extra: dict = field(default_factory=dict)  # bridgescan's own section (sorties, structure, summary)

    def fence_items(self) -> list[MissionItem]:
        """The geofence as MAV_MISSION_TYPE_FENCE items (ArduPilot and PX4 layout)."""
        out: list[MissionItem] = []
        for poly in self.fence_polygons:
            cmd = (
                mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                if poly.inclusion
                else mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
            )
            for lat, lon in poly.vertices:
                out.append(
                    MissionItem(cmd, FRAME_GLOBAL, float(len(poly.vertices)), 0.0, 0.0, 0.0, lat, lon, 0.0)
                )
        for c in self.fence_circles:
            cmd = (
                mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
                if c.inclusion
                else mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
            )
            out.append(
                MissionItem(cmd, FRAME_GLOBAL, c.radius_m, 0.0, 0.0, 0.0, c.center[0], c.center[1], 0.0)
            )
        return out

    def rally_items(self) -> list[MissionItem]:
        return [
            MissionItem(
                mavlink.MAV_CMD_NAV_RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, 0.0, 0.0, 0.0, 0.0, lat, lon, alt
            )
            for lat, lon, alt in self.rally_points
        ]

    def shifted(self, dlat_deg: float, dlon_deg: float) -> PlanBundle:
        """The same plan moved by a small latitude/longitude offset (positions, fence, rally points)."""
        from dataclasses import replace

        items = [
            replace(it, x=it.x + dlat_deg, y=it.y + dlon_deg)
            if it.frame in GLOBAL_FRAMES and not (it.x == 0.0 and it.y == 0.0)
            else it
            for it in self.items
        ]
        return replace(
            self,
            items=items,
            home=(self.home[0] + dlat_deg, self.home[1] + dlon_deg, self.home[2]),
            fence_polygons=[
                FencePolygon([(a + dlat_deg, b + dlon_deg) for a, b in p.vertices], p.inclusion)
                for p in self.fence_polygons
            ],
            fence_circles=[
                FenceCircle((c.center[0] + dlat_deg, c.center[1] + dlon_deg), c.radius_m, c.inclusion)
                for c in self.fence_circles
            ],
            rally_points=[(a + dlat_deg, b + dlon_deg, z) for a, b, z in self.rally_points],
        )

    def home_item(self) -> MissionItem:
        """ArduPilot's mission item 0 (home, AMSL)."""
        lat, lon, alt = self.home
        return MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, FRAME_GLOBAL, 0.0, 0.0, 0.0, 0.0, lat, lon, alt)
