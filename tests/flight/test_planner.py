"""The planner on sim/world's default bridge: coverage, clearance of every waypoint and segment
(checked against an independent exact distance), battery and item limits, sorties, bad input."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from flight import (
    FlightConfig,
    PlanningError,
    Structure,
    clearance_problems,
    fence_problems,
    flight_path,
    plan_inspection,
    read_plan,
    sim_stereo_camera,
)
from flight.geo import enu_to_geodetic


def _segment_point_distance_2d(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def exact_clearance(structure: Structure, p: np.ndarray) -> np.ndarray:
    """Distance from points to the union of the prisms (independent of flight/: for a vertical
    prism, sqrt(d_xy^2 + d_z^2) with d_xy the distance to the footprint region)."""
    out = np.full(len(p), np.inf)
    for el in structure.elements:
        xy = el.footprint_xy
        inside = MplPath(xy).contains_points(p[:, :2])
        d_edge = np.min(
            [_segment_point_distance_2d(p[:, :2], xy[i], xy[(i + 1) % len(xy)]) for i in range(len(xy))],
            axis=0,
        )
        d_xy = np.where(inside, 0.0, d_edge)
        d_z = np.maximum.reduce([el.base_z_m - p[:, 2], p[:, 2] - el.top_z_m, np.zeros(len(p))])
        d = np.hypot(d_xy, d_z)
        in_prism = inside & (d_z == 0)
        d = np.where(
            in_prism, -np.minimum(d_edge, np.minimum(p[:, 2] - el.base_z_m, el.top_z_m - p[:, 2])), d
        )
        out = np.minimum(out, d)
    return out


@pytest.fixture(scope="module")
def default_plan(default_bridge):
    return plan_inspection(default_bridge, sim_stereo_camera(), FlightConfig())


def test_default_bridge_plan_covers_the_reachable_surface(default_plan):
    cov = default_plan.coverage
    assert cov.gsd_m == pytest.approx(0.003)
    assert cov.min_views == 2
    assert cov.coverage_of_reachable >= 0.95
    # what cannot be reached is said, with the surfaces (girder bays: 1.07 m between girders)
    assert default_plan.warnings and "girder2 walls" in default_plan.warnings[0]
    rows = {r.name: r for r in cov.per_surface()}
    for pier in ("pier1 walls", "pier2 walls"):
        # all but the top of the long faces, under the cap overhang (1 m + the tracking margin from it)
        assert rows[pier].coverage_of_total >= 0.85
        assert rows[pier].coverage_of_reachable >= 0.98
    assert rows["deck walls"].coverage_of_reachable >= 0.95


def test_every_waypoint_and_segment_keeps_the_clearance(default_plan, default_bridge):
    rule = FlightConfig().planner.min_clearance_m
    for s in default_plan.sorties:
        path = s.path()
        # waypoints
        assert exact_clearance(default_bridge, path).min() >= rule
        # segments, sampled every 1 cm with the exact distance
        a, b = path[:-1], path[1:]
        n = np.maximum(2, np.ceil(np.linalg.norm(b - a, axis=1) / 0.01).astype(int) + 1)
        pts = np.vstack([a[i] + (b[i] - a[i]) * np.linspace(0, 1, n[i])[:, None] for i in range(len(a))])
        assert exact_clearance(default_bridge, pts).min() >= rule - 0.005  # the 1 cm sampling itself
    assert default_plan.min_clearance_m >= rule


def test_mission_files_pass_the_safety_checks(default_plan, default_bridge, tmp_path):
    files = default_plan.save(tmp_path / "mission.plan")
    plans = [f for f in files if f.suffix == ".plan"]
    assert len(plans) == len(default_plan.sorties)
    assert (tmp_path / "mission.coverage.png").stat().st_size > 10_000
    for f in plans:
        b = read_plan(f)
        path = flight_path(b, default_bridge)
        probs, worst = clearance_problems(path, default_bridge, 1.0)
        assert probs == [] and worst >= 1.0
        assert fence_problems(path, b, default_bridge, b.extra["fence_ceiling_m"]) == []
        assert b.items[0].command == 22 and b.items[-1].command == 21  # take-off ... land


def test_sorties_fit_the_battery_and_the_item_limit(default_plan):
    v = FlightConfig().vehicle
    for s, items in zip(default_plan.sorties, default_plan.missions, strict=True):
        assert s.cost.energy_wh <= v.usable_energy_wh + 1e-9
        assert len(items) + 1 <= v.mission_item_limit  # + ArduPilot's home item
    summ = default_plan.summary()
    assert summ["flight_time_s"] > 0 and summ["images"] > 1000


def test_a_plan_too_long_for_one_battery_is_split(one_pier):
    cfg = FlightConfig()
    cfg.planner.gsd_mm = 6.0
    one = plan_inspection(one_pier, sim_stereo_camera(), cfg)
    assert len(one.sorties) == 1
    cfg.vehicle.battery_capacity_mah = 5000 * 0.6 * one.energy_wh / cfg.vehicle.usable_energy_wh
    split = plan_inspection(one_pier, sim_stereo_camera(), cfg)
    assert len(split.sorties) >= 2
    for s in split.sorties:
        assert s.cost.energy_wh <= cfg.vehicle.usable_energy_wh
        assert s.legs[0].kind == "takeoff" and s.legs[-1].kind == "land"
    # every pass is flown exactly once over the sorties
    assert sorted(p.name for p in split.passes) == sorted(p.name for p in one.passes)


def test_unreachable_gsd_is_refused_clearly(one_pier):
    cfg = FlightConfig()
    cfg.planner.gsd_mm = 1.0
    with pytest.raises(
        PlanningError, match=r"unreachable GSD: 1.00 mm/px .* 0.43 m .* minimum clearance 1.00 m"
    ):
        plan_inspection(one_pier, sim_stereo_camera(), cfg)


def test_a_battery_smaller_than_one_pass_is_refused(one_pier):
    cfg = FlightConfig()
    cfg.planner.gsd_mm = 6.0
    cfg.vehicle.battery_capacity_mah = 100.0
    with pytest.raises(PlanningError, match="more than the usable"):
        plan_inspection(one_pier, sim_stereo_camera(), cfg)


def test_checks_catch_a_waypoint_inside_the_structure_and_outside_the_fence(
    planned_one_pier, one_pier, tmp_path
):
    from dataclasses import replace

    b = planned_one_pier.bundles()[0]
    k = next(i for i, it in enumerate(b.items) if it.command == 16 and i > 3)
    inside = copy.deepcopy(b)
    el = one_pier.elements[0].footprint_xy.mean(axis=0)
    lat, lon, _ = enu_to_geodetic(np.array([[el[0], el[1], 2.0]]), one_pier.anchor)[0]
    inside.items[k] = replace(b.items[k], x=lat, y=lon, z=2.0)
    probs, _ = clearance_problems(flight_path(inside, one_pier), one_pier, 1.0)
    assert any(f"item {k} NAV_WAYPOINT" in p and "inside the structure" in p for p in probs)
    outside = copy.deepcopy(b)
    lat, lon, _ = enu_to_geodetic(np.array([[200.0, 0.0, 2.0]]), one_pier.anchor)[0]
    outside.items[k] = replace(b.items[k], x=lat, y=lon)
    probs = fence_problems(flight_path(outside, one_pier), outside, one_pier)
    assert any(f"item {k} NAV_WAYPOINT" in p and "outside inclusion fence" in p for p in probs)
