"""Gap filling: extra passes for reachable cells the patterns leave with too few views.

Greedy set cover. Each round takes the uncovered cell with the most uncovered neighbours and,
through each of its feasible viewpoints (from the reachability analysis), lays a straight
strip with the camera held on the cell's direction: across the line of sight or vertical, as
long as it stays feasible (up to MAX_STRIP_HALF_M each way), so one strip can follow a whole
re-entrant corner with an oblique view. It keeps the strip that brings the most uncovered
area to the required number of views, cut back to the stretch whose images helped and
ended where the vehicle may stop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flight.planner.context import PlanContext
from flight.planner.passes import Pass
from flight.planner.reach import Reachability
from flight.planner.surfaces import SurfaceCells
from flight.planner.views import CameraPoses, view_pairs

MAX_CANDIDATES_PER_SEED = 6
NEIGHBOUR_RADIUS_M = 0.75
MAX_STRIP_HALF_M = 6.0  # how far a gap strip may run each way from its viewpoint
STOP_SAMPLE_EVERY = 4  # stop places are looked for at every 4th sample of a strip
MIN_STRIP_STATIONS = 2  # a strip shorter than a footprint runs at least two trigger distances


@dataclass
class _Line:
    """A candidate strip: the feasible stretch of a line through viewpoint v."""

    v: np.ndarray  # (3,) the viewpoint
    d: np.ndarray  # (3,) unit direction
    s: np.ndarray  # (K,) offsets along d of the samples, increasing, v at 0
    stop: np.ndarray  # (K,) where the vehicle may stop
    yaw: float
    pitch: float
    half_m: float  # half the sharp footprint: the strip spans [-half, half] where it can
    min_length_m: float  # the shortest useful strip (a few image stations)

    def span(self, lo: float, hi: float) -> tuple[float, float] | None:
        """The shortest stretch [a, b] with stop ends covering [min(lo, -half), max(hi, half)],
        cut to the stretch where the vehicle may stop at all (a strip in a bay shorter than a
        footprint), or None when that leaves less than `min_length_m` or loses the viewpoint."""
        stops = self.s[self.stop]
        if not len(stops):
            return None
        lo = max(min(lo, -self.half_m), float(stops.min()))
        hi = min(max(hi, self.half_m), float(stops.max()))
        left = float(stops[stops <= lo + 1e-9].max())
        right_ok = stops[stops >= max(hi, left + self.min_length_m) - 1e-9]
        if not len(right_ok):
            return None
        right = float(right_ok.min())
        if left > self.half_m or right < -self.half_m:  # the viewpoint's cell would leave the images
            return None
        return left, right

    def full_span(self) -> tuple[float, float] | None:
        """The longest stretch with stop ends around the viewpoint."""
        if self.span(0.0, 0.0) is None:
            return None
        stops = self.s[self.stop]
        left = stops[stops <= self.half_m + 1e-9].min()
        right = stops[stops >= -self.half_m - 1e-9].max()
        return float(left), float(right)


def _line(
    ctx: PlanContext, v: np.ndarray, yaw: float, pitch: float, tangent: np.ndarray, own: frozenset[int]
) -> _Line | None:
    """The feasible line through viewpoint v (across the line of sight, else vertical) with
    the camera on the cell, or None when no such line lets the vehicle stop on both sides."""
    pc = ctx.config.planner
    fp_w, _ = ctx.sharp_footprint_m
    if abs(np.cos(pitch)) > 0.2:
        d = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    else:
        d = np.array([tangent[0], tangent[1], 0.0])
        d /= max(np.linalg.norm(d), 1e-9)
    half = 0.5 * fp_w
    min_length = MIN_STRIP_STATIONS * _trigger_m(ctx, fp_w)
    step = pc.clearance_sample_m  # samples keep min clearance + step: the segments keep half a step more
    s = np.arange(-MAX_STRIP_HALF_M, MAX_STRIP_HALF_M + 1e-9, step)
    centre = int(np.argmin(np.abs(s)))
    s = s - s[centre]
    for direction in (d, np.array([0.0, 0.0, 1.0])):
        p = v + s[:, None] * direction
        ok = ctx.feasible_path(p)
        if not ok[centre]:
            continue
        bad = np.flatnonzero(~ok)
        lo = bad[bad < centre].max() + 1 if np.any(bad < centre) else 0
        hi = bad[bad > centre].min() - 1 if np.any(bad > centre) else len(s) - 1
        stop = np.zeros(hi + 1 - lo, dtype=bool)
        probe = np.unique(np.r_[np.arange(0, hi + 1 - lo, STOP_SAMPLE_EVERY), hi - lo])
        stop[probe] = ctx.feasible(p[lo : hi + 1][probe], own)
        line = _Line(v, direction, s[lo : hi + 1], stop, yaw, pitch, half, min_length)
        if line.full_span() is not None:
            return line
    return None


def _trigger_m(ctx: PlanContext, footprint_w_m: float) -> float:
    pc = ctx.config.planner
    return max(
        footprint_w_m * (1.0 - pc.front_overlap),
        ctx.camera.min_trigger_interval_s * pc.inspection_speed_m_s,
        0.05,
    )


def _strip(ctx: PlanContext, line: _Line, a: float, b: float, own: frozenset[int]) -> Pass:
    pc = ctx.config.planner
    trigger = _trigger_m(ctx, 2.0 * line.half_m)
    return Pass(
        name="gap",
        group="gap",
        layer=0,
        points=np.array([line.v + a * line.d, line.v + b * line.d]),
        yaw=[line.yaw],
        pitch=[line.pitch],
        roi=np.full((1, 3), np.nan),
        trigger_m=trigger,
        speed_m_s=pc.inspection_speed_m_s,
        kind="gap",
        own=own,
    )


def _helpful_span(
    ctx: PlanContext,
    line: _Line,
    strip: Pass,
    sub: SurfaceCells,
    tree: cKDTree,
    need_views: np.ndarray,
) -> tuple[float, float] | None:
    """The stretch of a strip whose images bring cells to the required views, with stop ends."""
    poses = strip.camera_poses(0)
    pi, ci, _ = view_pairs(ctx.geometry, ctx.camera, sub, poses, ctx.criteria, tree=tree)
    if len(pi) == 0:
        return None
    add = np.bincount(ci, minlength=len(sub))
    done = add >= need_views
    useful = np.unique(pi[done[ci]])
    if len(useful) == 0:
        return None
    along = (poses.p[useful] - line.v) @ line.d
    return line.span(float(along.min()), float(along.max()))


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
        own = ctx.own_group(ctx.element_index(ctx.surfaces[int(cells.surface[seed])].element))
        cand = order[bounds[seed] : bounds[seed + 1]]
        if len(cand) > MAX_CANDIDATES_PER_SEED:
            cand = rng.choice(cand, MAX_CANDIDATES_PER_SEED, replace=False)
        lines: list[_Line] = []
        strips: list[Pass] = []
        for k in cand:
            line = _line(
                ctx,
                reach.cand_p[k],
                float(reach.cand_yaw[k]),
                float(reach.cand_pitch[k]),
                cells.t1[seed],
                own,
            )
            if line is not None:
                lines.append(line)
                strips.append(_strip(ctx, line, *line.full_span(), own))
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
        span = _helpful_span(ctx, lines[j], strips[j], sub, tree, pc.min_views - views[need_idx])
        best = _strip(ctx, lines[j], *span, own) if span is not None else strips[j]
        _, bc, _ = view_pairs(ctx.geometry, ctx.camera, sub, best.camera_poses(0), ctx.criteria, tree=tree)
        views[need_idx] += np.bincount(bc, minlength=len(sub))
        need = reach.reachable & (views < pc.min_views)
        best.name = f"gap {start_index + len(out) + 1}"
        best.group = f"gap:{start_index + len(out) + 1}"
        out.append(best)
    return out
