"""Files of a registration: map.ply (per-point colour, normal, class and probability),
defects.geojson (WGS84 FeatureCollection), defects.csv and registration.json (everything the
review and the report need)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from flightlog import DEFECT_CLASSES, import_open3d, write_tum
from registration.depth_steps import DepthStepFinding
from registration.measure import DefectMeasurement
from registration.pipeline import RegistrationResult

CSV_COLUMNS = (
    "id",
    "kind",
    "x_m",
    "y_m",
    "z_m",
    "lat_deg",
    "lon_deg",
    "alt_m",
    "area_m2",
    "extent_m",
    "max_depth_m",
    "mean_depth_m",
    "volume_m3",
    "length_m",
    "max_width_m",
    "mean_width_m",
    "confidence",
    "views",
    "standoff_m",
    "gsd_m_per_px",
    "extent_source",
    "depth_source",
    "depth_layers",
    "depth_coverage",
    "depth_resolved",
    "geometric_edge_fraction",
    "surroundings_mapped",
    "at_coverage_edge",
    "width_method",
    "step_m",
)


def write_map_ply(path: Path | str, result: RegistrationResult) -> Path:
    """Point cloud of the surface cells; attributes `class` (int32, -1 undecided), `probability` (of
    that class) and `views` (views that classified the cell)."""
    o3d = import_open3d()
    s = result.surface
    pc = o3d.t.geometry.PointCloud()
    pc.point.positions = o3d.core.Tensor(s.vertices_world.astype(np.float32))
    pc.point.normals = o3d.core.Tensor(s.normals_world.astype(np.float32))
    pc.point.colors = o3d.core.Tensor(np.clip(s.colors, 0, 1).astype(np.float32))
    pc.point["class"] = o3d.core.Tensor(result.cell_class.astype(np.int32).reshape(-1, 1))
    pc.point["probability"] = o3d.core.Tensor(result.cell_probability().astype(np.float32).reshape(-1, 1))
    pc.point["views"] = o3d.core.Tensor(result.votes.views.astype(np.int32).reshape(-1, 1))
    path = Path(path)
    if not o3d.t.io.write_point_cloud(str(path), pc, write_ascii=False):
        raise OSError(f"{path}: could not write the map")
    return path


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if np.isfinite(v) else None


def defect_properties(d: DefectMeasurement) -> dict:
    return {
        "id": d.id,
        "class": d.kind,
        "area_m2": _num(d.area_m2),
        "extent_m": _num(d.extent_m),
        "max_depth_m": _num(d.max_depth_m),
        "mean_depth_m": _num(d.mean_depth_m),
        "volume_m3": _num(d.volume_m3),
        "length_m": _num(d.length_m),
        "max_width_m": _num(d.max_width_m),
        "mean_width_m": _num(d.mean_width_m),
        "confidence": _num(d.confidence),
        "views": int(d.views),
        "standoff_m": _num(d.standoff_m),
        "gsd_m_per_px": _num(d.gsd_m_per_px),
        "extent_source": d.extent_source,
        "depth_source": d.depth_source,
        "depth_layers": d.depth_layers,
        "depth_coverage": _num(d.depth_coverage),
        "depth_resolved": d.depth_resolved,
        "geometric_edge_fraction": _num(d.geometric_edge_fraction),
        "surroundings_mapped": _num(d.surroundings_mapped),
        "at_coverage_edge": bool(d.at_coverage_edge),
        "width_method": d.width_method,
        "centroid_world_m": [float(x) for x in d.centroid_world],
        "normal_world": [float(x) for x in d.normal_world],
        "best_views": [int(i) for i in d.best_views[:5]],
    }


def step_properties(g: DepthStepFinding) -> dict:
    """A geometric finding (a depth step the classifier did not mark)."""
    return {
        "id": g.id,
        "class": "depth_step",
        "step_m": _num(g.step_m),
        "length_m": _num(g.length_m),
        "views": int(g.views),
        "centroid_world_m": [float(x) for x in g.centroid_world],
        "normal_world": [float(x) for x in g.normal_world],
    }


def write_geojson(path: Path | str, result: RegistrationResult) -> Path:
    """FeatureCollection: a Polygon (the outline; a Point without one) per defect and a LineString
    per depth step, [lon, lat, alt]; every feature's properties hold its centroid's `lat_deg`,
    `lon_deg` and `alt_m`."""
    feats = []
    for d in result.defects:
        if d.lat_deg is None:
            continue
        ring = [[lon, lat, alt] for lat, lon, alt in d.outline_wgs84]
        if len(ring) >= 3:
            geom = {"type": "Polygon", "coordinates": [[*ring, ring[0]]]}
        else:
            geom = {"type": "Point", "coordinates": [d.lon_deg, d.lat_deg, d.alt_m]}
        props = defect_properties(d) | {"lat_deg": d.lat_deg, "lon_deg": d.lon_deg, "alt_m": d.alt_m}
        feats.append({"type": "Feature", "id": d.id, "geometry": geom, "properties": props})
    if result.anchor is not None:
        for g in result.depth_steps:
            line = result.anchor.to_wgs84(g.outline_world if len(g.outline_world) >= 2 else g.centroid_world)
            coords = [[float(lon), float(lat), float(alt)] for lat, lon, alt in line]
            geom = (
                {"type": "LineString", "coordinates": coords}
                if len(coords) >= 2
                else {"type": "Point", "coordinates": coords[0]}
            )
            lat, lon, alt = (float(x) for x in result.anchor.to_wgs84(g.centroid_world)[0])
            props = step_properties(g) | {"lat_deg": lat, "lon_deg": lon, "alt_m": alt}
            feats.append({"type": "Feature", "id": g.id, "geometry": geom, "properties": props})
    doc = {"type": "FeatureCollection", "features": feats}
    if result.anchor is not None:
        a = result.anchor
        doc["anchor"] = {"lat_deg": a.lat_deg, "lon_deg": a.lon_deg, "alt_m": a.alt_m, "source": a.source}
    else:
        doc["note"] = "not georeferenced: " + (result.alignment.note if result.alignment else "no anchor")
    path = Path(path)
    path.write_text(json.dumps(doc, indent=1))
    return path


def write_csv(path: Path | str, result: RegistrationResult) -> Path:
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for d in result.defects:
            p = defect_properties(d)
            c = d.centroid_world
            row = {
                "x_m": c[0],
                "y_m": c[1],
                "z_m": c[2],
                "lat_deg": d.lat_deg,
                "lon_deg": d.lon_deg,
                "alt_m": d.alt_m,
                "kind": d.kind,
            } | p
            w.writerow(["" if row.get(k) is None else row[k] for k in CSV_COLUMNS])
        for g in result.depth_steps:
            c = g.centroid_world
            lat = lon = alt = None
            if result.anchor is not None:
                lat, lon, alt = map(float, result.anchor.to_wgs84(c)[0])
            row = step_properties(g) | {"kind": "depth_step", "x_m": c[0], "y_m": c[1], "z_m": c[2]}
            row |= {"lat_deg": lat, "lon_deg": lon, "alt_m": alt}
            w.writerow(["" if row.get(k) is None else row[k] for k in CSV_COLUMNS])
    return path


def write_summary(path: Path | str, result: RegistrationResult, extra: dict | None = None) -> Path:
    """registration.json: the defects (with outlines and cells), the views with their defect boxes,
    the map's size and the timings; read back by the review and the report."""
    doc = {
        "log": str(result.log_root) if result.log_root else None,
        "evidence": result.evidence,
        "classes": list(DEFECT_CLASSES),
        "map": {"cells": len(result.surface), "area_m2": result.surface.area_m2},
        "times_s_per_frame": result.times.per_frame(),
        "world_alignment": None if result.alignment is None else result.alignment.to_dict(),
        "frames": result.times.frames,
        "skipped_frames": result.skipped_frames,
        "anchor": None
        if result.anchor is None
        else {
            "lat_deg": result.anchor.lat_deg,
            "lon_deg": result.anchor.lon_deg,
            "alt_m": result.anchor.alt_m,
            "source": result.anchor.source,
        },
        "defects": [
            defect_properties(d)
            | {
                "lat_deg": d.lat_deg,
                "lon_deg": d.lon_deg,
                "alt_m": d.alt_m,
                "outline_world_m": np.asarray(d.outline_world).round(4).tolist(),
                "best_views": [int(i) for i in d.best_views[:5]],
            }
            for d in result.defects
        ],
        "depth_steps": [
            step_properties(g) | {"polyline_world_m": np.asarray(g.outline_world).round(4).tolist()}
            for g in result.depth_steps
        ],
        "views": [
            {
                "index": r.index,
                "t_ns": int(r.t_ns),
                "T_world_cam": np.asarray(r.T_world_cam).round(6).tolist(),
                "boxes": r.boxes.tolist(),
                "box_class": r.box_class.tolist(),
            }
            for r in result.views
        ],
    } | (extra or {})
    path = Path(path)
    path.write_text(json.dumps(doc, indent=1))
    return path


def write_outputs(out: Path | str, result: RegistrationResult, extra: dict | None = None) -> dict[str, Path]:
    """map.ply, defects.geojson, defects.csv, registration.json and trajectory_world.tum (the trajectory
    moved into the world frame the map is in) in `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    extra = dict(extra or {})
    if result.trajectory_world is not None:
        files["trajectory_world"] = out / "trajectory_world.tum"
        write_tum(files["trajectory_world"], result.trajectory_world)
        extra.setdefault("trajectory_world", str(files["trajectory_world"]))
    return {
        "map": write_map_ply(out / "map.ply", result),
        "geojson": write_geojson(out / "defects.geojson", result),
        "csv": write_csv(out / "defects.csv", result),
        "summary": write_summary(out / "registration.json", result, extra),
    } | files
