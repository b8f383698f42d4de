"""Structure-aware inspection patterns.

- Element scans (QGroundControl's Structure Scan): layers of closed paths around an element's
  footprint at the standoff distance, the camera perpendicular to each face and turning about
  the corners, the layer height from the vertical image footprint and the side overlap.
- Underside rows: parallel passes below an underside with the gimbal pitched up (+90 deg),
  spaced from the across-track footprint and the side overlap.

Every path is clipped to the parts that keep the clearance and the altitude limits; what the
clipping leaves uncovered is left to gap filling (flight/planner/gapfill.py).
"""

from __future__ import annotations

import numpy as np

from flight.planner.context import PlanContext
from flight.planner.passes import Pass, clip_polyline, face_pointing, offset_loop


def layer_heights(z_lo: float, z_hi: float, footprint_m: float, spacing_m: float) -> np.ndarray:
    """Centres of image bands of height `footprint_m`, at most `spacing_m` apart, covering [z_lo, z_hi]."""
    span = z_hi - z_lo
    if span <= footprint_m:
        return np.array([0.5 * (z_lo + z_hi)])
    n = int(np.ceil((span - footprint_m) / spacing_m - 1e-9)) + 1
    return np.linspace(z_lo + footprint_m / 2.0, z_hi - footprint_m / 2.0, n)


def trigger_distance_m(ctx: PlanContext) -> float:
    """Image spacing along a pass from the along-track footprint and the front overlap
    (and never closer than the camera's fastest trigger interval at inspection speed)."""
    pc = ctx.config.planner
    along = ctx.camera.footprint_m(ctx.standoff_m)[0]  # image width lies along the track
    d = along * (1.0 - pc.front_overlap)
    return max(d, ctx.camera.min_trigger_interval_s * pc.inspection_speed_m_s, 0.05)


def element_scan(ctx: PlanContext, element_index: int) -> list[Pass]:
    """Structure-scan layers around one element (its walls that are targets)."""
    pc = ctx.config.planner
    el = ctx.structure.elements[element_index]
    wall_ids = [s.index for s in ctx.surfaces if s.element == el.name and s.kind == "wall"]
    mask = np.isin(ctx.cells.surface, wall_ids)
    if not np.any(mask):
        return []
    z = ctx.cells.p[mask, 2]
    half = pc.cell_size_m / 2.0
    fp_v = ctx.camera.footprint_m(ctx.standoff_m)[1]
    heights = layer_heights(
        float(z.min()) - half, float(z.max()) + half, fp_v, fp_v * (1.0 - pc.side_overlap)
    )
    if pc.start_from_top:
        heights = heights[::-1]
    trigger = trigger_distance_m(ctx)
    out: list[Pass] = []
    for li, zk in enumerate(heights):
        loop, look, is_arc = offset_loop(
            el.footprint_xy, ctx.standoff_m, float(zk), np.radians(pc.corner_step_deg)
        )
        yaw, pitch, roi = face_pointing(loop[:-1], loop[1:], look, is_arc, 0.0, pc.corner_pointing == "roi")
        own = frozenset({element_index})
        runs = clip_polyline(
            loop, lambda q, o=own: ctx.feasible(q, o), step_m=pc.clearance_sample_m / 2, min_length_m=trigger
        )
        full = len(runs) == 1 and len(runs[0][0]) == len(loop) and np.allclose(runs[0][0], loop)
        if len(runs) >= 2:
            # a clipped loop: join the run that ends at the loop's end with the one that starts at its start
            first, last = runs[0], runs[-1]
            if np.allclose(first[0][0], loop[0]) and np.allclose(last[0][-1], loop[-1]):
                joined_pts = np.vstack([last[0], first[0][1:]])
                joined_seg = np.concatenate([last[1], first[1]])
                runs = [(joined_pts, joined_seg), *runs[1:-1]]
        for ri, (pts, seg) in enumerate(runs):
            out.append(
                Pass(
                    name=f"{el.name} layer {li + 1} z={zk:.2f}"
                    + (f" part {ri + 1}" if len(runs) > 1 else ""),
                    group=f"scan:{el.name}",
                    layer=li,
                    points=pts,
                    yaw=yaw[seg],
                    pitch=pitch[seg],
                    roi=roi[seg],
                    trigger_m=trigger,
                    speed_m_s=pc.inspection_speed_m_s,
                    closed=full,
                    kind="scan",
                    own=own,
                )
            )
    return out


def underside_rows(ctx: PlanContext, surface_index: int) -> list[Pass]:
    """Rows below one underside, camera pitched straight up (or as far as the gimbal allows)."""
    pc = ctx.config.planner
    s = ctx.surfaces[surface_index]
    mask = ctx.cells.surface == surface_index
    if not np.any(mask):
        return []
    p = ctx.cells.p[mask]
    ax = ctx.cells.t1[mask][0][:2]
    ay = np.array([-ax[1], ax[0]])
    u, v = p[:, :2] @ ax, p[:, :2] @ ay
    half = pc.cell_size_m / 2.0
    fp_across = ctx.camera.footprint_m(ctx.standoff_m)[0]  # image width across the track
    fp_along = ctx.camera.footprint_m(ctx.standoff_m)[1]
    rows_v = layer_heights(
        float(v.min()) - half, float(v.max()) + half, fp_across, fp_across * (1.0 - pc.side_overlap)
    )
    along = fp_along * (1.0 - pc.front_overlap)
    trigger = max(along, ctx.camera.min_trigger_interval_s * pc.inspection_speed_m_s, 0.05)
    pitch = ctx.camera.clamp_pitch(np.pi / 2)
    z_cam = s.z_lo - ctx.standoff_m
    yaw = float(np.arctan2(ax[1], ax[0]))
    ext = pc.pass_extension_fraction * fp_along
    own = frozenset({ctx.element_index(s.element)})
    out: list[Pass] = []
    for ri, vk in enumerate(rows_v):
        band = np.abs(v - vk) <= fp_across / 2.0
        if not np.any(band):
            continue
        u0, u1 = float(u[band].min()) - half - ext, float(u[band].max()) + half + ext
        a = u0 * ax + vk * ay
        b = u1 * ax + vk * ay
        line = np.array([[a[0], a[1], z_cam], [b[0], b[1], z_cam]])
        runs = clip_polyline(
            line, lambda q, o=own: ctx.feasible(q, o), step_m=pc.clearance_sample_m / 2, min_length_m=trigger
        )
        for pi, (pts, seg) in enumerate(runs):
            out.append(
                Pass(
                    name=f"{s.name} row {ri + 1}" + (f" part {pi + 1}" if len(runs) > 1 else ""),
                    group=f"under:{s.name}",
                    layer=ri,
                    points=pts,
                    yaw=np.full(len(seg), yaw),
                    pitch=np.full(len(seg), pitch),
                    roi=np.full((len(seg), 3), np.nan),
                    trigger_m=trigger,
                    speed_m_s=pc.inspection_speed_m_s,
                    kind="row",
                    own=own,
                )
            )
    return out


def structure_patterns(ctx: PlanContext) -> list[Pass]:
    """All element scans and underside rows of the structure."""
    passes: list[Pass] = []
    for i, el in enumerate(ctx.structure.elements):
        if el.inspect:
            passes.extend(element_scan(ctx, i))
    for s in ctx.surfaces:
        if s.kind == "underside":
            passes.extend(underside_rows(ctx, s.index))
    return passes
