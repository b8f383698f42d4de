"""Structure-aware inspection patterns.

- Element scans (QGroundControl's Structure Scan): layers of closed paths around an element's
  footprint at the standoff distance, the camera perpendicular to each face and turning about
  the corners, the layer height from the vertical sharp footprint and the side overlap.
- Underside rows: parallel passes below an underside with the gimbal pitched up (+90 deg),
  spaced from the across-track sharp footprint and the side overlap.

Footprints and overlaps are those of the sharp part of the image (at or below the target GSD
through the lens distortion), not of the whole image.

Every path is clipped to the parts that keep the clearance and the altitude limits; what the
clipping leaves uncovered is left to gap filling (flight/planner/gapfill.py).
"""

from __future__ import annotations

import numpy as np

from flight.planner.context import PlanContext
from flight.planner.passes import Pass, clip_polyline, face_pointing, offset_loop, trim_ends


def layer_heights(z_lo: float, z_hi: float, footprint_m: float, spacing_m: float) -> np.ndarray:
    """Centres of image bands of height `footprint_m`, at most `spacing_m` apart, covering [z_lo, z_hi]."""
    span = z_hi - z_lo
    if span <= footprint_m:
        return np.array([0.5 * (z_lo + z_hi)])
    n = int(np.ceil((span - footprint_m) / spacing_m - 1e-9)) + 1
    return np.linspace(z_lo + footprint_m / 2.0, z_hi - footprint_m / 2.0, n)


def sharp_footprint_m(ctx: PlanContext) -> tuple[float, float]:
    """(width, height) of the part of an image taken at the standoff that is at or below the
    target GSD (flight/camera.py): what the overlaps apply to."""
    return ctx.sharp_footprint_m


def trigger_distance_m(ctx: PlanContext) -> float:
    """Image spacing along a pass from the along-track sharp footprint and the front overlap
    (and never closer than the camera's fastest trigger interval at inspection speed)."""
    pc = ctx.config.planner
    along = sharp_footprint_m(ctx)[0]  # image width lies along the track
    d = along * (1.0 - pc.front_overlap)
    return max(d, ctx.camera.min_trigger_interval_s * pc.inspection_speed_m_s, 0.05)


def element_scan(ctx: PlanContext, element_index: int) -> list[Pass]:
    """Structure-scan layers around one element (its walls that are targets)."""
    pc = ctx.config.planner
    el = ctx.structure.elements[element_index]
    walls = [s for s in ctx.surfaces if s.element == el.name and s.kind == "wall"]
    mask = np.isin(ctx.cells.surface, [s.index for s in walls])
    if not np.any(mask):
        return []
    selected = sorted({s.edge for s in walls if np.any(ctx.cells.surface[mask] == s.index)})
    z = ctx.cells.p[mask, 2]
    half = pc.cell_size_m / 2.0
    fp_v = sharp_footprint_m(ctx)[1]
    heights = layer_heights(
        float(z.min()) - half, float(z.max()) + half, fp_v, fp_v * (1.0 - pc.side_overlap)
    )
    if pc.start_from_top:
        heights = heights[::-1]
    trigger = trigger_distance_m(ctx)
    out: list[Pass] = []
    layers = list(enumerate(heights))
    if pc.revisit_first_layer and len(layers) > 1:
        layers.append((0, heights[0]))  # the first layer again at the end: the scan sees its start again
    for order, (li, zk) in enumerate(layers):
        loop, look, is_arc, seg_walls = offset_loop(
            el.footprint_xy, ctx.standoff_m, float(zk), np.radians(pc.corner_step_deg)
        )
        yaw, pitch, roi = face_pointing(loop[:-1], loop[1:], look, is_arc, 0.0, pc.corner_pointing == "roi")
        own = ctx.own_group(element_index)
        step = pc.clearance_sample_m / 2

        def stop_ok(q: np.ndarray, o: frozenset[int] = own) -> np.ndarray:
            return ctx.feasible(q, o)

        wanted = np.isin(seg_walls, selected).any(axis=1)
        if np.all(wanted):
            runs = clip_polyline(loop, ctx.feasible_path, step_m=step, min_length_m=trigger)
        else:  # some walls are not asked for: fly only the stretches that look at those that are
            runs = []
            for pts, segs in _wanted_stretches(loop, wanted):
                for sub_pts, sub_seg in clip_polyline(
                    pts, ctx.feasible_path, step_m=step, min_length_m=trigger
                ):
                    runs.append((sub_pts, segs[sub_seg]))
        full = len(runs) == 1 and len(runs[0][0]) == len(loop) and np.allclose(runs[0][0], loop)
        starts: tuple[int, ...] | None = None
        if full:
            stops = np.flatnonzero(stop_ok(loop[:-1]))
            if len(stops) == 0:
                full = False
            elif len(stops) < len(loop) - 1:
                starts = tuple(int(v) for v in stops)
        if len(runs) >= 2 and np.all(wanted):
            # a clipped loop: join the run that ends at the loop's end with the one that starts at its start
            first, last = runs[0], runs[-1]
            if np.allclose(first[0][0], loop[0]) and np.allclose(last[0][-1], loop[-1]):
                joined_pts = np.vstack([last[0], first[0][1:]])
                joined_seg = np.concatenate([last[1], first[1]])
                runs = [(joined_pts, joined_seg), *runs[1:-1]]
        if not full:  # open runs: the vehicle stops at both ends
            runs = [r for r in (trim_ends(p, s, stop_ok, step, trigger) for p, s in runs) if r is not None]
        for ri, (pts, seg) in enumerate(runs):
            out.append(
                Pass(
                    name=f"{el.name} layer {li + 1} z={zk:.2f}"
                    + (" (revisit)" if order >= len(heights) else "")
                    + (f" part {ri + 1}" if len(runs) > 1 else ""),
                    group=f"scan:{el.name}",
                    layer=order,
                    points=pts,
                    yaw=yaw[seg],
                    pitch=pitch[seg],
                    roi=roi[seg],
                    trigger_m=trigger,
                    speed_m_s=pc.inspection_speed_m_s,
                    closed=full,
                    kind="scan",
                    own=own,
                    start_vertices=starts if full else None,
                )
            )
    return out


