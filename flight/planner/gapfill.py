"""Gap filling: short extra passes for reachable cells the patterns leave with too few views.

Greedy set cover. Each round takes the uncovered cell with the most uncovered neighbours,
builds one short straight strip of images through each of its feasible viewpoints (from the
reachability analysis), pointing at the cell, flown across the line of sight, and keeps the
strip that brings the most uncovered area to the required number of views.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from flight.planner.context import PlanContext
from flight.planner.passes import Pass, clip_polyline
from flight.planner.reach import Reachability
from flight.planner.views import CameraPoses, view_pairs

MAX_CANDIDATES_PER_SEED = 16
NEIGHBOUR_RADIUS_M = 0.75


def _strip(
    ctx: PlanContext, v: np.ndarray, yaw: float, pitch: float, tangent: np.ndarray, own: frozenset[int]
) -> Pass | None:
    """A straight pass through viewpoint v across the line of sight, clipped to what is feasible."""
    pc = ctx.config.planner
    fp_w, _ = ctx.camera.footprint_m(ctx.standoff_m)
    if abs(np.cos(pitch)) > 0.2:
        d = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    else:
        d = np.array([tangent[0], tangent[1], 0.0])
        d /= max(np.linalg.norm(d), 1e-9)
    half = 0.5 * fp_w
    trigger = max(
        fp_w * (1.0 - pc.front_overlap), ctx.camera.min_trigger_interval_s * pc.inspection_speed_m_s, 0.05
    )
    best = None
    for direction in (d, np.array([0.0, 0.0, 1.0])):
        line = np.array([v - half * direction, v + half * direction])
        runs = clip_polyline(
            line, lambda q: ctx.feasible(q, own), step_m=pc.clearance_sample_m / 2, min_length_m=2 * trigger
        )
        for pts, _seg in runs:
            a, b = pts[0], pts[-1]
            ab = b - a
            t = float(np.dot(v - a, ab) / max(np.dot(ab, ab), 1e-12))
            if -1e-6 <= t <= 1 + 1e-6:
                best = np.array([a, b])
                break
        if best is not None:
            break
    if best is None:
        return None
    return Pass(
        name="gap",
        group="gap",
        layer=0,
        points=best,
        yaw=[yaw],
        pitch=[pitch],
        roi=np.full((1, 3), np.nan),
        trigger_m=trigger,
        speed_m_s=pc.inspection_speed_m_s,
        kind="gap",
        own=own,
    )


def fill_gaps(ctx: PlanContext, reach: Reachability, views: np.ndarray, start_index: int = 0) -> list[Pass]:
    """Extra passes until every reachable cell has `min_views` views (or nothing more helps)."""
    pc = ctx.config.planner
    cells = ctx.cells
    views = views.copy()
    need = reach.reachable & (views < pc.min_views)
    tried = np.zeros(len(cells), dtype=bool)
    order = np.argsort(reach.cand_cell, kind="stable")
    cand_sorted = reach.cand_cell[order]
    bounds = np.searchsorted(cand_sorted, np.arange(len(cells) + 1))
    out: list[Pass] = []
    rng = np.random.default_rng(0)
    while len(out) < pc.gap_fill_max_passes:
        open_cells = np.flatnonzero(need & ~tried)
        if len(open_cells) == 0:
            break
        sub = cells.subset(need)
        need_idx = np.flatnonzero(need)
        tree = cKDTree(sub.p)
        counts = np.array([len(x) for x in tree.query_ball_point(cells.p[open_cells], NEIGHBOUR_RADIUS_M)])
        seed = int(open_cells[int(np.argmax(counts))])
        own = frozenset({ctx.element_index(ctx.surfaces[int(cells.surface[seed])].element)})
        cand = order[bounds[seed] : bounds[seed + 1]]
        if len(cand) > MAX_CANDIDATES_PER_SEED:
            cand = rng.choice(cand, MAX_CANDIDATES_PER_SEED, replace=False)
        strips: list[Pass] = []
        for k in cand:
            s = _strip(
                ctx,
                reach.cand_p[k],
                float(reach.cand_yaw[k]),
                float(reach.cand_pitch[k]),
                cells.t1[seed],
                own,
            )
            if s is not None:
                strips.append(s)
        tried[seed] = True
        if not strips:
            continue
        poses = CameraPoses.concat([s.camera_poses(i) for i, s in enumerate(strips)])
        pi, ci, _ = view_pairs(ctx.geometry, ctx.camera, sub, poses, ctx.criteria, tree=tree)
        if len(pi) == 0:
            continue
        src = poses.source[pi]
        gains = np.zeros(len(strips))
        for j in range(len(strips)):
            hit = ci[src == j]
            if len(hit) == 0:
                continue
            add = np.bincount(hit, minlength=len(sub))
            full = (views[need_idx] + add) >= pc.min_views
            gains[j] = float(sub.area[full].sum())
        j = int(np.argmax(gains))
        if gains[j] <= 0:
            continue
        best = strips[j]
        hit = ci[src == j]
        views[need_idx] += np.bincount(hit, minlength=len(sub))
        need = reach.reachable & (views < pc.min_views)
        best.name = f"gap {start_index + len(out) + 1}"
        best.group = f"gap:{start_index + len(out) + 1}"
        out.append(best)
    return out
