"""Evaluation of registered defects against a simulated log's ground truth (defects_gt.json).

Matching rule:
- A true defect is *in scope* when it is measurable at the flown GSD (spall extent >= 5 cm, crack
  max width >= 1 mm) and *in view at the planned GSD*: a spall's centroid lies within `view_tol_m`
  (plus its depth: the centroid is on the original surface, the map there is the cavity's floor)
  of a *seen* map cell, or seen cells cover at least `min_opening_seen` of its opening (points
  inside its outline within `opening_cover_m`, along the face, of a seen cell within its depth plus
  `view_tol_m` of the face: a map locally shifted by the trajectory still shows it); for a crack,
  at least `min_crack_in_view_m` of its polylines (the shortest crack registration reports) at least
  `min_crack_width_m` wide lies within `view_tol_m` of seen cells (a crack 2 mm wide in its middle
  and seen only along a 0.5 mm tail is not in view). A cell is seen when at least
  `min_views` views classified it and at least `min_views` views hit it at a GSD (range / focal
  length) no coarser than `max_gsd_factor` x the planned GSD (the mission plan's standoff / the
  focal length); a log without a plan has no GSD limit. Defects in view only beyond that GSD (seen
  from afar, at the coverage's edge) are counted apart (`beyond_planned_gsd` in the summary).
- A region *matches* a true defect of the same class when at least half of its cells lie near the
  defect: for a spall within `extent/2 + near_m` of its centroid and `near_m` of its surface plane,
  for a crack within `near_m` of its polylines. A defect is found when a region matches it.
  `near_m` is the issue's position target (5 cm): a region placed within it is that defect (its
  position error is reported), one placed farther is a false region and the defect a miss.
- A region that matches no true defect (in scope or not) is a false region.
- Errors are taken from the largest region matched to each found defect: position (spall centroid
  distance; a crack's centroid to that of the part of its polylines within `near_m` of its cells),
  relative area, max depth, volume, crack length (signed relative errors in `Match`; the summary
  gives the median of their magnitudes and, as `*_bias`, their signed median). A curved crack's
  own centroid lies off its line (one simulated crack's 9.5 cm): its distance to the line would
  read a region placed right that far off.
- A found defect is *cut by the coverage* when the map (cells classified in enough views, at any
  GSD) has under `min_measured_share` of the face around its true outline (spall: the ring of
  registration/coverage.py, 4 cm outside it) or of its length (crack): the flight mapped part of
  it, and no registration of those images can give its whole area, volume, length or centroid.
  (Not the share of its opening: on one flown demo 18% of a spall's opening had no map cell within
  1.5 cm while the face around it was mapped, and its area read -2%.) It counts for recall; its
  errors are kept in `Match` but left out of the summary's error figures, which are those of the
  defects measured whole. `cut_flagged` says how many of them the registration marked
  `at_coverage_edge` (registration/coverage.py), `whole_flagged` how many defects measured whole
  it marked.

Two frames (`Evaluation.summary["frames"]` says which is which):
- *map* (map-relative accuracy, what the <= 5 cm target is about): the estimated trajectory is
  aligned to the ground truth with SE(3) (Umeyama, evo) and the map and defects moved with it;
  matching, recall and the `position_error_*` figures are taken here whenever the log has ground
  truth poses.
- *world* (absolute, limited by the GPS that tied the trajectory to the world): defect positions
  as registered, against the true world positions: `world_position_error_*`. None when the world
  frame is only the VIO frame (no telemetry).

The trajectory's share of a found defect's map-relative position error (`pose_shift_m`): where
the estimated camera poses put the defect's texture. Each of the region's best views sees the true
defect (spall centroid, crack polyline vertices) through its true pose; the same pixels cast with
the estimated pose (in the map frame) land on the defect's plane shifted along it; the median
shift over the views is what no registration of those images can remove (the map, built with the
same poses, shows no such shift on a flat face).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.path import Path as MplPath
from scipy.spatial import cKDTree

from flightlog import CameraCalibration, DefectsTruth, DefectTruth, FlightLog, Trajectory
from registration.config import CoverageConfig, RegionConfig
from registration.coverage import mapped_on_plane, ring_mapped
from registration.pipeline import RegistrationResult
from registration.relief import plane_of
from registration.vote import ViewRecord


@dataclass
class EvaluationConfig:
    min_spall_extent_m: float = 0.05
    min_crack_width_m: float = 0.001
    view_tol_m: float = 0.03
    near_m: float = 0.05  # the position target (module docstring)
    min_views: int = 2
    # the shortest crack registration reports (RegionConfig's default)
    min_crack_in_view_m: float = RegionConfig.model_fields["min_crack_length_m"].default
    # seen cells need views no coarser than this x the planned GSD (None: any GSD); the planner
    # flies at its standoff and accepts views to 1/standoff_fraction (1.18) x it on the optical axis
    max_gsd_factor: float | None = 1.5
    min_opening_seen: float = 0.5  # a spall whose opening is seen this much is in view
    opening_cover_m: float = 0.015  # a seen cell covers the opening this far around it (1.5 voxels)
    # a found defect is measured whole when the map (classified cells, any GSD) has this share of
    # the face around it (spall) or of its length (crack); the others are cut by the flight's
    # coverage, and their position, area, depth, volume and length errors are reported apart
    # (module docstring)
    min_measured_share: float = 0.9
    coverage: CoverageConfig = field(default_factory=CoverageConfig)  # the ring around a spall


@dataclass
class Match:
    truth_id: str
    kind: str
    in_scope: bool
    found: bool
    region_id: str | None = None
    in_view_any_gsd: bool = False  # in view when views at any GSD count (`in_scope` needs the planned one)
    position_error_m: float | None = None  # map-relative (or world, when there is no ground truth)
    world_position_error_m: float | None = None  # absolute, in the world frame
    area_rel_error: float | None = None
    max_depth_rel_error: float | None = None
    mean_depth_rel_error: float | None = None
    volume_rel_error: float | None = None
    length_rel_error: float | None = None
    width_error_m: float | None = None
    pose_shift_m: float | None = None  # the trajectory's share of the position error (module docstring)
    mapped_share: float | None = None  # share of the face around it (spall) or of its length (crack) mapped
    cut_by_coverage: bool = False  # found, but under `min_measured_share` of it mapped
    flagged_at_edge: bool | None = None  # the matched region's `at_coverage_edge`


@dataclass
class Evaluation:
    matches: list[Match]
    false_regions: list[str]
    surface_area_m2: float
    summary: dict = field(default_factory=dict)
    frame: str = "world"  # where matching and `position_error_m` were taken: "map" or "world"
    T_true_world: np.ndarray | None = None  # the SE(3) alignment of the map frame
    world_frame: str = "world"  # the registration's world: telemetry, trajectory or vio
    depth_steps_true: list[str] = field(default_factory=list)  # geometric findings on a true defect
    depth_steps_false: list[str] = field(default_factory=list)  # ... and the others
    planned_gsd_m: float | None = None  # the plan's GSD in the registered camera (m/px)
    max_gsd_m: float | None = None  # the coarsest GSD a seen cell's views may have


def map_alignment(traj_world: Trajectory, groundtruth: Trajectory) -> np.ndarray | None:
    """T_true_world (4x4): the SE(3) that best maps the estimated trajectory onto the ground truth
    at the same times (Umeyama without scale, evo), or None with too little overlap."""
    from evo.core.geometry import umeyama_alignment

    t = traj_world.t_ns
    t = t[(t >= groundtruth.t_ns[0]) & (t <= groundtruth.t_ns[-1])]
    if len(t) < 3:
        return None
    est = traj_world.interpolate(t).p_world_body
    true = groundtruth.interpolate(t).p_world_body
    if np.linalg.matrix_rank(est - est.mean(0), tol=1e-3) < 2:
        return None
    R, tr, _ = umeyama_alignment(est.T, true.T, with_scale=False)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, tr
    return T


def _moved(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, float)
    return p @ T[:3, :3].T + T[:3, 3]


def _polylines(d: DefectTruth) -> list[np.ndarray]:
    """A crack's branches, each (M, 3) in the truth's frame."""
    return [np.asarray(p, float).reshape(-1, 3) for p in d.polylines_world]


def _segment_lengths(line: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(line, axis=0), axis=1)


def _points(d: DefectTruth) -> np.ndarray:
    if d.kind == "crack" and d.polylines_world:
        return np.concatenate(_polylines(d))
    return np.asarray(d.centroid_world, float).reshape(1, 3)


def crack_part_centroid(d: DefectTruth, cells_xyz: np.ndarray, near_m: float) -> np.ndarray | None:
    """The centroid of the part of a true crack that a region covers (the polylines' length within
    `near_m` of its cells, in the truth's frame), or None where no part is that near."""
    lines = _polylines(d)
    if not lines:
        return None
    mids = np.concatenate([0.5 * (p[1:] + p[:-1]) for p in lines])
    length = np.concatenate([_segment_lengths(p) for p in lines])
    near = cKDTree(np.asarray(cells_xyz, float).reshape(-1, 3)).query(mids)[0] <= near_m
    if length[near].sum() <= 0:
        return None
    return (mids[near] * length[near, None]).sum(axis=0) / length[near].sum()


def _crack_offset_m(d: DefectTruth, part: np.ndarray | None, centroid: np.ndarray) -> float:
    c = np.asarray(centroid, float)
    if part is None:
        return float(cKDTree(_points(d)).query(c)[0])
    return float(np.linalg.norm(c - part))


def seen_length_m(
    d: DefectTruth,
    seen_tree: cKDTree,
    tol_m: float,
    across_m: float | None = None,
    min_width_m: float | None = None,
) -> float:
    """Length of a crack's polylines whose segments have both ends within tol_m of a seen cell (with
    `across_m`: within tol_m along the crack's face and across_m across it, `coverage.mapped_on_plane`;
    the polylines lie on the face, the plane through its centroid). With `min_width_m`, only segments
    that wide (the mean of their ends' widths; all of them where the truth gives no widths)."""
    face = plane_of(d.normal_world, d.centroid_world) if across_m is not None else None
    total = 0.0
    for i, p in enumerate(_polylines(d)):
        if face is None:
            near = seen_tree.query(p)[0] <= tol_m
        else:
            near = mapped_on_plane(face.to_2d(p), face, seen_tree, tol_m, across_m)
        counted = near[:-1] & near[1:]
        if min_width_m is not None and i < len(d.widths_m) and len(d.widths_m[i]) == len(p):
            w = np.asarray(d.widths_m[i], float)
            counted &= 0.5 * (w[:-1] + w[1:]) >= min_width_m
        total += float(_segment_lengths(p)[counted].sum())
    return total


def opening_seen_fraction(
    d: DefectTruth, seen_tree: cKDTree, cfg: EvaluationConfig, step_m: float = 0.005
) -> float:
    """Share of a spall's opening (a `step_m` grid inside its outline) within `opening_cover_m`,
    along the face, of a seen cell no farther from the face than its depth plus `view_tol_m`."""
    if len(d.outline_world) < 3:
        return 0.0
    face = plane_of(d.normal_world, d.centroid_world)
    outline = face.to_2d(np.asarray(d.outline_world, float))
    lo, hi = outline.min(axis=0), outline.max(axis=0)
    g = np.stack(np.meshgrid(np.arange(lo[0], hi[0], step_m), np.arange(lo[1], hi[1], step_m)), -1).reshape(
        -1, 2
    )
    g = g[MplPath(outline).contains_points(g)]
    if len(g) == 0:
        return 0.0
    tol = (d.max_depth_m or 0.0) + cfg.view_tol_m
    return float(np.mean(mapped_on_plane(g, face, seen_tree, cfg.opening_cover_m, tol)))


def mapped_share(d: DefectTruth, tree: cKDTree | None, cfg: EvaluationConfig) -> float:
    """Share of the face around a true spall's outline (the share of `coverage.ring_mapped`, map cells
    within `view_tol_m` plus its depth of the face) or of a crack's length with map cells of `tree`
    within `view_tol_m` along the face and twice that across it, at both ends of a segment."""
    if tree is None:
        return 0.0
    if d.kind == "crack":
        # the map is moved into the true frame: a locally wrong trajectory can put the face a few cm
        # off the true one (the demo flight's crack01: 2.3-3.3 cm), not along it
        total = sum(float(_segment_lengths(p).sum()) for p in _polylines(d))
        seen = seen_length_m(d, tree, cfg.view_tol_m, 2 * cfg.view_tol_m)
        return seen / total if total > 0 else 0.0
    if len(d.outline_world) < 3:
        return 0.0
    # the map is moved into the true frame: a locally wrong trajectory can put the face a few cm
    # off the true one, so the ring is sought along the face within the in-view rule's tolerance
    tol = cfg.view_tol_m + (d.max_depth_m or 0.0)
    return ring_mapped(d.outline_world, d.normal_world, d.centroid_world, tree, cfg.coverage, tol)[0]


def in_view(d: DefectTruth, seen_tree: cKDTree | None, cfg: EvaluationConfig) -> bool:
    """Whether a true defect lies on the map where enough views classified it (module docstring)."""
    if seen_tree is None:
        return False
    if d.kind == "crack" and d.polylines_world:
        seen = seen_length_m(d, seen_tree, cfg.view_tol_m, min_width_m=cfg.min_crack_width_m)
        return seen >= cfg.min_crack_in_view_m
    # a spall's centroid is on the original surface; the map there is the cavity's floor
    tol = cfg.view_tol_m + ((d.max_depth_m or 0.0) if d.kind == "spalling" else 0.0)
    if np.any(seen_tree.query(_points(d))[0] <= tol):
        return True
    return d.kind == "spalling" and opening_seen_fraction(d, seen_tree, cfg) >= cfg.min_opening_seen


def plan_standoff_m(path: Path | None) -> float | None:
    """The standoff (m) a bridgescan mission plan was planned for (None without one in the file;
    a malformed file raises PlanFileError naming it)."""
    if path is None:
        return None
    from flight.mission.qgc_plan import read_plan

    standoff = (read_plan(path).extra.get("summary") or {}).get("standoff_m")
    return float(standoff) if standoff else None


def planned_gsd_m(flight: FlightLog | None, focal_px: float | None) -> float | None:
    """The GSD the mission was planned for in the registered camera: the plan's standoff over the
    views' focal length (m/px); None without a log, a plan with a standoff, or a focal length."""
    if flight is None or focal_px is None:
        return None
    standoff = plan_standoff_m(flight.mission_plan_path)
    return standoff / focal_px if standoff else None


def views_within_gsd(views: list[ViewRecord], n_cells: int, focal_px: float, max_gsd_m: float) -> np.ndarray:
    """(N,) per cell, the views that hit it at a GSD (range / focal) no coarser than `max_gsd_m`."""
    count = np.zeros(n_cells, np.int64)
    for r in views:
        np.add.at(count, r.cells[r.range_m / focal_px <= max_gsd_m], 1)
    return count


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
    return float((a - b) / abs(b))


def _groundtruth(flight: FlightLog | None) -> Trajectory | None:
    return flight.groundtruth.trajectory if flight is not None and flight.has_groundtruth else None


def true_camera_poses(
    views: list[ViewRecord], groundtruth: Trajectory, T_body_cam: np.ndarray
) -> dict[int, np.ndarray]:
    """T_world_cam (4, 4) of each view within the ground truth's time span, by view index."""
    inside = [v for v in views if groundtruth.t_ns[0] <= v.t_ns <= groundtruth.t_ns[-1]]
    if not inside:
        return {}
    T = groundtruth.interpolate(np.array([v.t_ns for v in inside])).matrices() @ T_body_cam
    return {v.index: T[k] for k, v in enumerate(inside)}


def pose_shift_m(
    d: DefectTruth,
    views: list[ViewRecord],
    true_T_world_cam: dict[int, np.ndarray],
    cam: CameraCalibration,
    T_true_world: np.ndarray,
    max_incidence_deg: float = 60.0,
) -> float | None:
    """The in-plane shift (m) the views' estimated poses put on the true defect `d` (module
    docstring): the norm of the median over the views of each view's median shift of the defect's
    points that lie in its image and face it within `max_incidence_deg` (grazing rays turn small
    angular errors into long shifts). A crack's shift counts along it as well as across: its
    position error is its region's centroid against its covered part's. `true_T_world_cam`: the
    views' true poses by index (`true_camera_poses`); None when no view with one sees the defect."""
    X = _points(d)
    n = np.asarray(d.normal_world, float)
    n = n / np.linalg.norm(n)
    shifts = []
    for v in views:
        T_true = true_T_world_cam.get(v.index)
        if T_true is None:
            continue
        p_cam = (X - T_true[:3, 3]) @ T_true[:3, :3]
        to_cam = T_true[:3, 3] - X
        facing = to_cam @ n >= np.cos(np.radians(max_incidence_deg)) * np.linalg.norm(to_cam, axis=1)
        front = (p_cam[:, 2] > 1e-3) & facing
        if not front.any():
            continue
        px = cam.project(p_cam[front])
        inside = (px[:, 0] >= 0) & (px[:, 0] < cam.width) & (px[:, 1] >= 0) & (px[:, 1] < cam.height)
        if not inside.any():
            continue
        keep = np.flatnonzero(front)[inside]
        p_cam, Xv = p_cam[keep], X[keep]
        T_est = T_true_world @ v.T_world_cam
        rays = (p_cam / np.linalg.norm(p_cam, axis=1, keepdims=True)) @ T_est[:3, :3].T
        o = T_est[:3, 3]
        denom = rays @ n
        ok = np.abs(denom) > 1e-6
        if not ok.any():
            continue
        hit = o + ((Xv[ok] - o) @ n / denom[ok])[:, None] * rays[ok]
        e = hit - Xv[ok]
        e = e - np.outer(e @ n, n)
        shifts.append(np.median(e, axis=0))
    return float(np.linalg.norm(np.median(shifts, axis=0))) if shifts else None


def evaluate(
    result: RegistrationResult,
    truth: DefectsTruth,
    cfg: EvaluationConfig | None = None,
    groundtruth: Trajectory | None = None,
) -> Evaluation:
    """Match the registered defects to the true ones (module docstring). `groundtruth`: the true
    body trajectory (default: the log's, if it has one) for the map-relative frame."""
    cfg = cfg or EvaluationConfig()
    s = result.surface
    flight = FlightLog.open(result.log_root) if result.log_root is not None else None
    gt = groundtruth if groundtruth is not None else _groundtruth(flight)
    T = None
    if gt is not None and result.trajectory_world is not None:
        T = map_alignment(result.trajectory_world, gt)
    frame = "map" if T is not None else "world"
    M = T if T is not None else np.eye(4)
    world_source = result.alignment.source if result.alignment is not None else "trajectory"
    absolute_ok = world_source != "vio"
    verts = _moved(M, s.vertices_world)
    classified = result.votes.views >= cfg.min_views
    planned = planned_gsd_m(flight, result.focal_px)
    max_gsd = planned * cfg.max_gsd_factor if planned is not None and cfg.max_gsd_factor else None
    seen = classified
    if max_gsd is not None:
        near_views = views_within_gsd(result.views, len(s), result.focal_px, max_gsd)
        seen = classified & (near_views >= cfg.min_views)
    shift_of = None
    if T is not None and flight is not None:
        cam = flight.camera(result.camera)
        views_by_index = {v.index: v for v in result.views}
        true_poses = true_camera_poses(result.views, gt, cam.T_body_cam)

        def shift_of(d: DefectTruth, reg) -> float | None:
            views = [views_by_index[i] for i in reg.best_views if i in views_by_index]
            return pose_shift_m(d, views, true_poses, cam, T)

    seen_tree = cKDTree(verts[seen]) if seen.any() else None
    any_gsd_tree = cKDTree(verts[classified]) if classified.any() else None
    region_hits: dict[str, list[tuple[float, object]]] = {}
    matched_regions: set[str] = set()
    for reg in result.defects:
        xyz = verts[reg.cells]
        for d in truth.defects:
            if d.kind != reg.kind:
                continue
            if _near_fraction(xyz, d, cfg.near_m) >= 0.5:
                region_hits.setdefault(d.id, []).append((len(reg.cells), reg))
                matched_regions.add(reg.id)
    matches = []
    for d in truth.defects:
        measurable = (
            (d.extent_m >= cfg.min_spall_extent_m)
            if d.kind == "spalling"
            else ((d.max_width_m or 0.0) >= cfg.min_crack_width_m)
        )
        m = Match(d.id, d.kind, measurable and in_view(d, seen_tree, cfg), d.id in region_hits)
        m.in_view_any_gsd = measurable and in_view(d, any_gsd_tree, cfg)
        if m.found:
            reg = max(region_hits[d.id], key=lambda t: t[0])[1]
            m.region_id = reg.id
            m.mapped_share = mapped_share(d, any_gsd_tree, cfg)
            m.cut_by_coverage = m.mapped_share < cfg.min_measured_share
            m.flagged_at_edge = bool(reg.at_coverage_edge)
            m.pose_shift_m = shift_of(d, reg) if shift_of is not None else None
            c_frame = _moved(M, reg.centroid_world)
            if d.kind == "spalling":
                true_c = np.asarray(d.centroid_world)
                m.position_error_m = float(np.linalg.norm(c_frame - true_c))
                if absolute_ok:
                    m.world_position_error_m = float(np.linalg.norm(reg.centroid_world - true_c))
                m.area_rel_error = _rel(reg.area_m2, d.area_m2)
                m.max_depth_rel_error = _rel(reg.max_depth_m, d.max_depth_m)
                m.mean_depth_rel_error = _rel(reg.mean_depth_m, d.mean_depth_m)
                m.volume_rel_error = _rel(reg.volume_m3, d.volume_m3)
            else:
                # to the centroid of the part of the crack the region covers: a curved crack's
                # centroid lies off its line (one simulated crack's 9.5 cm), and a region over part
                # of a crack is that part; the nearest point of its line where no part is near
                part = crack_part_centroid(d, verts[reg.cells], cfg.near_m)
                m.position_error_m = _crack_offset_m(d, part, c_frame)
                if absolute_ok:
                    m.world_position_error_m = _crack_offset_m(d, part, reg.centroid_world)
                m.length_rel_error = _rel(reg.length_m, d.length_m)
                if reg.mean_width_m is not None and d.mean_width_m is not None:
                    m.width_error_m = float(reg.mean_width_m - d.mean_width_m)
        matches.append(m)
    false = [r.id for r in result.defects if r.id not in matched_regions]
    ev = Evaluation(matches, false, s.area_m2, frame=frame, T_true_world=T, world_frame=world_source)
    ev.planned_gsd_m, ev.max_gsd_m = planned, max_gsd
    ev.depth_steps_true, ev.depth_steps_false = _depth_steps(result, truth, M, cfg)
    ev.summary = summarize(ev)
    return ev


def _stat(vals: list, fn) -> float | None:
    v = [x for x in vals if x is not None]
    return float(fn(v)) if v else None


def _depth_steps(result: RegistrationResult, truth: DefectsTruth, M: np.ndarray, cfg: EvaluationConfig):
    """Geometric findings with half their cells within `near_m` of a true defect (any size: a finding
    is what the classifier did not mark), and the others."""
    good, bad = [], []
    for g in result.depth_steps:
        xyz = _moved(M, result.surface.vertices_world[g.cells])
        hit = any(_near_fraction(xyz, d, cfg.near_m) >= 0.5 for d in truth.defects)
        (good if hit else bad).append(g.id)
    return good, bad


def _abs_median(vals: list) -> float | None:
    v = [abs(x) for x in vals if x is not None]
    return float(np.median(v)) if v else None


def summarize(ev: Evaluation) -> dict:
    out: dict = {
        "frames": {
            "position_error": (
                "map-relative: the estimated trajectory aligned to the ground truth with SE(3)"
                if ev.frame == "map"
                else "world frame (no ground-truth trajectory to align to)"
            ),
            "world_position_error": (
                f"absolute, in the world frame (tied to it by: {ev.world_frame})"
                if ev.world_frame != "vio"
                else "not available: the world frame is the VIO frame (no telemetry)"
            ),
            "matching": ev.frame,
        },
        "scope": {
            "rule": "in view at the planned GSD: a reportable part on cells classified in enough views"
            " and seen by enough views no coarser than max_gsd_m",
            "planned_gsd_m": ev.planned_gsd_m,
            "max_gsd_m": ev.max_gsd_m,
        },
        "surface_area_m2": ev.surface_area_m2,
        "false_regions": len(ev.false_regions),
        "false_per_10m2": 10.0 * len(ev.false_regions) / max(ev.surface_area_m2, 1e-9),
        "depth_steps": {
            "on_defects": len(ev.depth_steps_true),
            "false": len(ev.depth_steps_false),
            "false_per_10m2": 10.0 * len(ev.depth_steps_false) / max(ev.surface_area_m2, 1e-9),
        },
    }
    for kind in ("spalling", "crack"):
        scope = [m for m in ev.matches if m.kind == kind and m.in_scope]
        found_any = [m for m in scope if m.found]
        found = [m for m in found_any if not m.cut_by_coverage]  # measured whole
        cut = [m for m in found_any if m.cut_by_coverage]
        beyond = [m for m in ev.matches if m.kind == kind and m.in_view_any_gsd and not m.in_scope]
        k = {
            "in_scope": len(scope),
            "found": len(found_any),
            "recall": len(found_any) / len(scope) if scope else None,
            # found but cut by the flight's coverage: left out of the errors below, and how many of
            # them the registration marked at the coverage edge (and how many whole ones it marked)
            "cut_by_coverage": len(cut),
            "cut_flagged": sum(bool(m.flagged_at_edge) for m in cut),
            "whole_flagged": sum(bool(m.flagged_at_edge) for m in found),
            # in view only beyond the planned GSD (not in scope), and how many of them were found
            "beyond_planned_gsd": len(beyond),
            "beyond_planned_gsd_found": sum(m.found for m in beyond),
            "position_error_m_median": _stat([m.position_error_m for m in found], np.median),
            "position_error_m_max": _stat([m.position_error_m for m in found], np.max),
            "world_position_error_m_median": _stat([m.world_position_error_m for m in found], np.median),
            "world_position_error_m_max": _stat([m.world_position_error_m for m in found], np.max),
            "pose_shift_m_median": _stat([m.pose_shift_m for m in found], np.median),
        }
        for name in ("area", "max_depth", "mean_depth", "volume", "length"):
            vals = [getattr(m, f"{name}_rel_error") for m in found]
            k[f"{name}_rel_error_median"] = _abs_median(vals)
            k[f"{name}_rel_error_bias"] = _stat(vals, np.median)
        k["width_error_m_median"] = _stat([m.width_error_m for m in found], np.median)
        out[kind] = k
    out["matches"] = [asdict(m) for m in ev.matches]  # per true defect
    return out
