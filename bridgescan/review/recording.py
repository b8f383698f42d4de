"""The Rerun recording of an inspection (`inspection.rrd`) with a blueprint.

Entity paths mirror the transform tree: `world` (ENU, z up) holds the map, the trajectory and the
defect regions; `world/camera` is the left camera's pose per frame with its pinhole and image below
it (`world/camera/image`, detection boxes in `world/camera/image/detections`). Time series live
under `plots/`, the text log under `log`. Timelines: `sensor_time` (the log's clock) and `frame`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bridgescan.review.outputs import CLASS_COLORS, RegistrationOutputs, vio_sigma
from flightlog import DEFECT_CLASSES, read_gray


def blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="3D map", origin="world"),
            rrb.Vertical(
                rrb.Spatial2DView(name="camera", origin="world/camera/image"),
                rrb.TimeSeriesView(name="VIO uncertainty and battery", origin="plots"),
                rrb.TextLogView(name="log", origin="log"),
                row_shares=[3, 2, 1],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


def _set_time(rec, t_ns: int, frame: int | None = None) -> None:
    rec.set_time("sensor_time", timestamp=np.datetime64(int(t_ns), "ns"))
    if frame is not None:
        rec.set_time("frame", sequence=int(frame))


def write_recording(
    outputs: RegistrationOutputs,
    path: Path | str | None = None,
    max_map_points: int = 400_000,
    image_step: int = 1,
) -> Path:
    """Write the recording; returns its path (default OUT/inspection.rrd)."""
    import rerun as rr

    path = Path(path) if path else outputs.folder / "inspection.rrd"
    rec = rr.RecordingStream("bridgescan_inspection")
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_map(rec, outputs, max_map_points)
    _log_defects(rec, outputs)
    _log_trajectory(rec, outputs)
    _log_camera(rec, outputs, image_step)
    _log_series(rec, outputs)
    _log_text(rec, outputs)
    rec.save(str(path), default_blueprint=blueprint())
    return path


def _log_map(rec, o: RegistrationOutputs, max_points: int) -> None:
    import rerun as rr

    idx = np.arange(len(o.map_xyz))
    if len(idx) > max_points:
        idx = np.random.default_rng(0).choice(idx, max_points, replace=False)
    gray = (np.clip(o.map_rgb[idx], 0, 1) * 255).astype(np.uint8)
    for c, name in enumerate(DEFECT_CLASSES):
        if c:
            gray[o.map_class[idx] == c] = CLASS_COLORS[name]
    rec.log("world/map", rr.Points3D(o.map_xyz[idx], colors=gray, radii=0.004), static=True)


def _log_defects(rec, o: RegistrationOutputs) -> None:
    import rerun as rr

    for d in o.defects:
        color = CLASS_COLORS.get(d["class"], (255, 255, 255))
        outline = np.asarray(d.get("outline_world_m") or [], float).reshape(-1, 3)
        label = _label(d)
        if len(outline) >= 2:
            rec.log(
                f"world/defects/{d['id']}",
                rr.LineStrips3D(
                    [np.vstack([outline, outline[:1]])], colors=[color], radii=0.004, labels=[label]
                ),
                static=True,
            )
        rec.log(
            f"world/defects/{d['id']}/centroid",
            rr.Points3D([d["centroid_world_m"]], colors=[color], radii=0.012, labels=[label]),
            static=True,
        )


def _label(d: dict) -> str:
    # cut by the map's coverage (registration/coverage.py): the figures are lower bounds
    edge = " (at the coverage edge: at least)" if d.get("at_coverage_edge") else ""
    if d["class"] == "spalling":
        depth = d.get("max_depth_m")
        return (
            f"{d['id']} spalling {d['area_m2'] * 1e4:.0f} cm² "
            + (f"{depth * 1e3:.0f} mm deep" if depth else "")
            + edge
        )
    width = d.get("max_width_m")
    return (
        f"{d['id']} crack {d.get('length_m') or 0:.2f} m"
        + (f" {width * 1e3:.1f} mm wide" if width else "")
        + edge
    )


def _log_trajectory(rec, o: RegistrationOutputs) -> None:
    import rerun as rr

    pts = None
    if o.traj is not None:
        pts = o.traj.p_world_body
    elif o.views:
        pts = np.array([np.asarray(v["T_world_cam"])[:3, 3] for v in o.views])
    if pts is not None and len(pts) >= 2:
        rec.log("world/trajectory", rr.LineStrips3D([pts], colors=[(80, 200, 255)], radii=0.01), static=True)


def _log_camera(rec, o: RegistrationOutputs, step: int) -> None:
    import rerun as rr

    cam = o.log.camera("cam0") if o.log is not None else None
    if cam is not None:
        rec.log(
            "world/camera/image",
            rr.Pinhole(
                image_from_camera=cam.K,
                resolution=[cam.width, cam.height],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.3,
            ),
            static=True,
        )
    stream = o.log.images("cam0") if o.log is not None else None
    for k, v in enumerate(o.views):
        if k % step:
            continue
        _set_time(rec, v["t_ns"], v["index"])
        T = np.asarray(v["T_world_cam"])
        rec.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        if stream is not None:
            i = stream.index_of(int(v["t_ns"]))
            if i is not None:
                img = read_gray(stream.path(i))
                rec.log("world/camera/image", rr.Image(img).compress(jpeg_quality=80))
        boxes = np.asarray(v.get("boxes") or [], float).reshape(-1, 4)
        cls = [DEFECT_CLASSES[c] for c in v.get("box_class") or []]
        rec.log(
            "world/camera/image/detections",
            rr.Boxes2D(
                array=boxes,
                array_format=rr.Box2DFormat.XYWH,
                colors=[CLASS_COLORS[c] for c in cls] or None,
                labels=cls or None,
            ),
        )


def _log_series(rec, o: RegistrationOutputs) -> None:
    import rerun as rr

    rec.log(
        "plots/vio_sigma_m",
        rr.SeriesLines(names="VIO position sigma (m)", colors=[(80, 200, 255)]),
        static=True,
    )
    rec.log("plots/battery_pct", rr.SeriesLines(names="battery (%)", colors=[(120, 220, 80)]), static=True)
    sig = vio_sigma(o.summary.get("trajectory"))
    if sig is not None:
        rec.send_columns(
            "plots/vio_sigma_m",
            indexes=[rr.TimeColumn("sensor_time", timestamp=sig[0].astype("datetime64[ns]"))],
            columns=rr.Scalars.columns(scalars=sig[1]),
        )
    tel = o.log.table("telemetry") if o.log is not None else None
    if tel and "battery_remaining_pct" in tel and len(tel["timestamp"]):
        t = tel["timestamp"].astype(np.int64)
        b = tel["battery_remaining_pct"].astype(float)
        ok = np.isfinite(b)
        if ok.any():
            rec.send_columns(
                "plots/battery_pct",
                indexes=[rr.TimeColumn("sensor_time", timestamp=t[ok].astype("datetime64[ns]"))],
                columns=rr.Scalars.columns(scalars=b[ok]),
            )


def _log_text(rec, o: RegistrationOutputs) -> None:
    import rerun as rr

    views = {v["index"]: v for v in o.views}
    if o.views:
        _set_time(rec, o.views[0]["t_ns"], o.views[0]["index"])
    rec.log(
        "log",
        rr.TextLog(
            f"registration of {len(o.views)} frames, {len(o.defects)} defects, "
            f"evidence: {o.summary.get('evidence')}",
            level=rr.TextLogLevel.INFO,
        ),
    )
    align = o.summary.get("world_alignment") or {}
    if align:
        level = rr.TextLogLevel.INFO if align.get("source") == "telemetry" else rr.TextLogLevel.WARN
        text = f"world frame: {align.get('source')}; {align.get('note', '')}"
        rec.log("log", rr.TextLog(text, level=level))
    for d in o.defects:
        best = d.get("best_views") or []
        if best and best[0] in views:
            v = views[best[0]]
            _set_time(rec, v["t_ns"], v["index"])
        rec.log("log", rr.TextLog(_label(d) + f", seen in {d['views']} views", level=rr.TextLogLevel.WARN))
