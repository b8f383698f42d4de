"""Inspection passes: camera paths flown with a fixed pointing per segment, taking images
every `trigger_m` along the way (DO_SET_CAM_TRIGG_DIST).

A segment points the camera either at a fixed yaw and gimbal pitch (CONDITION_YAW +
DO_GIMBAL_MANAGER_PITCHYAW), or at a region of interest (DO_SET_ROI_LOCATION) that the head
keeps looking at while it flies the segment (used around corners).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from flight.camera import yaw_pitch_towards
from flight.planner.views import CameraPoses


@dataclass
class Pass:
    name: str
    group: str  # passes of one group (one element's scan, one underside) are flown together
    layer: int  # order inside the group (structure-scan layer, underside row)
    points: np.ndarray  # (K, 3) waypoints, world ENU m
    yaw: np.ndarray  # (K-1,) head yaw of each segment, rad ENU
    pitch: np.ndarray  # (K-1,) gimbal pitch of each segment, rad, positive up
    roi: np.ndarray  # (K-1, 3) look-at point of each segment, NaN rows where yaw/pitch are fixed
    trigger_m: float
    speed_m_s: float
    closed: bool = False  # a loop (points[0] == points[-1]) that may start at any vertex
    kind: str = "scan"  # scan | row | gap
    own: frozenset[int] = frozenset()  # elements it images (flown at the standoff, others with margin)
    start_vertices: tuple[int, ...] | None = None  # closed loops: where the vehicle may stop (None: any)

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64).reshape(-1, 3)
        k = len(self.points) - 1
        self.yaw = np.asarray(self.yaw, dtype=np.float64).reshape(k)
        self.pitch = np.asarray(self.pitch, dtype=np.float64).reshape(k)
        self.roi = np.asarray(self.roi, dtype=np.float64).reshape(k, 3)

    @property
    def start(self) -> np.ndarray:
        return self.points[0]

    @property
    def end(self) -> np.ndarray:
        return self.points[-1]

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())

    def reversed(self) -> Pass:
        return replace(
            self,
            points=self.points[::-1].copy(),
            yaw=self.yaw[::-1].copy(),
            pitch=self.pitch[::-1].copy(),
            roi=self.roi[::-1].copy(),
        )

    def rotated(self, start_vertex: int) -> Pass:
        """A closed loop started at another vertex."""
        if not self.closed or start_vertex == 0:
            return self
        k = len(self.points) - 1
        order = np.r_[start_vertex:k, 0:start_vertex]
        pts = np.vstack([self.points[order], self.points[order[0]]])
        starts = (
            None
            if self.start_vertices is None
            else tuple(sorted((v - start_vertex) % k for v in self.start_vertices))
        )
        return replace(
            self,
            points=pts,
            yaw=self.yaw[order],
            pitch=self.pitch[order],
            roi=self.roi[order],
            start_vertices=starts,
        )

    def loop_starts(self) -> np.ndarray:
        """Vertex indices a closed loop may start (and so stop) at."""
        k = len(self.points) - 1
        if self.start_vertices is None:
            return np.arange(k)
        return np.asarray(self.start_vertices, dtype=np.int64)

    def pointing_at(self, seg: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Yaw and pitch (rad) of the head at points p (N, 3) on segments seg (N,)."""
        yaw = self.yaw[seg].copy()
        pitch = self.pitch[seg].copy()
        roi = self.roi[seg]
        has = np.all(np.isfinite(roi), axis=1)
        if np.any(has):
            y, pt = yaw_pitch_towards(roi[has] - p[has])
            yaw[has], pitch[has] = y, pt
        return yaw, pitch

    def image_stations(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions (N, 3), segment index (N,)) of the images: at the start, then every trigger_m."""
        seg_len = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        total = float(seg_len.sum())
        if total <= 0 or len(seg_len) == 0:
            return self.points[:1].copy(), np.zeros(1, dtype=np.int64)
        s = np.arange(0.0, total + 1e-9, self.trigger_m)
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg_len) - 1)
        frac = np.where(seg_len[seg] > 0, (s - cum[seg]) / np.maximum(seg_len[seg], 1e-12), 0.0)
        p = self.points[seg] + (self.points[seg + 1] - self.points[seg]) * frac[:, None]
        return p, seg

    def camera_poses(self, source: int) -> CameraPoses:
        p, seg = self.image_stations()
        yaw, pitch = self.pointing_at(seg, p)
        return CameraPoses(p=p, yaw=yaw, pitch=pitch, source=np.full(len(p), source, dtype=np.int64))


FeasibleFn = Callable[[np.ndarray], np.ndarray]


def clip_polyline(
    points: np.ndarray,
    feasible: FeasibleFn,
    step_m: float,
    min_length_m: float,
    end_ok: FeasibleFn | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Maximal feasible runs of a polyline, each as (points (K, 3), source segment of each of
    its K-1 segments). `feasible` maps sample points (N, 3) to (N,) bools; with `end_ok`, each
    run is shortened until its two ends pass that stricter test too (where the vehicle stops)."""
    points = np.asarray(points, dtype=np.float64)
    seg_len = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = cum[-1]
    if total <= 0:
        return []
    n = max(2, int(np.ceil(total / step_m)) + 1)
    s = np.linspace(0.0, total, n)
    s = np.union1d(s, cum)  # the vertices themselves are samples too
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg_len) - 1)
    frac = (s - cum[seg]) / np.maximum(seg_len[seg], 1e-12)
    p = points[seg] + (points[seg + 1] - points[seg]) * frac[:, None]
    ok = np.asarray(feasible(p), dtype=bool)
    stop_ok = np.asarray(end_ok(p), dtype=bool) & ok if end_ok is not None else ok
    runs = []
    i = 0
    while i < len(s):
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(s) and ok[j + 1]:
            j += 1
        nxt = j + 1
        ends = np.flatnonzero(stop_ok[i : j + 1]) + i
        if len(ends) == 0:
            i = nxt
            continue
        i, j = int(ends[0]), int(ends[-1])
        s0, s1 = s[i], s[j]
        if s1 - s0 >= min_length_m:
            inner = np.flatnonzero((cum > s0 + 1e-9) & (cum < s1 - 1e-9))
            pts = [p[i]] + [points[k] for k in inner] + [p[j]]
            segs = [int(seg[i])] + [int(k) for k in inner]
            runs.append((np.array(pts), np.array(segs, dtype=np.int64)))
        i = nxt
    return runs


