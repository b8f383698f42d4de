"""From a structure and a camera to a checked, covered, battery-sized inspection plan.

    plan = plan_inspection(structure, camera, FlightConfig())
    plan.save("out/mission.plan")      # .plan per sortie, .waypoints, coverage PNG and CSV

Steps: target cells -> structure scans and underside rows -> reachability -> gap filling ->
order and safe transits -> sorties -> mission items -> clearance check of every waypoint and
segment -> coverage analysis of the images the mission takes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

from flight.camera import PlanningCamera
from flight.config import FlightConfig
from flight.geo import enu_to_geodetic
from flight.mission.build import pass_item_count, sortie_items
from flight.mission.items import FencePolygon, MissionItem, PlanBundle
from flight.mission.qgc_plan import write_plan
from flight.mission.waypoints import write_waypoints
from flight.planner.context import PlanContext, PlanningError, make_context
from flight.planner.coverage import CoverageReport, analyse_coverage
from flight.planner.gapfill import fill_gaps
from flight.planner.passes import Pass
from flight.planner.patterns import structure_patterns
from flight.planner.reach import Reachability
from flight.planner.route import Sortie, SortieBuilder, order_passes
from flight.planner.transit import TransitPlanner
from flight.planner.views import CameraPoses, count_views
from flight.structure import Structure

StepFn = Callable[[str], None]
FENCE_CEILING_MARGIN_M = 2.0
FENCE_CIRCLE_SAMPLES = 16


@dataclass
class Violation:
    sortie: int
    where: str
    clearance_m: float


@dataclass
class InspectionPlan:
    ctx: PlanContext
    passes: list[Pass]  # in flight order
    sorties: list[Sortie]
    missions: list[list[MissionItem]]  # one per sortie, without ArduPilot's home item
    fence_enu: np.ndarray  # (N, 2) inclusion polygon, counter-clockwise
    fence_ceiling_m: float  # above home
    coverage: CoverageReport
    reach: Reachability
    min_clearance_m: float  # the lowest clearance found along the flight (sampled)
    warnings: list[str] = field(default_factory=list)

    @property
    def structure(self) -> Structure:
        return self.ctx.structure

    @property
    def camera(self) -> PlanningCamera:
        return self.ctx.camera

    def camera_poses(self) -> CameraPoses:
        return CameraPoses.concat([p.camera_poses(i) for i, p in enumerate(self.passes)])

    @property
    def time_s(self) -> float:
        return sum(s.cost.time_s for s in self.sorties)

    @property
    def energy_wh(self) -> float:
        return sum(s.cost.energy_wh for s in self.sorties)

    @property
    def length_m(self) -> float:
        return sum(s.cost.length_m for s in self.sorties)

    def summary(self) -> dict:
        pc = self.ctx.config.planner
        return {
            "structure": self.structure.name,
            "camera": self.camera.name,
            "gsd_mm": round(self.ctx.gsd_m * 1000, 4),
            "standoff_m": round(self.ctx.standoff_m, 3),
            "min_clearance_rule_m": pc.min_clearance_m,
            "min_clearance_found_m": round(self.min_clearance_m, 3),
            "sorties": len(self.sorties),
            "passes": len(self.passes),
            "images": len(self.camera_poses()),
            "path_length_m": round(self.length_m, 1),
            "flight_time_s": round(self.time_s, 1),
            "energy_wh": round(self.energy_wh, 2),
            "usable_energy_per_sortie_wh": round(self.ctx.config.vehicle.usable_energy_wh, 2),
            "per_sortie": [
                {
                    "sortie": s.index,
                    "time_s": round(s.cost.time_s, 1),
                    "energy_wh": round(s.cost.energy_wh, 2),
                    "length_m": round(s.cost.length_m, 1),
                    "passes": len(s.passes),
                    "items": len(self.missions[s.index - 1]),
                }
                for s in self.sorties
            ],
            "coverage": self.coverage.summary(),
            "warnings": list(self.warnings),
        }

    # -------------------------------------------------------------- files
    def sortie_paths(self, out: Path | str) -> list[Path]:
        """mission.plan for sortie 1, mission.sortie2.plan ... for the others."""
        out = Path(out)
        stem = out.name.removesuffix(".plan")
        return [
            out if k == 0 else out.with_name(f"{stem}.sortie{k + 1}.plan") for k in range(len(self.sorties))
        ]

    def bundles(self, plan_paths: list[Path] | None = None) -> list[PlanBundle]:
        anchor = self.structure.anchor
        home_lla = enu_to_geodetic(self.ctx.home[None], anchor)[0]
        fence_lla = enu_to_geodetic(np.column_stack([self.fence_enu, np.zeros(len(self.fence_enu))]), anchor)
        fence = [
            FencePolygon([(float(a), float(b)) for a, b in fence_lla[::-1, :2]], inclusion=True)
        ]  # clockwise
        pc = self.ctx.config.planner
        rally = [(float(home_lla[0]), float(home_lla[1]), float(pc.takeoff_altitude_m))]
        names = (
            [p.name for p in plan_paths]
            if plan_paths
            else [f"sortie{k + 1}" for k in range(len(self.sorties))]
        )
        out = []
        for k, items in enumerate(self.missions):
            s = self.sorties[k]
            extra = {
                "version": 1,
                "sortie": k + 1,
                "sorties": len(self.sorties),
                "sortie_files": names,
                "home_enu_m": [float(v) for v in self.ctx.home],
                "fence_ceiling_m": round(self.fence_ceiling_m, 3),
                "estimate": {
                    "time_s": round(s.cost.time_s, 1),
                    "energy_wh": round(s.cost.energy_wh, 2),
                    "length_m": round(s.cost.length_m, 1),
                    "passes": len(s.passes),
                },
                "summary": self.summary(),
                "camera": self.camera.model_dump(mode="json"),
                "config": self.ctx.config.model_dump(mode="json"),
                "structure": self.structure.model_dump(mode="json", exclude_none=True),
            }
            out.append(
                PlanBundle(
                    items=items,
                    home=(float(home_lla[0]), float(home_lla[1]), float(home_lla[2])),
                    fence_polygons=fence,
                    rally_points=rally,
                    firmware_type=3 if pc.firmware == "ardupilot" else 12,
                    vehicle_type=2,
                    cruise_speed_m_s=pc.transit_speed_m_s,
                    hover_speed_m_s=pc.inspection_speed_m_s,
                    extra=extra,
                )
            )
        return out

    def save(self, out: Path | str) -> list[Path]:
        """Write the plan(s), the .waypoints, the coverage PNG and CSV beside `out`; returns the files."""
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        plan_paths = self.sortie_paths(out)
        written: list[Path] = []
        for path, bundle in zip(plan_paths, self.bundles(plan_paths), strict=True):
            written.append(write_plan(bundle, path))
            written.append(write_waypoints(bundle, path.with_suffix(".waypoints")))
        stem = out.with_suffix("")
        paths = [s.path() for s in self.sorties]
        written.append(
            self.coverage.plot(
                stem.with_name(stem.name + ".coverage.png"),
                paths=paths,
                title=f"{self.structure.name}: {len(self.sorties)} sortie(s), "
                f"{self.length_m:.0f} m, {self.time_s / 60:.1f} min",
            )
        )
        written.append(self.coverage.to_csv(stem.with_name(stem.name + ".coverage.csv")))
        return written


def _fence(ctx: PlanContext, sorties: list[Sortie]) -> tuple[np.ndarray, float]:
    pc = ctx.config.planner
    pts = np.vstack([s.path() for s in sorties] + [ctx.home[None]])
    ang = np.linspace(0, 2 * np.pi, FENCE_CIRCLE_SAMPLES, endpoint=False)
    ring = np.column_stack([np.cos(ang), np.sin(ang)]) * max(pc.fence_margin_m, 0.5)
    hull0 = pts[ConvexHull(pts[:, :2]).vertices, :2]
    grown = (hull0[:, None, :] + ring[None]).reshape(-1, 2)
    hull = grown[ConvexHull(grown).vertices]  # counter-clockwise
    ceiling = min(float(pts[:, 2].max() - ctx.home[2]) + FENCE_CEILING_MARGIN_M, pc.max_altitude_m)
    return hull, ceiling


def verify_flight(ctx: PlanContext, sorties: list[Sortie]) -> tuple[float, list[Violation]]:
    """Lowest clearance of every waypoint and segment, and the places below the rule."""
    pc = ctx.config.planner
    g = ctx.geometry
    worst = np.inf
    bad: list[Violation] = []
    for s in sorties:
        path = s.path()
        a, b = path[:-1], path[1:]
        c = g.segment_min_clearance(a, b)
        wp = g.clearance(path)
        worst = min(worst, float(c.min()), float(wp.min()))
        for i in np.flatnonzero(c < pc.min_clearance_m - 1e-9):
            bad.append(
                Violation(
                    s.index,
                    f"segment {i} {np.round(a[i], 2).tolist()} -> {np.round(b[i], 2).tolist()}",
                    float(c[i]),
                )
            )
    return worst, bad


def plan_inspection(
    structure: Structure,
    camera: PlanningCamera,
    config: FlightConfig | None = None,
    on_step: StepFn | None = None,
) -> InspectionPlan:
    config = config or FlightConfig()
    step = on_step or (lambda _s: None)
    pc = config.planner
    step("target surfaces")
    ctx = make_context(structure, camera, config)
    step("structure scans and underside rows")
    passes = structure_patterns(ctx)
    step("reachability")
    reach = ctx.reachability()
    if pc.gap_fill:
        step("gap filling")
        poses = CameraPoses.concat([p.camera_poses(i) for i, p in enumerate(passes)])
        views = count_views(ctx.geometry, camera, ctx.cells, poses, ctx.criteria)
        reach.reachable |= views >= pc.min_views
        passes = passes + fill_gaps(ctx, reach, views)
    if not passes:
        raise PlanningError(
            f"nothing of '{structure.name}' can be imaged at {ctx.gsd_m * 1000:.2f} mm/px with "
            f"{pc.min_clearance_m} m clearance: no feasible pass"
        )
    step("route and transits")
    top = ctx.home + np.array([0.0, 0.0, pc.takeoff_altitude_m])
    ordered = order_passes(passes, top)
    transits = TransitPlanner(ctx, np.vstack([ctx.home[None], top[None]] + [p.points for p in ordered]))
    sorties = SortieBuilder(
        ctx, transits, lambda p: pass_item_count(p, structure.anchor, ctx.home, pc)
    ).build(ordered)
    step("clearance check")
    worst, bad = verify_flight(ctx, sorties)
    if bad:
        lines = "; ".join(f"sortie {v.sortie} {v.where}: {v.clearance_m:.2f} m" for v in bad[:5])
        raise PlanningError(
            f"internal check failed: {len(bad)} segment(s) closer than {pc.min_clearance_m} m: {lines}"
        )
    step("mission items")
    missions = [sortie_items(s, structure.anchor, ctx.home, pc) for s in sorties]
    fence, ceiling = _fence(ctx, sorties)
    step("coverage analysis")
    ordered_flown = [p for s in sorties for p in s.passes]
    poses = CameraPoses.concat([p.camera_poses(i) for i, p in enumerate(ordered_flown)])
    coverage = analyse_coverage(ctx, poses, reach)
    warnings = []
    unreachable = coverage.total_m2 - coverage.reachable_m2
    if unreachable > 0.01 * coverage.total_m2:
        worst_rows = sorted(
            (r for r in coverage.per_surface() if r.area_m2 - r.reachable_m2 > 0.05),
            key=lambda r: r.reachable_m2 - r.area_m2,
        )[:6]
        detail = ", ".join(
            f"{r.name} {r.area_m2 - r.reachable_m2:.1f} m² ({r.unreachable_reason})" for r in worst_rows
        )
        warnings.append(
            f"{unreachable:.1f} m² of {coverage.total_m2:.1f} m² target surface cannot be imaged at "
            f"{ctx.gsd_m * 1000:.2f} mm/px keeping {pc.min_clearance_m} m clearance: {detail}"
        )
    return InspectionPlan(
        ctx, ordered_flown, sorties, missions, fence, ceiling, coverage, reach, worst, warnings
    )
