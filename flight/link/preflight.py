"""Preflight checks before a sortie is armed: link, GPS, battery, home, fence, and the plan's
geometry (every waypoint inside the fence and clear of the structure). Nothing is armed
unless all pass."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from flight.config import FlightConfig
from flight.geo import geodetic_to_enu
from flight.link.connection import VehicleLink
from flight.mission.checks import clearance_problems, fence_problems, flight_path
from flight.mission.items import PlanBundle
from flight.planner.geometry import StructureGeometry
from flight.structure import Structure

HOME_TOLERANCE_M = 3.0  # the vehicle's home must be this close to the plan's (horizontally)


@dataclass
class Check:
    name: str
    ok: bool
    detail: str


def wait_ready(link: VehicleLink, timeout_s: float, min_satellites: int) -> None:
    """Give the vehicle time for a GPS fix and a home position (pumping the link)."""
    end = time.monotonic() + timeout_s
    asked = -math.inf
    while time.monotonic() < end:
        s = link.state
        if s.gps_fix_type >= 3 and s.satellites >= min_satellites and s.home is not None:
            return
        if s.home is None and time.monotonic() - asked > 2.0:
            link.request_message("HOME_POSITION")
            asked = time.monotonic()
        link.pump(0.2)


def geometry_checks(
    bundle: PlanBundle,
    structure: Structure | None,
    config: FlightConfig,
    geometry: StructureGeometry | None = None,
) -> list[Check]:
    out = []
    if structure is None:
        return [
            Check(
                "clear of the structure",
                False,
                "no structure to check against (the plan has no bridgescan section; give --structure)",
            )
        ]
    path = flight_path(bundle, structure)
    probs, worst = clearance_problems(path, structure, config.planner.min_clearance_m, geometry)
    out.append(
        Check(
            "clear of the structure",
            not probs,
            f"closest {worst:.2f} m (rule {config.planner.min_clearance_m:.2f} m)"
            if not probs
            else "; ".join(probs[:4]) + (f" (+{len(probs) - 4} more)" if len(probs) > 4 else ""),
        )
    )
    if not bundle.fence_polygons and not bundle.fence_circles:
        out.append(Check("inside the fence", False, "the plan has no geofence"))
    else:
        ceiling = bundle.extra.get("fence_ceiling_m")
        probs = fence_problems(path, bundle, structure, ceiling)
        out.append(
            Check(
                "inside the fence",
                not probs,
                "every waypoint and segment" if not probs else "; ".join(probs[:4]),
            )
        )
    return out


def vehicle_checks(
    link: VehicleLink, bundle: PlanBundle, structure: Structure | None, config: FlightConfig
) -> list[Check]:
    s = link.state
    lc = config.link
    out = [
        Check(
            "link",
            link.heartbeat_age_s() <= lc.heartbeat_timeout_s,
            f"heartbeat {link.heartbeat_age_s():.1f} s ago",
        )
    ]
    out.append(Check("disarmed on the ground", not s.armed, "armed already" if s.armed else "ok"))
    out.append(
        Check(
            "GPS",
            s.gps_fix_type >= 3 and s.satellites >= lc.preflight_min_satellites,
            f"fix type {s.gps_fix_type}, {s.satellites} satellites (need 3D, {lc.preflight_min_satellites})",
        )
    )
    ok_batt = math.isfinite(s.battery_pct) and s.battery_pct >= lc.preflight_min_battery_pct
    out.append(
        Check(
            "battery",
            ok_batt,
            f"{s.battery_pct:.0f} % (need {lc.preflight_min_battery_pct:.0f} %)"
            if math.isfinite(s.battery_pct)
            else "no battery report",
        )
    )
    if s.home is None:
        out.append(Check("home", False, "the vehicle reports no home position"))
    elif structure is not None:
        anchor = structure.anchor
        v_home = geodetic_to_enu(np.array([s.home]), anchor)[0]
        p_home = geodetic_to_enu(np.array([bundle.home]), anchor)[0]
        d = float(np.linalg.norm(v_home[:2] - p_home[:2]))
        out.append(
            Check(
                "home",
                d <= HOME_TOLERANCE_M,
                f"{d:.1f} m from the plan's home (tolerance {HOME_TOLERANCE_M:.0f} m)",
            )
        )
    else:
        out.append(Check("home", True, "known"))
    capacity = link.get_param("BATT_CAPACITY") if s.is_ardupilot else None
    planned = float(bundle.extra.get("config", {}).get("vehicle", {}).get("battery_capacity_mah", 0.0) or 0.0)
    if capacity is not None and planned > 0:
        out.append(
            Check(
                "battery capacity",
                capacity >= planned - 1e-6,
                f"vehicle {capacity:.0f} mAh, plan assumes {planned:.0f} mAh",
            )
        )
    return out
