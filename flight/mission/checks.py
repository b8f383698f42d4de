"""Safety checks of a mission against the structure and its geofence, for any plan (ours or
one edited in QGroundControl): every waypoint and every segment between waypoints keeps the
minimum clearance from the structure, and the whole path stays inside the fence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path as MplPath
from pymavlink.dialects.v20 import common as mavlink

from flight.geo import geodetic_to_enu
from flight.mission.items import FRAME_GLOBAL_RELATIVE_ALT, GLOBAL_FRAMES, MissionItem, PlanBundle
from flight.planner.geometry import StructureGeometry
from flight.structure import Structure

FENCE_SAMPLE_M = 0.5


@dataclass
class PathPoint:
    p_enu: np.ndarray  # (3,) m
    item: int  # index in the mission (-1: home)
    label: str


def flight_path(bundle: PlanBundle, structure: Structure) -> list[PathPoint]:
    """The points the vehicle flies through, in order: home, take-off, waypoints, landing."""
    anchor = structure.anchor
    home = geodetic_to_enu(np.array([bundle.home]), anchor)[0]
    pts = [PathPoint(home, -1, "home")]
    here = home.copy()
    for i, it in enumerate(bundle.items):
        label = f"item {i} {it.name}"
        if it.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            z = (
                home[2] + it.z
                if it.frame in (FRAME_GLOBAL_RELATIVE_ALT, 6)
                else float(geodetic_to_enu(np.array([[bundle.home[0], bundle.home[1], it.z]]), anchor)[0][2])
            )
            here = np.array([here[0], here[1], z])
            pts.append(PathPoint(here.copy(), i, label))
        elif it.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            pts.append(PathPoint(np.array([home[0], home[1], here[2]]), i, label))
            pts.append(PathPoint(home.copy(), i, label + " (touchdown)"))
            here = home.copy()
        elif it.command == mavlink.MAV_CMD_NAV_LAND:
            xy = here[:2]
            if it.has_position:
                xy = _enu(it, bundle.home[2], anchor)[:2]
            pts.append(PathPoint(np.array([xy[0], xy[1], here[2]]), i, label))
            ground = np.array([xy[0], xy[1], float(structure.floor_z(xy[None])[0])])
            pts.append(PathPoint(ground, i, label + " (touchdown)"))
            here = ground
        elif it.has_position:
            here = _enu(it, bundle.home[2], anchor)
            pts.append(PathPoint(here.copy(), i, label))
    return pts


def _enu(it: MissionItem, home_amsl_m: float, anchor) -> np.ndarray:
    """World point of a positioned item (relative altitudes are above home)."""
    if it.frame in (FRAME_GLOBAL_RELATIVE_ALT, 6, 10, 11):  # relative (terrain frames: no terrain model)
        return geodetic_to_enu(np.array([[it.x, it.y, home_amsl_m + it.z]]), anchor)[0]
    if it.frame in GLOBAL_FRAMES:
        return geodetic_to_enu(np.array([[it.x, it.y, it.z]]), anchor)[0]
    raise ValueError(f"{it.name}: frame {it.frame} is not a global frame")


def clearance_problems(
    path: list[PathPoint],
    structure: Structure,
    min_clearance_m: float,
    geometry: StructureGeometry | None = None,
) -> tuple[list[str], float]:
    """Waypoints and segments closer than `min_clearance_m` to the structure (or inside it)."""
    g = geometry or StructureGeometry(structure)
    p = np.array([q.p_enu for q in path])
    out = []
    wp = g.clearance(p)
    for k in np.flatnonzero(wp < min_clearance_m):
        where = "inside the structure" if wp[k] < 0 else f"{wp[k]:.2f} m from the structure"
        out.append(f"{path[k].label} at {np.round(p[k], 2).tolist()} is {where}")
    seg = g.segment_min_clearance(p[:-1], p[1:], refine_below=min_clearance_m) if len(p) > 1 else np.zeros(0)
    for k in np.flatnonzero(seg < min_clearance_m):
        if wp[k] < min_clearance_m or wp[k + 1] < min_clearance_m:
            continue  # already reported at its end
        what = "passes through the structure" if seg[k] < 0 else f"comes within {max(seg[k], 0):.2f} m of it"
        out.append(f"segment {path[k].label} -> {path[k + 1].label} {what}")
    worst = float(min(wp.min(), seg.min() if len(seg) else np.inf))
    return out, worst


def fence_problems(
    path: list[PathPoint], bundle: PlanBundle, structure: Structure, ceiling_m: float | None = None
) -> list[str]:
    """Points of the path outside an inclusion fence, inside an exclusion fence, or above the ceiling."""
    anchor = structure.anchor
    p = np.array([q.p_enu for q in path])
    home = p[0]
    # dense samples so segments that leave the fence between waypoints are caught
    samples, owner = [], []
    for k in range(len(p) - 1):
        n = max(1, int(np.ceil(np.linalg.norm(p[k + 1] - p[k]) / FENCE_SAMPLE_M)))
        t = np.linspace(0.0, 1.0, n + 1)[:-1]
        samples.append(p[k] + (p[k + 1] - p[k]) * t[:, None])
        owner.extend([k] * len(t))
    samples.append(p[-1:])
    owner.append(len(p) - 1)
    s = np.vstack(samples)
    owner_a = np.asarray(owner)
    out = []

    def report(mask: np.ndarray, what: str) -> None:
        for k in sorted(set(owner_a[mask].tolist()))[:5]:
            out.append(f"{path[k].label} at {np.round(p[k], 1).tolist()}: {what}")

    for j, poly in enumerate(bundle.fence_polygons):
        v = np.array([[lat, lon, anchor.alt_m] for lat, lon in poly.vertices])
        xy = geodetic_to_enu(v, anchor)[:, :2]
        inside = MplPath(xy).contains_points(s[:, :2])
        if poly.inclusion:
            report(~inside, f"outside inclusion fence {j}")
        else:
            report(inside, f"inside exclusion fence {j}")
    for j, c in enumerate(bundle.fence_circles):
        centre = geodetic_to_enu(np.array([[c.center[0], c.center[1], anchor.alt_m]]), anchor)[0, :2]
        d = np.linalg.norm(s[:, :2] - centre, axis=1)
        report(
            d > c.radius_m if c.inclusion else d < c.radius_m,
            f"{'outside' if c.inclusion else 'inside'} fence circle {j}",
        )
    if ceiling_m is not None:
        report(s[:, 2] - home[2] > ceiling_m + 1e-6, f"above the fence ceiling {ceiling_m:.1f} m")
    return out
