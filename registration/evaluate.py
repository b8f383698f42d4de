"""Evaluation of registered defects against a simulated log's ground truth (defects_gt.json).

Matching rule:
- A true defect is *in scope* when it is measurable at the flown GSD (spall extent >= 5 cm, crack
  max width >= 1 mm) and *in view*: one of its points (spall centroid, crack polyline vertices) lies
  within `view_tol_m` of a map cell classified in at least `min_views` views.
- A region *matches* a true defect of the same class when at least half of its cells lie near the
  defect: for a spall within `extent/2 + near_m` of its centroid and `near_m` of its surface plane,
  for a crack within `near_m` of its polylines. A defect is found when a region matches it.
- A region that matches no true defect (in scope or not) is a false region.
- Errors are taken from the largest region matched to each found defect: position (spall centroid
  distance; crack centroid to polyline), relative area, max depth, volume, crack length.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from flightlog import DefectsTruth, DefectTruth
from registration.pipeline import RegistrationResult


@dataclass
class EvaluationConfig:
    min_spall_extent_m: float = 0.05
    min_crack_width_m: float = 0.001
    view_tol_m: float = 0.03
    near_m: float = 0.03
    min_views: int = 2


@dataclass
class Match:
    truth_id: str
    kind: str
    in_scope: bool
    found: bool
    region_id: str | None = None
    position_error_m: float | None = None
    area_rel_error: float | None = None
    max_depth_rel_error: float | None = None
    mean_depth_rel_error: float | None = None
    volume_rel_error: float | None = None
    length_rel_error: float | None = None
    width_error_m: float | None = None


@dataclass
class Evaluation:
    matches: list[Match]
    false_regions: list[str]
    surface_area_m2: float
    summary: dict = field(default_factory=dict)


def _points(d: DefectTruth) -> np.ndarray:
    if d.kind == "crack" and d.polylines_world:
        return np.concatenate([np.asarray(p, float).reshape(-1, 3) for p in d.polylines_world])
    return np.asarray(d.centroid_world, float).reshape(1, 3)


def _near_fraction(cells_xyz: np.ndarray, d: DefectTruth, near_m: float) -> float:
    if d.kind == "crack":
        dist, _ = cKDTree(_points(d)).query(cells_xyz)
        return float(np.mean(dist <= near_m))
    c, n = np.asarray(d.centroid_world), np.asarray(d.normal_world)
    radial = np.linalg.norm(cells_xyz - c, axis=1) <= d.extent_m / 2 + near_m
    planar = np.abs((cells_xyz - c) @ n) <= near_m + (d.max_depth_m or 0.0)
    return float(np.mean(radial & planar))


def _rel(a, b) -> float | None:
    if a is None or b is None or b == 0:
        return None
    return float(abs(a - b) / abs(b))


def evaluate(
    result: RegistrationResult, truth: DefectsTruth, cfg: EvaluationConfig | None = None
) -> Evaluation:
    cfg = cfg or EvaluationConfig()
    s = result.surface
    seen = result.votes.views >= cfg.min_views
    seen_tree = cKDTree(s.vertices_world[seen]) if seen.any() else None
    region_hits: dict[str, list[tuple[float, object]]] = {}
    matched_regions: set[str] = set()
    for reg in result.defects:
        xyz = s.vertices_world[reg.cells]
        for d in truth.defects:
            if d.kind != reg.kind:
                continue
            f = _near_fraction(xyz, d, cfg.near_m)
            if f >= 0.5:
                region_hits.setdefault(d.id, []).append((len(reg.cells), reg))
                matched_regions.add(reg.id)
    matches = []
    for d in truth.defects:
        measurable = (
            (d.extent_m >= cfg.min_spall_extent_m)
            if d.kind == "spalling"
            else ((d.max_width_m or 0.0) >= cfg.min_crack_width_m)
        )
        in_view = seen_tree is not None and bool(np.any(seen_tree.query(_points(d))[0] <= cfg.view_tol_m))
        m = Match(d.id, d.kind, measurable and in_view, d.id in region_hits)
        if m.found:
            reg = max(region_hits[d.id], key=lambda t: t[0])[1]
            m.region_id = reg.id
            if d.kind == "spalling":
                m.position_error_m = float(np.linalg.norm(reg.centroid_world - np.asarray(d.centroid_world)))
                m.area_rel_error = _rel(reg.area_m2, d.area_m2)
                m.max_depth_rel_error = _rel(reg.max_depth_m, d.max_depth_m)
                m.mean_depth_rel_error = _rel(reg.mean_depth_m, d.mean_depth_m)
                m.volume_rel_error = _rel(reg.volume_m3, d.volume_m3)
            else:
                m.position_error_m = float(cKDTree(_points(d)).query(reg.centroid_world)[0])
                m.length_rel_error = _rel(reg.length_m, d.length_m)
                if reg.mean_width_m is not None and d.mean_width_m is not None:
                    m.width_error_m = float(reg.mean_width_m - d.mean_width_m)
        matches.append(m)
    false = [r.id for r in result.defects if r.id not in matched_regions]
    ev = Evaluation(matches, false, s.area_m2)
    ev.summary = summarize(ev)
    return ev


def _stat(vals: list, fn) -> float | None:
    v = [x for x in vals if x is not None]
    return float(fn(v)) if v else None


def summarize(ev: Evaluation) -> dict:
    out: dict = {
        "surface_area_m2": ev.surface_area_m2,
        "false_regions": len(ev.false_regions),
        "false_per_10m2": 10.0 * len(ev.false_regions) / max(ev.surface_area_m2, 1e-9),
    }
    for kind in ("spalling", "crack"):
        scope = [m for m in ev.matches if m.kind == kind and m.in_scope]
        found = [m for m in scope if m.found]
        out[kind] = {
            "in_scope": len(scope),
            "found": len(found),
            "recall": len(found) / len(scope) if scope else None,
            "position_error_m_median": _stat([m.position_error_m for m in found], np.median),
            "position_error_m_max": _stat([m.position_error_m for m in found], np.max),
            "area_rel_error_median": _stat([m.area_rel_error for m in found], np.median),
            "max_depth_rel_error_median": _stat([m.max_depth_rel_error for m in found], np.median),
            "mean_depth_rel_error_median": _stat([m.mean_depth_rel_error for m in found], np.median),
            "volume_rel_error_median": _stat([m.volume_rel_error for m in found], np.median),
            "length_rel_error_median": _stat([m.length_rel_error for m in found], np.median),
            "width_error_m_median": _stat([m.width_error_m for m in found], np.median),
        }
    return out