def trim_ends(
    pts: np.ndarray, seg: np.ndarray, end_ok: FeasibleFn, step_m: float, min_length_m: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """A run (points, source segments) shortened until both its ends pass `end_ok`, or None when
    what is left is shorter than `min_length_m`."""
    runs = clip_polyline(pts, lambda q: np.ones(len(q), dtype=bool), step_m, min_length_m, end_ok=end_ok)
    if not runs:
        return None
    inner_pts, inner_seg = runs[0]
    return inner_pts, seg[inner_seg]


def offset_loop(
    footprint: np.ndarray, r: float, z: float, corner_step_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closed path at distance r outside a counter-clockwise footprint, with circular arcs
    around convex corners (QGroundControl's structure scan path).

    Returns (points (K+1, 3) with the first repeated at the end, look-at point of each segment
    (K, 3): the wall point straight across on faces, the corner on arcs, a flag (K,) that is
    True on arc segments, and the two footprint edges (walls) each segment looks at (K, 2):
    its own wall twice on faces, the walls on both sides of the corner on arcs)."""
    xy = np.asarray(footprint, dtype=np.float64)
    n = len(xy)
    edges = np.roll(xy, -1, axis=0) - xy
    dirs = edges / np.linalg.norm(edges, axis=1, keepdims=True)
    normals = np.column_stack([dirs[:, 1], -dirs[:, 0]])
    pts: list[np.ndarray] = []
    look: list[np.ndarray] = []
    arc: list[bool] = []
    walls: list[tuple[int, int]] = []
    # offset edge i runs from xy[i] + r n_i to xy[i+1] + r n_i; corners join edge i-1 to edge i
    starts = xy + r * normals
    ends = np.roll(xy, -1, axis=0) + r * normals
    for i in range(n):
        prev = (i - 1) % n
        turn = float(dirs[prev][0] * dirs[i][1] - dirs[prev][1] * dirs[i][0])
        vertex = xy[i]
        if turn > 1e-9:  # convex corner: arc from normal prev to normal i around the vertex
            a0 = np.arctan2(normals[prev][1], normals[prev][0])
            a1 = np.arctan2(normals[i][1], normals[i][0])
            da = (a1 - a0) % (2 * np.pi)
            k = max(1, int(np.ceil(da / corner_step_rad)))
            for j in range(k):
                a = a0 + da * j / k
                pts.append(vertex + r * np.array([np.cos(a), np.sin(a)]))
                look.append(vertex.copy())
                arc.append(True)
                walls.append((prev, i))
            start_i = starts[i]
        elif turn < -1e-9:  # concave corner: the offset edges meet inside the corner
            A = np.column_stack([dirs[prev], -dirs[i]])
            t = np.linalg.solve(A, starts[i] - ends[prev])
            start_i = ends[prev] + t[0] * dirs[prev]
        else:
            start_i = starts[i]
        # the face itself: look straight across at the wall
        pts.append(start_i)
        look.append(start_i - r * normals[i])
        arc.append(False)
        walls.append((i, i))
    out = np.array(pts)
    loop = np.vstack([out, out[:1]])
    z_col = np.full((len(loop), 1), z)
    return (
        np.hstack([loop, z_col]),
        np.hstack([np.array(look), np.full((len(look), 1), z)]),
        np.array(arc),
        np.array(walls, dtype=np.int64),
    )


def face_pointing(
    seg_start: np.ndarray,
    seg_end: np.ndarray,
    look_xy: np.ndarray,
    is_arc: np.ndarray,
    pitch_rad: float,
    corner_roi: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-segment yaw, pitch and ROI of a loop: faces look perpendicular at the wall, arcs look
    at the corner (a fixed yaw from the arc segment's middle, or the corner as ROI)."""
    mid = 0.5 * (seg_start + seg_end)
    k = len(mid)
    yaw = np.zeros(k)
    pitch = np.full(k, pitch_rad)
    roi = np.full((k, 3), np.nan)
    for i in range(k):
        target = look_xy[i].copy()
        d = target[:2] - mid[i, :2] if is_arc[i] else target[:2] - seg_start[i, :2]
        yaw[i] = np.arctan2(d[1], d[0])
        if is_arc[i] and corner_roi:
            horiz = np.linalg.norm(target[:2] - mid[i, :2])
            roi[i] = [target[0], target[1], mid[i, 2] + horiz * np.tan(pitch_rad)]
    return yaw, pitch, roi
