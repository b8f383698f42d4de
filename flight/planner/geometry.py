"""The structure as solid geometry for planning: triangle meshes of the prisms in an open3d
RaycastingScene, with distance, inside and clearance queries for points and segments, and
line-of-sight ray casts.

Clearance is the distance from a point to the nearest structure surface, negative inside an
element. Segments are checked by sampling at `sample_step_m`; by the 1-Lipschitz property
of the distance, a segment whose samples all keep `c + sample_step_m / 2` keeps `c` everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path as MplPath

from flight.structure import Element, Structure
from flightlog import import_open3d

COARSE_STEP_M = 0.5
JOIN_TOL_M = 1e-6
OVERLAP_SAMPLES = 24  # per axis, for the footprint overlap test


def _footprints_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two footprint polygons share some area (not just an edge): a grid over their
    common bounding box with a point strictly inside both."""
    lo = np.maximum(a.min(axis=0), b.min(axis=0))
    hi = np.minimum(a.max(axis=0), b.max(axis=0))
    if np.any(hi - lo <= 1e-9):
        return False
    t = (np.arange(OVERLAP_SAMPLES) + 0.5) / OVERLAP_SAMPLES
    X, Y = np.meshgrid(lo[0] + t * (hi[0] - lo[0]), lo[1] + t * (hi[1] - lo[1]))
    pts = np.column_stack([X.ravel(), Y.ravel()])
    inside = MplPath(a).contains_points(pts, radius=-1e-9) & MplPath(b).contains_points(pts, radius=-1e-9)
    return bool(np.any(inside))


def triangulate_polygon(xy: np.ndarray) -> np.ndarray:
    """Ear-clipping triangulation of a simple counter-clockwise polygon: (N-2, 3) indices."""
    n = len(xy)
    idx = list(range(n))
    tris: list[tuple[int, int, int]] = []

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    guard = 0
    while len(idx) > 3 and guard < 10 * n * n:
        guard += 1
        m = len(idx)
        for k in range(m):
            i0, i1, i2 = idx[(k - 1) % m], idx[k], idx[(k + 1) % m]
            a, b, c = xy[i0], xy[i1], xy[i2]
            if cross(a, b, c) <= 1e-12:
                continue  # reflex or degenerate vertex: not an ear
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                p = xy[j]
                if cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append((i0, i1, i2))
                idx.pop(k)
                break
        else:
            break  # numerically stuck: fall back to a fan on what is left
    if len(idx) == 3:
        tris.append((idx[0], idx[1], idx[2]))
    elif len(idx) > 3:
        tris.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1))
    return np.asarray(tris, dtype=np.int64)


