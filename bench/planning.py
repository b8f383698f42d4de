"""Planning benchmark: the structure-aware planner against a naive lawnmower, same run, same
coverage analysis, on sim/world's default bridge.

Rows: the 20 MP inspection camera preset (f = 3648 px) at 0.5, 1 and 2 mm/px, and the
simulator's stereo camera (f = 458 px) at 3 mm/px, the project's default inspection.
The lawnmower baseline (what a survey tool does without the structure): vertical lawnmowers
on the four sides of the bridge's bounding box and one horizontal lawnmower under the deck
with the gimbal up, at the same standoff, overlaps and speeds, its lines spaced by the same
sharp footprint as the planner's (the part of each image at or below the GSD through the lens
distortion, flight/camera.py), straight connections, no clearance checks (its violations are
counted).

    python bench/planning.py [--structure FILE] [--gsd 0.5 1 2]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from flight import (  # noqa: E402
    FlightConfig,
    PlanningCamera,
    PlanningError,
    Structure,
    inspection_20mp_camera,
    load_structure,
    plan_inspection,
    sim_stereo_camera,
    structure_from_dict,
)
from flight.planner.context import make_context  # noqa: E402
from flight.planner.coverage import analyse_coverage  # noqa: E402
from flight.planner.energy import path_cost, vertical_cost  # noqa: E402
from flight.planner.passes import Pass  # noqa: E402
from flight.planner.patterns import layer_heights  # noqa: E402
from flight.planner.views import CameraPoses  # noqa: E402


def default_bridge() -> tuple[Structure, str]:
    try:
        from sim.world import BridgeWorld
        from sim.world.structure import structure_dict

        return structure_from_dict(structure_dict(BridgeWorld()), "sim/world"), "sim/world default bridge"
    except ImportError:
        path = REPO / "flight" / "data" / "example_bridge.yaml"
        return load_structure(path), str(path.relative_to(REPO))


def _line_pass(a: np.ndarray, b: np.ndarray, yaw: float, pitch: float, trigger: float, speed: float) -> Pass:
    return Pass(
        name="lawnmower",
        group="lawnmower",
        layer=0,
        points=np.array([a, b]),
        yaw=[yaw],
        pitch=[pitch],
        roi=np.full((1, 3), np.nan),
        trigger_m=trigger,
        speed_m_s=speed,
        kind="row",
    )


def lawnmower(
    structure: Structure, camera: PlanningCamera, cfg: FlightConfig
) -> tuple[list[Pass], np.ndarray]:
    """Bounding-box facade lawnmowers plus one under-deck lawnmower; returns passes and the flown path."""
    ctx = make_context(structure, camera, cfg)
    pc = cfg.planner
    d = ctx.standoff_m
    lo, hi = structure.bounds()
    fw, fh = ctx.sharp_footprint_m
    trig_wall = max(fw * (1 - pc.front_overlap), camera.min_trigger_interval_s * pc.inspection_speed_m_s)
    trig_up = max(fh * (1 - pc.front_overlap), camera.min_trigger_interval_s * pc.inspection_speed_m_s)
    passes: list[Pass] = []
    z_min = structure.ground_z_m + pc.min_altitude_m
    heights = [
        z for z in layer_heights(structure.ground_z_m, hi[2], fh, fh * (1 - pc.side_overlap)) if z >= z_min
    ]
    sides = [  # (fixed coordinate axis, value, along-axis range, camera yaw)
        (1, lo[1] - d, (lo[0], hi[0]), np.pi / 2),
        (0, hi[0] + d, (lo[1], hi[1]), np.pi),
        (1, hi[1] + d, (hi[0], lo[0]), -np.pi / 2),
        (0, lo[0] - d, (hi[1], lo[1]), 0.0),
    ]
    for axis, value, (s0, s1), yaw in sides:
        for k, z in enumerate(heights):
            a, b = np.zeros(3), np.zeros(3)
            a[axis], b[axis] = value, value
            a[1 - axis], b[1 - axis] = (s0, s1) if k % 2 == 0 else (s1, s0)
            a[2] = b[2] = z
            passes.append(_line_pass(a, b, yaw, 0.0, trig_wall, pc.inspection_speed_m_s))
    undersides = [el.base_z_m for el in structure.elements if el.base_z_m > structure.ground_z_m + 1.0]
    if undersides:
        z = max(min(undersides) - d, z_min)
        for k, y in enumerate(layer_heights(lo[1], hi[1], fw, fw * (1 - pc.side_overlap))):
            a, b = np.array([lo[0], y, z]), np.array([hi[0], y, z])
            if k % 2:
                a, b = b, a
            passes.append(_line_pass(a, b, 0.0, np.pi / 2, trig_up, pc.inspection_speed_m_s))
    home = ctx.home
    top = home + np.array([0.0, 0.0, pc.takeoff_altitude_m])
    path = np.vstack([home, top] + [p.points for p in passes] + [top, home])
    return passes, path


def evaluate(
    structure: Structure,
    camera: PlanningCamera,
    cfg: FlightConfig,
    passes: list[Pass],
    path: np.ndarray,
    reach=None,
) -> dict:
    ctx = make_context(structure, camera, cfg)
    poses = CameraPoses.concat([p.camera_poses(i) for i, p in enumerate(passes)])
    cov = analyse_coverage(ctx, poses, reach)
    v = cfg.vehicle
    cost = path_cost(path[1:-1], cfg.planner.inspection_speed_m_s, v)
    cost = (
        cost
        + vertical_cost(cfg.planner.takeoff_altitude_m, v, True)
        + vertical_cost(cfg.planner.takeoff_altitude_m, v, False)
    )
    seg = ctx.geometry.segment_min_clearance(path[:-1], path[1:])
    return {
        "coverage_reachable": cov.coverage_of_reachable,
        "coverage_total": cov.coverage_of_total,
        "images": len(poses),
        "time_s": cost.time_s,
        "length_m": cost.length_m,
        "min_clearance_m": float(seg.min()),
        "violations": int(np.sum(seg < cfg.planner.min_clearance_m)),
        "sorties": int(np.ceil(cost.energy_wh / v.usable_energy_wh)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--structure", type=Path, default=None)
    ap.add_argument("--gsd", type=float, nargs="*", default=[0.5, 1.0, 2.0], help="mm/px, 20 MP camera")
    args = ap.parse_args()
    console = Console(width=200)
    structure, source = (
        (load_structure(args.structure), str(args.structure)) if args.structure else default_bridge()
    )
    rows = [("inspection-20mp", inspection_20mp_camera(), g) for g in args.gsd] + [
        ("sim", sim_stereo_camera(), 3.0)
    ]
    table = Table(
        title=f"Planning on {source}: planner vs naive lawnmower (same run, same coverage analysis; "
        f">= 2 views at <= GSD)"
    )
    for col in (
        "camera",
        "GSD mm/px",
        "method",
        "coverage of reachable",
        "of target",
        "images",
        "path m",
        "flight min",
        "sorties",
        "closest m",
        "segments < clearance",
        "plan time s",
    ):
        table.add_column(col, justify="left" if col in ("camera", "method") else "right")
    for name, camera, gsd in rows:
        cfg = FlightConfig()
        cfg.planner.gsd_mm = gsd
        t0 = time.perf_counter()
        try:
            plan = plan_inspection(structure, camera, cfg)
        except PlanningError as exc:
            console.print(f"[red]{name} {gsd} mm/px: {exc}[/]")
            continue
        t_plan = time.perf_counter() - t0
        ours = {
            "coverage_reachable": plan.coverage.coverage_of_reachable,
            "coverage_total": plan.coverage.coverage_of_total,
            "images": len(plan.camera_poses()),
            "time_s": plan.time_s,
            "length_m": plan.length_m,
            "min_clearance_m": plan.min_clearance_m,
            "violations": 0,
            "sorties": len(plan.sorties),
        }
        t0 = time.perf_counter()
        passes, path = lawnmower(structure, camera, cfg)
        base = evaluate(structure, camera, cfg, passes, path, plan.reach)
        t_base = time.perf_counter() - t0
        for method, r, t in (("planner", ours, t_plan), ("lawnmower", base, t_base)):
            table.add_row(
                f"{name} (f={camera.f_px:.0f} px)",
                f"{gsd:g}",
                method,
                f"{100 * r['coverage_reachable']:.1f}%",
                f"{100 * r['coverage_total']:.1f}%",
                str(r["images"]),
                f"{r['length_m']:.0f}",
                f"{r['time_s'] / 60:.1f}",
                str(r["sorties"]),
                f"{r['min_clearance_m']:.2f}",
                str(r["violations"]),
                f"{t:.1f}",
            )
        table.add_section()
        console.print(f"done {name} at {gsd} mm/px")
    console.print(table)
    console.print(
        "reachable: cells some camera pose can image at the GSD keeping the clearance "
        f"({FlightConfig().planner.min_clearance_m} m), altitude and gimbal limits; "
        "the lawnmower's sorties are its energy over one battery's usable energy."
    )


if __name__ == "__main__":
    main()
