"""The tables printed at the end of a run: stage times, and results against ground truth."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from rich.table import Table

from bridgescan.pipeline.demo import DemoResult, read_coverage, read_detect_summary
from bridgescan.pipeline.stages import StageResult


def stage_table(results: Sequence[StageResult]) -> Table:
    table = Table(title="stages")
    table.add_column("stage")
    table.add_column("status")
    table.add_column("time", justify="right")
    for r in results:
        table.add_row(r.name, r.status, f"{r.seconds:.1f} s")
    table.add_row("total", "", f"{sum(r.seconds for r in results):.1f} s")
    return table


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.0f} %"


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{1000 * v:.0f} mm"


def results_table(evaluation: Path, registration: Path) -> Table | None:
    """Defects found against ground truth, and trajectory errors, when the log has ground truth."""
    if not registration.is_file():
        return None
    reg = json.loads(registration.read_text())
    ev = json.loads(evaluation.read_text()) if evaluation.is_file() else {}
    table = Table(title="results")
    table.add_column("what")
    table.add_column("value", justify="right")
    kinds = {"spalling": 0, "crack": 0}
    for d in reg.get("defects", []):
        kinds[d["class"]] = kinds.get(d["class"], 0) + 1
    table.add_row("defect regions", ", ".join(f"{n} {k}" for k, n in kinds.items()))
    defects = ev.get("defects") or reg.get("evaluation")
    if defects:
        for kind in ("spalling", "crack"):
            s = defects.get(kind) or {}
            if s.get("in_scope"):
                table.add_row(
                    f"{kind} found / in view at the planned GSD",
                    f"{s['found']} / {s['in_scope']} ({_pct(s['recall'])})",
                )
                map_m, world_m = s.get("position_error_m_median"), s.get("world_position_error_m_median")
                label = f"{kind} position error, map / world (median)"
                table.add_row(label, f"{_mm(map_m)} / {_mm(world_m)}")
                shift_m = s.get("pose_shift_m_median")
                if shift_m is not None:
                    table.add_row(f"{kind} shift from the trajectory alone (median)", _mm(shift_m))
            if s.get("cut_by_coverage"):
                table.add_row(
                    f"{kind} found but cut by the map's coverage (left out of the errors): marked",
                    f"{s['cut_flagged']} / {s['cut_by_coverage']}",
                )
            if s.get("beyond_planned_gsd"):
                table.add_row(
                    f"{kind} seen only beyond the planned GSD: found / seen",
                    f"{s['beyond_planned_gsd_found']} / {s['beyond_planned_gsd']}",
                )
        s = defects.get("spalling") or {}
        for key, label in (
            ("area_rel_error_median", "spall area error"),
            ("max_depth_rel_error_median", "spall depth error"),
            ("volume_rel_error_median", "spall volume error"),
        ):
            if s.get(key) is not None:
                table.add_row(f"{label} (median)", _pct(abs(s[key])))
        table.add_row("false regions per 10 m²", f"{defects.get('false_per_10m2', 0.0):.2f}")
    note = (reg.get("world_alignment") or {}).get("note")
    if note:
        table.add_row("world frame", str(note))
    for name in ("vio", "slam"):
        if name in ev:
            e = ev[name]
            table.add_row(
                f"ATE {name.upper()}",
                f"{e['ape_rmse_m']:.3f} m ({e['ape_rmse_pct']:.2f} % of {e['distance_m']:.0f} m)",
            )
    return table


def demo_table(result: DemoResult) -> Table:
    """The simulated flight: coverage of the planned surfaces, frames, and the classifier used."""
    table = Table(title="demo flight")
    table.add_column("what")
    table.add_column("value", justify="right")
    cov = read_coverage(result.plan_dir)
    if cov is not None:
        table.add_row(
            "coverage of the planned surfaces",
            f"{_pct(cov.share)} of {cov.target_m2:.0f} m² ({cov.surfaces} faces)",
        )
    det = read_detect_summary(result.out)
    if det:
        table.add_row("frames classified", str(det.get("frames", "-")))
        table.add_row("classifier", str(det.get("model", "-")))
    return table
