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
    inspection_20mp_camera,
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


def test_default_bridge_plan_covers_the_target_surface(default_plan):
    cov = default_plan.coverage
    assert cov.gsd_m == pytest.approx(0.003)
    assert cov.min_views == 2
    assert cov.coverage_of_reachable >= 0.95
    # Of the whole target surface: all that 3 mm/px with the sim camera and 1 m clearance allow,
    # less the planner's misses. The rest lies in the ~0.5 m strips along the re-entrant corners
    # (girder webs and the deck, diaphragms, abutments), which no camera pose reaches at that GSD
    # (test_corner_strips_are_out_of_reach), and the planner says so per surface.
    assert cov.coverage_of_total >= 0.77
    assert default_plan.warnings and "deck underside" in default_plan.warnings[0]
    rows = {r.name: r for r in cov.per_surface()}
    for name in ("pier1 walls", "pier2 walls", "deck walls"):
        assert rows[name].coverage_of_total >= 0.95, name
    for name in ("abutment_west walls", "abutment_east walls"):
        assert rows[name].coverage_of_total >= 0.9, name
    for name in ("girder1 walls", "girder2 walls", "girder1 underside", "girder2 underside"):
        assert rows[name].coverage_of_total >= 0.65, name
    assert rows["deck underside"].coverage_of_total >= 0.5
    assert rows["deck underside"].coverage_of_reachable >= 0.85


def _best_corner_gsd_m(s_m: float, clearance_m: float, f_px: float) -> float:
    """Brute force, independent of flight/: the finest worst-axis GSD at which a cell s_m from a
    90-degree re-entrant corner (on face B, y = 0) is seen from any point keeping clearance_m
    from both faces, the camera pointing at it (its sharpest pixels)."""
    x, y = np.meshgrid(
        np.linspace(clearance_m, clearance_m + 2.0, 401), np.linspace(clearance_m, clearance_m + 2.0, 401)
    )
    r2 = (x - s_m) ** 2 + y**2
    return float((r2 / (f_px * y)).min())  # range / (f cos(incidence)), cos = y / range


def test_corner_strips_are_out_of_reach(default_plan):
    f = sim_stereo_camera().f_px
    assert _best_corner_gsd_m(0.375, 1.0, f) > 0.003  # the second 0.25 m cell from a corner: never
    assert _best_corner_gsd_m(0.625, 1.0, f) < 0.003
    assert _best_corner_gsd_m(0.125, 1.0, f) > 0.0035  # the first: not even at 3.5 mm/px
    # the planner agrees: the deck underside cells within 0.4 m of a girder web are unreachable,
    # those 0.6 m and more from it (and from diaphragms and abutments) are reachable
    cov = default_plan.coverage
    structure = default_plan.structure
    under = np.array([cov.surfaces[i].name == "deck.underside" for i in cov.cells.surface])
    webs = [structure.element(n).footprint_xy[:, 1] for n in ("girder1", "girder2")]
    y = cov.cells.p[:, 1]
    from_web = np.minimum(np.abs(y - webs[0].max()), np.abs(y - webs[1].min()))
    assert not np.any(cov.reachable[under & (from_web < 0.4)])
    x = cov.cells.p[:, 0]
    stops = [structure.element(n).footprint_xy[:, 0] for n in ("pier1_diaphragm", "pier2_diaphragm")]
    lo, hi = (
        structure.element("deck").footprint_xy[:, 0].min(),
        structure.element("deck").footprint_xy[:, 0].max(),
    )
    from_end = np.minimum.reduce(
        [x - lo, hi - x] + [np.abs(x - v) for st in stops for v in (st.min(), st.max())]
    )
    open_part = under & (from_web > 0.6) & (from_end > 0.6)
    assert cov.reachable[open_part].mean() >= 0.99


def _assert_keeps_clearance(plan, structure) -> None:
    rule = plan.ctx.config.planner.min_clearance_m
    for s in plan.sorties:
        path = s.path()
        # waypoints
        assert exact_clearance(structure, path).min() >= rule
        # segments, sampled every 1 cm with the exact distance
        a, b = path[:-1], path[1:]
        n = np.maximum(2, np.ceil(np.linalg.norm(b - a, axis=1) / 0.01).astype(int) + 1)
        pts = np.vstack([a[i] + (b[i] - a[i]) * np.linspace(0, 1, n[i])[:, None] for i in range(len(a))])
        assert exact_clearance(structure, pts).min() >= rule - 0.005  # the 1 cm sampling itself
    assert plan.min_clearance_m >= rule


def test_every_waypoint_and_segment_keeps_the_clearance(default_plan, default_bridge):
    _assert_keeps_clearance(default_plan, default_bridge)