def prism_mesh(el: Element) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (2N, 3), triangles (M, 3)) of an element, outward-facing."""
    xy = el.footprint_xy
    n = len(xy)
    bottom = np.column_stack([xy, np.full(n, el.base_z_m)])
    top = np.column_stack([xy, np.full(n, el.top_z_m)])
    verts = np.vstack([bottom, top])
    cap = triangulate_polygon(xy)
    tris = [cap[:, ::-1], cap + n]  # bottom faces down, top faces up
    for i in range(n):
        j = (i + 1) % n
        tris.append(np.array([[i, j, n + j], [i, n + j, n + i]]))
    return verts, np.vstack(tris)


@dataclass
class RayHits:
    t_hit: np.ndarray  # (N,) distance along the (unit) ray to the first hit, inf if none
    normal: np.ndarray  # (N, 3) normal of the hit triangle
    element: np.ndarray  # (N,) index of the hit element, -1 if none


class StructureGeometry:
    """Ray casting and distance queries against a `Structure`."""

    def __init__(self, structure: Structure, sample_step_m: float = 0.05):
        o3d = import_open3d()
        self.structure = structure
        self.sample_step_m = float(sample_step_m)
        self.scene = o3d.t.geometry.RaycastingScene()
        self._geom_to_element: dict[int, int] = {}
        self._paths: list[MplPath] = []
        self._z: list[tuple[float, float]] = []
        self._xy_lo = np.array([el.footprint_xy.min(axis=0) for el in structure.elements])
        self._xy_hi = np.array([el.footprint_xy.max(axis=0) for el in structure.elements])
        self._z_lo = np.array([el.base_z_m for el in structure.elements])
        self._z_hi = np.array([el.top_z_m for el in structure.elements])
        for i, el in enumerate(structure.elements):
            verts, tris = prism_mesh(el)
            gid = self.scene.add_triangles(
                o3d.core.Tensor(verts.astype(np.float32)), o3d.core.Tensor(tris.astype(np.uint32))
            )
            self._geom_to_element[int(gid)] = i
            self._paths.append(MplPath(el.footprint_xy))
            self._z.append((el.base_z_m, el.top_z_m))
        self._element_of_geometry = np.full(max(self._geom_to_element) + 1, -1, dtype=np.int64)
        for gid, i in self._geom_to_element.items():
            self._element_of_geometry[gid] = i
        lo, hi = structure.bounds()
        self.bounds_lo, self.bounds_hi = lo, hi
        self._meshes = [prism_mesh(el) for el in structure.elements]
        self._subscenes: dict[frozenset[int], object] = {}

    # ------------------------------------------------------------ points
    def inside_element(
        self, p: np.ndarray, margin_m: float = 0.0, elements: frozenset[int] | None = None
    ) -> np.ndarray:
        """(N,) index of the element containing each point (-1 if none), among `elements` (all by
        default); `margin_m` > 0 grows the elements (approximately, via radius) by that much."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        out = np.full(len(p), -1, dtype=np.int64)
        if len(p) == 0:
            return out
        m = margin_m
        near = (  # (N, E): inside each element's bounding box (grown by the margin)
            (p[:, None, 2] >= self._z_lo[None] - m)
            & (p[:, None, 2] <= self._z_hi[None] + m)
            & (p[:, None, 0] >= self._xy_lo[None, :, 0] - m)
            & (p[:, None, 0] <= self._xy_hi[None, :, 0] + m)
            & (p[:, None, 1] >= self._xy_lo[None, :, 1] - m)
            & (p[:, None, 1] <= self._xy_hi[None, :, 1] + m)
        )
        if elements is not None:
            keep = np.zeros(len(self._paths), dtype=bool)
            keep[list(elements)] = True
            near &= keep[None]
        for i in np.flatnonzero(near.any(axis=0)):
            cand = np.flatnonzero(near[:, i] & (out < 0))
            if len(cand) == 0:
                continue
            inside = self._paths[i].contains_points(p[cand, :2], radius=m * 2 if m > 0 else 0.0)
            out[cand[inside]] = i
        return out

    def distance(self, p: np.ndarray) -> np.ndarray:
        """(N,) unsigned distance (m) to the nearest structure surface."""
        o3d = import_open3d()
        p = np.asarray(p, dtype=np.float32).reshape(-1, 3)
        if len(p) == 0:
            return np.zeros(0)
        return self.scene.compute_distance(o3d.core.Tensor(p)).numpy().astype(np.float64)

    def clearance(self, p: np.ndarray) -> np.ndarray:
        """(N,) distance to the structure, negative inside an element."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        d = self.distance(p)
        inside = self.inside_element(p) >= 0
        d[inside] = -d[inside]
        return d

    def clearance_among(self, p: np.ndarray, elements: frozenset[int]) -> np.ndarray:
        """(N,) clearance from a subset of the elements only (inf for an empty subset)."""
        o3d = import_open3d()
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        if not elements:
            return np.full(len(p), np.inf)
        if len(elements) == len(self._meshes):
            return self.clearance(p)
        scene = self._subscenes.get(elements)
        if scene is None:
            scene = o3d.t.geometry.RaycastingScene()
            for i in sorted(elements):
                verts, tris = self._meshes[i]
                scene.add_triangles(
                    o3d.core.Tensor(verts.astype(np.float32)), o3d.core.Tensor(tris.astype(np.uint32))
                )
            self._subscenes[elements] = scene
        d = scene.compute_distance(o3d.core.Tensor(p.astype(np.float32))).numpy().astype(np.float64)
        inside = self.inside_element(p, elements=elements) >= 0
        d[inside] = -d[inside]
        return d

    def others(self, own: frozenset[int]) -> frozenset[int]:
        return frozenset(range(len(self._meshes))) - own

    def joined(self, i: int) -> frozenset[int]:
        """Element i and the elements stacked directly on or under it (a girder under the deck, a
        pier under its cap): their joint is horizontal, so a horizontal pass along it cannot
        overshoot towards it. Side by side contacts (a deck end against an abutment) do not join."""
        out = {i}
        el = self.structure.elements[i]
        for j, other in enumerate(self.structure.elements):
            if j == i:
                continue
            stacked = (
                abs(other.base_z_m - el.top_z_m) < JOIN_TOL_M or abs(other.top_z_m - el.base_z_m) < JOIN_TOL_M
            )
            if stacked and _footprints_overlap(el.footprint_xy, other.footprint_xy):
                out.add(j)
        return frozenset(out)

    def height_above_floor(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        return p[:, 2] - self.structure.floor_z(p[:, :2])

    # ---------------------------------------------------------- segments
    def sample_segments(
        self, a: np.ndarray, b: np.ndarray, step_m: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Points along segments a[i] -> b[i] at most `step_m` (default `sample_step_m`) apart,
        ends included, and the segment index of each point."""
        step = self.sample_step_m if step_m is None else step_m
        a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
        b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
        lengths = np.linalg.norm(b - a, axis=1)
        counts = np.maximum(1, np.ceil(lengths / step).astype(np.int64)) + 1
        seg = np.repeat(np.arange(len(a)), counts)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        local = np.arange(counts.sum()) - np.repeat(starts, counts)
        t = local / np.repeat(counts - 1, counts)
        pts = a[seg] + (b[seg] - a[seg]) * t[:, None]
        return pts, seg

    def segment_min_clearance(
        self,
        a: np.ndarray,
        b: np.ndarray,
        refine_below: float | np.ndarray | None = None,
        elements: frozenset[int] | None = None,
    ) -> np.ndarray:
        """(N,) lower bound of the clearance along each segment a[i] -> b[i]: the sampled
        clearance less half the sample step (negative when a segment enters an element).

        With `refine_below`, segments are first sampled every COARSE_STEP_M and only the
        stretches whose coarse bound falls below the threshold are sampled finely: the result
        is still a lower bound, and exact to the fine step wherever it is below the threshold.
        With `elements`, only those elements count."""
        clear = self.clearance if elements is None else (lambda q: self.clearance_among(q, elements))
        a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
        b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
        if len(a) == 0:
            return np.zeros(0)
        if refine_below is None:
            pts, seg = self.sample_segments(a, b)
            c = clear(pts)
            out = np.full(len(a), np.inf)
            np.minimum.at(out, seg, c)
            return out - self.sample_step_m / 2.0
        thr = np.broadcast_to(np.asarray(refine_below, dtype=np.float64), (len(a),))
        pts, seg = self.sample_segments(a, b, COARSE_STEP_M)
        c = clear(pts)
        same = seg[1:] == seg[:-1]
        i0 = np.flatnonzero(same)  # coarse intervals [i0, i0 + 1]
        gap = np.linalg.norm(pts[i0 + 1] - pts[i0], axis=1)
        bound = np.minimum(c[i0], c[i0 + 1]) - gap / 2.0
        out = np.full(len(a), np.inf)
        np.minimum.at(out, seg, c)  # single-point segments
        low = bound < thr[seg[i0]]
        np.minimum.at(out, seg[i0[~low]], bound[~low])
        if np.any(low):
            j = i0[low]
            fine = self.segment_min_clearance(pts[j], pts[j + 1], elements=elements)
            np.minimum.at(out, seg[j], fine)
        return out

    def segment_min_height(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(N,) lowest height above the ground or water along each segment."""
        a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
        if len(a) == 0:
            return np.zeros(0)
        pts, seg = self.sample_segments(a, b)
        h = self.height_above_floor(pts)
        out = np.full(len(a), np.inf)
        np.minimum.at(out, seg, h)
        return out

    def path_min_clearance(self, points: np.ndarray) -> float:
        """Lowest clearance along a polyline (N, 3)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(points) == 1:
            return float(self.clearance(points)[0])
        return float(self.segment_min_clearance(points[:-1], points[1:]).min())

    # --------------------------------------------------------------- rays
    def cast(self, origins: np.ndarray, directions: np.ndarray) -> RayHits:
        """First hits of rays (directions need not be unit; t_hit is in metres)."""
        o3d = import_open3d()
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        d = d / np.maximum(norm, 1e-12)
        rays = np.hstack([o, d]).astype(np.float32)
        ans = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = ans["t_hit"].numpy().astype(np.float64)
        gid = ans["geometry_ids"].numpy().astype(np.int64)
        lookup = self._element_of_geometry
        valid = (gid >= 0) & (gid < len(lookup))
        element = np.full(len(gid), -1, dtype=np.int64)
        element[valid] = lookup[gid[valid]]
        return RayHits(t_hit=t, normal=ans["primitive_normals"].numpy().astype(np.float64), element=element)

    def visible(self, origins: np.ndarray, targets: np.ndarray, tol_m: float = 0.03) -> np.ndarray:
        """(N,) True when nothing of the structure lies between origin[i] and target[i]
        (the target itself, on a surface, may be hit within `tol_m`)."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        if len(o) == 0:
            return np.zeros(0, dtype=bool)
        d = t - o
        dist = np.linalg.norm(d, axis=1)
        hits = self.cast(o, d)
        return hits.t_hit >= dist - tol_m
