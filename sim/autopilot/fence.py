"""Geofence: maximum/minimum altitude and a circle around home (parameters), plus the
polygon and circle fences uploaded as mission_type FENCE (inclusion and exclusion)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from matplotlib.path import Path
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.mission import MissionItem
from sim.vehicle.geodesy import GeodeticOrigin

TYPE_ALT_MAX, TYPE_CIRCLE, TYPE_POLYGON, TYPE_ALT_MIN = 1, 2, 4, 8


class FenceError(ValueError):
    pass


@dataclass
class _Circle:
    centre_xy: np.ndarray
    radius_m: float
    inclusion: bool


@dataclass
class FenceGeometry:
    """Uploaded fence shapes in world ENU (m)."""

    polygons: list[tuple[Path, bool]] = field(default_factory=list)  # (outline, inclusion)
    circles: list[_Circle] = field(default_factory=list)
    return_point: np.ndarray | None = None

    @classmethod
    def from_items(cls, items: list[MissionItem], origin: GeodeticOrigin) -> FenceGeometry:
        """Build shapes from FENCE items; vertices of one polygon are consecutive items whose
        param1 gives the vertex count."""
        geo = cls()
        i = 0
        while i < len(items):
            it = items[i]
            xy = origin.to_world(it.lat_deg, it.lon_deg, origin.alt_m)[:2]
            if it.command in (
                mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
            ):
                n = round(it.param1)
                if n < 3 or i + n > len(items):
                    raise FenceError(f"fence item {i}: polygon needs {n} >= 3 vertices")
                verts = []
                for v in items[i : i + n]:
                    if v.command != it.command or round(v.param1) != n:
                        raise FenceError(f"fence item {v.seq}: inconsistent polygon vertex")
                    verts.append(origin.to_world(v.lat_deg, v.lon_deg, origin.alt_m)[:2])
                inclusion = it.command == mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
                geo.polygons.append((Path(np.array(verts)), inclusion))
                i += n
                continue
            if it.command in (mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mav.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
                if not it.param1 > 0:
                    raise FenceError(f"fence item {i}: circle radius {it.param1} must be positive")
                geo.circles.append(
                    _Circle(xy, float(it.param1), it.command == mav.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION)
                )
            elif it.command == mav.MAV_CMD_NAV_FENCE_RETURN_POINT:
                geo.return_point = xy
            i += 1
        return geo


@dataclass
class FenceLimits:
    enabled: bool
    fence_type: int
    alt_max_m: float
    alt_min_m: float
    radius_m: float


def fence_breaches(
    p_world: np.ndarray, home_world: np.ndarray, limits: FenceLimits, geometry: FenceGeometry
) -> list[str]:
    """Names of the fences the position violates (empty when inside or disabled)."""
    if not limits.enabled:
        return []
    out = []
    alt = float(p_world[2] - home_world[2])
    if limits.fence_type & TYPE_ALT_MAX and alt > limits.alt_max_m:
        out.append("altitude max")
    if limits.fence_type & TYPE_ALT_MIN and alt < limits.alt_min_m:
        out.append("altitude min")
    if limits.fence_type & TYPE_CIRCLE and math.hypot(*(p_world[:2] - home_world[:2])) > limits.radius_m:
        out.append("circle")
    if limits.fence_type & TYPE_POLYGON:
        xy = (float(p_world[0]), float(p_world[1]))
        for path, inclusion in geometry.polygons:
            if path.contains_point(xy) != inclusion:
                out.append("polygon inclusion" if inclusion else "polygon exclusion")
        for c in geometry.circles:
            inside = math.hypot(xy[0] - c.centre_xy[0], xy[1] - c.centre_xy[1]) <= c.radius_m
            if inside != c.inclusion:
                out.append("circle inclusion" if c.inclusion else "circle exclusion")
    return out