@pytest.mark.parametrize("gsd_mm", [1.0, 2.0])
def test_an_inspection_camera_plan_covers_95_percent_of_the_target(default_bridge, gsd_mm):
    """With a 20 MP inspection camera (f = 3648 px) at 1 mm/px (a 0.3 mm crack spans a third of a
    pixel: visible as a dark line) and 2 mm/px, every target cell is reachable; the plan images
    >= 95% of the whole target surface with >= 2 views, inner girder webs and bays included
    (strips between the diaphragms are shorter than a footprint), and keeps the clearance."""
    cfg = FlightConfig()
    cfg.planner.gsd_mm = gsd_mm
    plan = plan_inspection(default_bridge, inspection_20mp_camera(), cfg)
    cov = plan.coverage
    assert cov.min_views == 2 and cov.gsd_m == pytest.approx(gsd_mm / 1000)
    assert cov.reachable_m2 == pytest.approx(cov.total_m2)
    assert cov.coverage_of_total >= 0.95
    rows = {r.name: r for r in cov.per_surface()}
    for name in ("girder1 walls", "girder2 walls", "deck underside"):
        assert rows[name].coverage_of_total >= 0.9, name
    _assert_keeps_clearance(plan, default_bridge)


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
        PlanningError, match=r"unreachable GSD: 1.00 mm/px .* 0.39 m .* minimum clearance 1.00 m"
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


def test_part_of_a_structure_is_planned_with_the_whole_avoided(default_bridge, default_plan):
    cfg = FlightConfig()
    cfg.planner.elements = ["pier2"]
    cfg.planner.faces = ["east", "west"]
    cfg.planner.gap_fill = False
    plan = plan_inspection(default_bridge, sim_stereo_camera(), cfg)
    cov = plan.coverage
    assert {s.name for s in cov.surfaces} == {"pier2.wall1", "pier2.wall3"}  # its +x and -x faces
    assert all(abs(s.normal[0]) > 0.99 for s in cov.surfaces)
    assert cov.coverage_of_total >= 0.95
    assert all(p.group == "scan:pier2" and not p.closed for p in plan.passes)  # stretches, not loops
    for s in plan.sorties:  # the rest of the bridge is still kept clear of
        path = s.path()
        assert exact_clearance(default_bridge, path).min() >= cfg.planner.min_clearance_m
    assert plan.time_s < 0.1 * default_plan.time_s


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("elements", ["pier9"], r"elements: 'pier9' matches no element of 'default-bridge'.*kinds: "),
        ("faces", ["up"], r"faces: 'up' matches no face"),
    ],
)
def test_a_selection_that_matches_nothing_is_refused(default_bridge, field, value, message):
    cfg = FlightConfig()
    setattr(cfg.planner, field, value)
    with pytest.raises(PlanningError, match=message):
        plan_inspection(default_bridge, sim_stereo_camera(), cfg)


def test_selection_by_kind_height_and_name_pattern(default_bridge):
    from flight.planner.context import make_context

    cfg = FlightConfig()
    cfg.planner.elements = ["girder"]
    cfg.planner.faces = ["underside"]
    ctx = make_context(default_bridge, sim_stereo_camera(), cfg)
    assert {s.name for s in ctx.surfaces} == {
        "girder1.underside",
        "girder2.underside",
        "pier1_diaphragm.underside",
        "pier2_diaphragm.underside",
    }
    assert len(ctx.cells) > 0 and {ctx.surfaces[i].element for i in ctx.cells.surface} == {
        "girder1",
        "girder2",
    }  # the diaphragms sit on the caps
    cfg = FlightConfig()
    cfg.planner.faces = ["pier*.wall*"]
    cfg.planner.heights_m = (1.0, 2.0)
    ctx = make_context(default_bridge, sim_stereo_camera(), cfg)
    assert {ctx.surfaces[i].element for i in ctx.cells.surface} == {"pier1", "pier2"}
    assert ctx.cells.p[:, 2].min() >= 1.0 and ctx.cells.p[:, 2].max() <= 2.0


def test_demo_preset_is_a_short_flight_that_revisits(default_bridge, tmp_path):
    from flight.config import PlannerConfig

    cfg = FlightConfig(planner=PlannerConfig.from_preset("demo"))
    plan = plan_inspection(default_bridge, sim_stereo_camera(), cfg)
    assert len(plan.sorties) == 1 and 60.0 <= plan.time_s <= 210.0  # four loops and the revisit
    assert plan.coverage.coverage_of_total >= 0.95
    assert plan.coverage.cells.p[:, 2].min() < 0.2  # down to the pier's foot
    assert {plan.coverage.surfaces[i].element for i in plan.coverage.cells.surface} == {"pier1"}
    scans = [p for p in plan.passes if p.group == "scan:pier1"]
    assert len(scans) >= 4 and all(p.closed for p in scans)  # loops round the pier
    first, last = scans[0], scans[-1]
    assert "revisit" in last.name and last.points[0, 2] == pytest.approx(first.points[0, 2])
    assert np.ptp([p.points[0, 2] for p in scans]) >= 0.9  # layers at different heights
    # a .plan round trip keeps the preset
    path = plan.save(tmp_path / "mission.plan")[0]
    again = FlightConfig.model_validate(read_plan(path).extra["config"])
    assert again.planner.preset == "demo" and again.planner.elements == ["pier1"]
