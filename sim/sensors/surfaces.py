"""The world's triangle mesh as exact planar polygons plus the rest, for interpolating ray hits.

Triangles that share an edge, a face and a plane form a planar component. A component whose
triangles fill its convex hull (its polygon) exactly, up to holes that other triangles of the
same face cover from behind (the spall depressions cut into a face), is *interpolable*: a ray
that meets its plane inside the polygon, with nothing in front, hits it there. Every other
triangle (spall depressions, rebar, anything curved) belongs to an occluder group of the same
face, connected through shared vertices, known by its bounding box.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

MAX_POLYGON_VERTICES = 12  # larger hulls are treated as occluder groups
MIN_COMPONENT_AREA_M2 = 0.01  # smaller planar pieces (a spall's facets) join occluder groups
_COPLANAR_COS = 1.0 - 1e-9
_COPLANAR_M = 1e-7
_AREA_RTOL = 1e-6


@dataclass
class PlanarSurfaces:
    """Interpolable planar components and occluder groups of a mesh (world frame, m)."""

    tri_component: np.ndarray  # (T,) int32: interpolable component of each triangle, -1: none
    normal: np.ndarray  # (C, 3) float64 unit normal of component c (as its triangles wind)
    offset_m: np.ndarray  # (C,) float64: the plane is normal . p = offset_m
    polygon: np.ndarray  # (C, MAX_POLYGON_VERTICES, 3) float64 convex polygon, anticlockwise about +normal
    polygon_size: np.ndarray  # (C,) int64 vertices used in `polygon`
    triangle: np.ndarray  # (C,) uint32 one triangle of the component (its face and normal)
    group_box: np.ndarray  # (G, 2, 3) float64 min and max corner of each occluder group

    @property
    def n_components(self) -> int:
        return len(self.offset_m)

    @classmethod
    def from_mesh(
        cls,
        vertices: np.ndarray,
        triangles: np.ndarray,
        tri_face: np.ndarray,
        min_area_m2: float = MIN_COMPONENT_AREA_M2,
    ) -> PlanarSurfaces:
        V = np.asarray(vertices, dtype=np.float64)
        T = np.asarray(triangles, dtype=np.int64)
        tri_face = np.asarray(tri_face)
        p0, p1, p2 = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
        cross = np.cross(p1 - p0, p2 - p0)
        area2 = np.linalg.norm(cross, axis=1)
        ok = area2 > 1e-12
        n = cross / np.where(ok, area2, 1.0)[:, None]
        h = np.einsum("tc,tc->t", n, p0)
        labels = _coplanar_components(T, tri_face, n, h, ok)
        big = np.bincount(labels, weights=area2 / 2) >= min_area_m2
        labels = np.where(big[labels] & ok, labels, -1)
        tri_component = np.full(len(T), -1, dtype=np.int32)
        normals, offsets, polys, sizes, reps = [], [], [], [], []
        order = np.argsort(labels, kind="stable")
        order = order[labels[order] >= 0]
        starts = np.r_[0, np.nonzero(np.diff(labels[order]))[0] + 1, len(order)]
        for a, b in itertools.pairwise(starts):
            tris = order[a:b]
            poly = _interpolable_polygon(V, T, tri_face, n, h, area2, tris)
            if poly is None:
                continue
            c = len(offsets)
            tri_component[tris] = c
            normals.append(n[tris[0]])
            offsets.append(float(np.mean(h[tris])))
            padded = np.zeros((MAX_POLYGON_VERTICES, 3))
            padded[: len(poly)] = poly
            polys.append(padded)
            sizes.append(len(poly))
            reps.append(tris[0])
        rest = np.nonzero(tri_component < 0)[0]
        group_box = _group_boxes(V, T, tri_face, rest)
        return cls(
            tri_component=tri_component,
            normal=np.asarray(normals, dtype=np.float64).reshape(-1, 3),
            offset_m=np.asarray(offsets, dtype=np.float64),
            polygon=np.asarray(polys, dtype=np.float64).reshape(-1, MAX_POLYGON_VERTICES, 3),
            polygon_size=np.asarray(sizes, dtype=np.int64),
            triangle=np.asarray(reps, dtype=np.uint32),
            group_box=group_box,
        )


def _coplanar_components(
    T: np.ndarray, tri_face: np.ndarray, n: np.ndarray, h: np.ndarray, ok: np.ndarray
) -> np.ndarray:
    """Component label per triangle: joined across shared edges within a face and a plane."""
    nt = len(T)
    edges = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    edges.sort(axis=1)
    owner = np.tile(np.arange(nt), 3)
    key = edges[:, 0] * (int(T.max()) + 1) + edges[:, 1]
    srt = np.argsort(key, kind="stable")
    same = key[srt[1:]] == key[srt[:-1]]
    a, b = owner[srt[1:]][same], owner[srt[:-1]][same]
    join = (
        ok[a]
        & ok[b]
        & (tri_face[a] == tri_face[b])
        & (np.einsum("tc,tc->t", n[a], n[b]) > _COPLANAR_COS)
        & (np.abs(h[a] - h[b]) < _COPLANAR_M)
    )
    g = coo_matrix((np.ones(int(join.sum())), (a[join], b[join])), shape=(nt, nt))
    return connected_components(g, directed=False)[1]


def _plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a_u = np.cross(helper, normal)
    a_u /= np.linalg.norm(a_u)
    return a_u, np.cross(normal, a_u)


def _interpolable_polygon(
    V: np.ndarray,
    T: np.ndarray,
    tri_face: np.ndarray,
    n: np.ndarray,
    h: np.ndarray,
    area2: np.ndarray,
    tris: np.ndarray,
) -> np.ndarray | None:
    """The component's convex polygon (world, counter-clockwise about its normal) if its triangles fill
    it, up to holes covered from behind by other triangles of the face; else None."""
    normal = n[tris[0]]
    a_u, a_v = _plane_axes(normal)
    pts = V[np.unique(T[tris])]
    uv = np.stack([pts @ a_u, pts @ a_v], 1)
    try:
        hull = ConvexHull(uv)
    except QhullError:
        return None
    ring = uv[hull.vertices]  # counter-clockwise in (a_u, a_v), i.e. about +normal
    if len(ring) > MAX_POLYGON_VERTICES:
        return None
    hull_area = float(hull.volume)
    own = float(area2[tris].sum() / 2)
    deficit = hull_area - own
    if deficit > _AREA_RTOL * hull_area:
        # Holes: other triangles of the face, on or behind the plane, whose centroids lie in the hull.
        others = np.nonzero(tri_face == tri_face[tris[0]])[0]
        others = np.setdiff1d(others, tris)
        if not len(others):
            return None
        P = V[T[others]]  # (k, 3, 3)
        behind = (P @ normal <= float(np.mean(h[tris])) + _COPLANAR_M).all(1)
        cen = P.mean(1)
        cuv = np.stack([cen @ a_u, cen @ a_v], 1)
        inside = np.all(hull.equations[:, :2] @ cuv.T + hull.equations[:, 2:3] <= 1e-9, axis=0)
        sel = others[behind & inside]
        Q = V[T[sel]]
        qu, qv = Q @ a_u, Q @ a_v
        proj = 0.5 * np.abs(
            (qu[:, 1] - qu[:, 0]) * (qv[:, 2] - qv[:, 0]) - (qu[:, 2] - qu[:, 0]) * (qv[:, 1] - qv[:, 0])
        )
        if deficit - float(proj.sum()) > _AREA_RTOL * hull_area:
            return None
    offset = float(np.mean(h[tris]))
    return ring[:, :1] * a_u + ring[:, 1:2] * a_v + offset * normal


def _group_boxes(V: np.ndarray, T: np.ndarray, tri_face: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """(G, 2, 3) bounding boxes of the non-interpolable triangles, grouped per face by shared vertices."""
    if not len(rest):
        return np.zeros((0, 2, 3))
    nv = len(V)
    # Triangle-vertex graph; vertices are keyed per face so groups never span faces.
    face = tri_face[rest].astype(np.int64)
    vkey = face[:, None] * nv + T[rest]
    uniq, vid = np.unique(vkey.ravel(), return_inverse=True)
    nt = len(rest)
    rows = np.repeat(np.arange(nt), 3)
    g = coo_matrix((np.ones(3 * nt), (rows, nt + vid)), shape=(nt + len(uniq), nt + len(uniq)))
    lab = connected_components(g, directed=False)[1][:nt]
    _, lab = np.unique(lab, return_inverse=True)
    P = V[T[rest]]
    lo = np.full((lab.max() + 1, 3), np.inf)
    hi = np.full((lab.max() + 1, 3), -np.inf)
    np.minimum.at(lo, lab, P.min(1))
    np.maximum.at(hi, lab, P.max(1))
    return np.stack([lo, hi], 1)