def _wanted_stretches(loop: np.ndarray, wanted: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The maximal stretches of a closed loop (K+1, 3) made of wanted segments (K,), each as
    (points, loop segment index of each of its segments), following the loop round its start."""
    k = len(wanted)
    if not np.any(wanted):
        return []
    first = int(np.flatnonzero(~wanted)[0])  # start right after an unwanted segment
    order = (np.arange(k) + first + 1) % k
    out, cur = [], []
    for j in order:
        if wanted[j]:
            cur.append(j)
        elif cur:
            out.append(cur)
            cur = []
    if cur:
        out.append(cur)
    return [(np.vstack([loop[segs], loop[segs[-1] + 1]]), np.asarray(segs, dtype=np.int64)) for segs in out]


ROW_BAND_STEP_M = 0.05  # across-track resolution of the search for where rows can fly
ROW_BAND_SAMPLE_M = 0.25  # along-track sampling of that search
ROW_BAND_MIN_SHARE = 0.5  # a row position counts when this share of the best one's length is free


def _row_band(
    ctx: PlanContext,
    ax: np.ndarray,
    ay: np.ndarray,
    u_range: tuple[float, float],
    z: float,
    wanted: tuple[float, float],
) -> tuple[float, float]:
    """The across-track range [lo, hi] of row centres to use: the `wanted` range (first and
    last rows a footprint inside the cells' edges) narrowed to where rows can fly for a good
    part of their length, so the outermost rows run as close to a wall beside the underside
    as the clearance allows instead of being dropped."""
    w_lo, w_hi = wanted
    if w_hi < w_lo:
        w_lo = w_hi = 0.5 * (w_lo + w_hi)
    pad = 0.5 * ctx.sharp_footprint_m[0]
    vs = np.arange(w_lo - pad, w_hi + pad + 1e-9, ROW_BAND_STEP_M)
    us = np.arange(u_range[0], u_range[1] + 1e-9, ROW_BAND_SAMPLE_M)
    V, U = np.meshgrid(vs, us, indexing="ij")
    xy = U.ravel()[:, None] * ax + V.ravel()[:, None] * ay
    ok = ctx.feasible_path(np.column_stack([xy, np.full(len(xy), z)])).reshape(V.shape)
    share = ok.mean(axis=1)
    good = vs[share >= ROW_BAND_MIN_SHARE * share.max()] if share.max() > 0 else vs
    lo, hi = max(w_lo, float(good.min())), min(w_hi, float(good.max()))
    if hi < lo:
        lo = hi = float(np.clip(0.5 * (w_lo + w_hi), good.min(), good.max()))
    return lo, hi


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
    fp_across, fp_along = sharp_footprint_m(ctx)  # image width across the track
    z_cam = s.z_lo - ctx.standoff_m
    ext = pc.pass_extension_fraction * fp_along
    lo, hi = _row_band(
        ctx,
        ax,
        ay,
        (float(u.min()) - half - ext, float(u.max()) + half + ext),
        z_cam,
        (float(v.min()) - half + fp_across / 2.0, float(v.max()) + half - fp_across / 2.0),
    )
    rows_v = layer_heights(
        lo - fp_across / 2.0, hi + fp_across / 2.0, fp_across, fp_across * (1.0 - pc.side_overlap)
    )
    along = fp_along * (1.0 - pc.front_overlap)
    trigger = max(along, ctx.camera.min_trigger_interval_s * pc.inspection_speed_m_s, 0.05)
    pitch = ctx.camera.clamp_pitch(np.pi / 2)
    yaw = float(np.arctan2(ax[1], ax[0]))
    own = ctx.own_group(ctx.element_index(s.element))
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
            line,
            ctx.feasible_path,
            step_m=pc.clearance_sample_m / 2,
            min_length_m=trigger,
            end_ok=lambda q, o=own: ctx.feasible(q, o),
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
