"""Whether a defect lies whole inside what the flight mapped.

A defect that the map's coverage cuts (a spall at the edge of the scanned face, a crack that runs
out of the last image, the band at an image's edge where stereo has no disparity) is found and
measured on its mapped part only: its area, volume and length are lower bounds and its centroid is
the mapped part's. Such a defect is marked: on a ring of points on its plane `ring_m` outside its
outline, the share within `cover_m` of a map cell classified in enough views is its
`surroundings_mapped` figure; under `min_share`, or where an unmapped stretch of the ring runs
`max_gap_m` or longer, the defect is `at_coverage_edge`. The stretch catches a crack the map cuts
at one end: its ring runs along both of its long sides, and the end cap left off the map is a
small share of it (measured: an oracle scan's crack mapped over 57% of its length, its region
ending at the map's edge, 94% of its ring mapped). The map, not the
images, decides: a spall at the left edge of every view that saw it is imaged whole and mapped in
part (measured: an oracle scan's spall imaged by 4-5 views along its whole outline, 41% of its
opening mapped). A defect within about `ring_m - cover_m` of a structure's corner is marked too,
by construction (the ring leaves the face there): it may run on round the corner, which the ring
does not follow.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from registration.config import CoverageConfig
from registration.raster import PlaneFrame
from registration.relief import plane_of


def ring_points_uv(outline_uv: np.ndarray, ring_m: float, step_m: float) -> np.ndarray:
    """(N, 2) points about `step_m` apart on the curve `ring_m` outside a polygon (K, 2, plane m)."""
    outline_uv = np.asarray(outline_uv, np.float64).reshape(-1, 2)
    if len(outline_uv) == 0:
        return np.zeros((0, 2))
    res = step_m / 2.0
    pad = ring_m + 4 * res
    lo = outline_uv.min(axis=0) - pad
    size = np.ceil((outline_uv.max(axis=0) + pad - lo) / res).astype(int) + 1
    inside = np.zeros((size[1], size[0]), np.uint8)
    poly = np.rint((outline_uv - lo) / res).astype(np.int32)
    if len(poly) >= 3:
        cv2.fillPoly(inside, [poly.reshape(-1, 1, 2)], 1)
    else:
        for x, y in poly:
            inside[y, x] = 1
    dist = cv2.distanceTransform((1 - inside).astype(np.uint8), cv2.DIST_L2, 5) * res
    grown = (dist <= ring_m).astype(np.uint8)
    contours, _ = cv2.findContours(grown, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    curve = max(contours, key=len).reshape(-1, 2).astype(np.float64)
    every = max(1, round(step_m / res))
    return lo + curve[::every] * res


def longest_gap(on_ring: np.ndarray) -> int:
    """The longest run of False in a closed sequence of flags (all of it where none is True)."""
    off = ~np.asarray(on_ring, bool)
    if off.all():
        return len(off)
    if not off.any():
        return 0
    start = int(np.flatnonzero(~off)[0])  # start on a mapped point: no run wraps round the end
    best = run = 0
    for f in np.roll(off, -start):
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def mapped_on_plane(
    points_uv: np.ndarray, plane: PlaneFrame, mapped: cKDTree, along_m: float, height_tol_m: float
) -> np.ndarray:
    """Whether each point (N, 2, on `plane`) has a cell of `mapped` within `along_m` of it along the
    plane and no farther than `height_tol_m` from the plane (a map shifted a few cm off the face by
    the trajectory still counts; along it, it does not)."""
    points_uv = np.asarray(points_uv, np.float64).reshape(-1, 2)
    if len(points_uv) == 0 or mapped.n == 0:
        return np.zeros(len(points_uv), bool)
    mid = points_uv.mean(axis=0)
    centre = plane.to_3d(mid[None])[0]
    reach = float(np.max(np.linalg.norm(points_uv - mid, axis=1))) + along_m
    near = mapped.data[mapped.query_ball_point(centre, np.hypot(reach, height_tol_m))]
    near = near[np.abs(plane.height(near)) <= height_tol_m]
    if len(near) == 0:
        return np.zeros(len(points_uv), bool)
    dist, _ = cKDTree(plane.to_2d(near)).query(points_uv, distance_upper_bound=along_m)
    return np.isfinite(dist)


def ring_mapped(
    outline_world: np.ndarray,
    normal_world: np.ndarray,
    centroid_world: np.ndarray,
    mapped: cKDTree,
    cfg: CoverageConfig,
    height_tol_m: float | None = None,
) -> tuple[float, float]:
    """(share, longest unmapped stretch in m) of the ring `cfg.ring_m` outside a defect's outline
    (on its plane): a ring point is mapped within `cfg.cover_m`, along the plane, of a mapped cell
    no farther from the plane than `height_tol_m` (default `cfg.cover_m`; `mapped`: the cells
    classified in enough views; module docstring). (0, inf) for an empty outline."""
    plane = plane_of(normal_world, centroid_world)
    outline_uv = plane.to_2d(np.asarray(outline_world, np.float64).reshape(-1, 3))
    ring = ring_points_uv(outline_uv, cfg.ring_m, cfg.step_m)
    if len(ring) == 0:
        return 0.0, float("inf")
    tol = cfg.cover_m if height_tol_m is None else height_tol_m
    on = mapped_on_plane(ring, plane, mapped, cfg.cover_m, tol)
    step = float(np.mean(np.linalg.norm(np.diff(ring, axis=0, append=ring[:1]), axis=1)))
    return float(np.mean(on)), longest_gap(on) * step


def at_coverage_edge(share: float, gap_m: float, cfg: CoverageConfig) -> bool:
    """Whether a defect whose ring is mapped by `share` with a longest unmapped stretch of `gap_m`
    (`ring_mapped`) is at the coverage edge (module docstring)."""
    return share < cfg.min_share or (cfg.max_gap_m is not None and gap_m >= cfg.max_gap_m)
