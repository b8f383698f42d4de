"""Which camera poses see which surface cells, and how sharply.

A view counts for a cell when the cell centre projects inside the image, faces the camera,
is seen at an incidence angle within the limit, is not hidden by the structure (ray cast),
and its ground sample distance is at or below the target. The GSD of a view is the worst
(largest) metric size of one pixel on the surface: 1 / smallest singular value of the
Jacobian from surface coordinates (m) to pixels, through the lens distortion, which accounts
for range, incidence and where in the image the cell lies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flight.camera import PlanningCamera, R_world_cam
from flight.planner.geometry import StructureGeometry
from flight.planner.surfaces import SurfaceCells


@dataclass
class CameraPoses:
    """Images the mission takes: head positions and orientations in the world frame."""

    p: np.ndarray  # (N, 3) m
    yaw: np.ndarray  # (N,) rad, ENU
    pitch: np.ndarray  # (N,) rad, positive up
    source: np.ndarray  # (N,) index of the pass that takes the image

    def __len__(self) -> int:
        return len(self.p)

    @classmethod
    def empty(cls) -> CameraPoses:
        return cls(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))

    @classmethod
    def concat(cls, poses: list[CameraPoses]) -> CameraPoses:
        poses = [p for p in poses if len(p)]
        if not poses:
            return cls.empty()
        return cls(
            np.concatenate([p.p for p in poses]),
            np.concatenate([p.yaw for p in poses]),
            np.concatenate([p.pitch for p in poses]),
            np.concatenate([p.source for p in poses]),
        )


@dataclass
class ViewCriteria:
    gsd_max_m: float
    max_incidence_rad: float


def worst_gsd(camera: PlanningCamera, p_cam: np.ndarray, T_cam: np.ndarray) -> np.ndarray:
    """(K,) worst pixel footprint (m) of points p_cam (K, 3) in the camera frame on surfaces with
    tangents T_cam (K, 3, 2) in the camera frame."""
    J = camera.project(p_cam)[2] @ T_cam  # (K, 2, 2) pixels per metre along the tangents
    fro2 = np.einsum("kij,kij->k", J, J)
    det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
    disc = np.sqrt(np.maximum(fro2**2 - 4.0 * det**2, 0.0))
    s_min = np.sqrt(np.maximum((fro2 - disc) / 2.0, 0.0))
    with np.errstate(divide="ignore"):
        return np.where(s_min > 0, 1.0 / s_min, np.inf)


def max_useful_range_m(camera: PlanningCamera, gsd_max_m: float) -> float:
    """No point further than this can be seen at `gsd_max_m`: a pixel at the off-axis angle a
    subtends at least cos(a) / f (times the lens' local scale), so the range is at most
    gsd * f / cos(a) at the widest ray of the (undistorted) image."""
    return gsd_max_m * max(camera.fx_px, camera.fy_px) * camera.max_ray_factor()


def view_pairs(
    geometry: StructureGeometry,
    camera: PlanningCamera,
    cells: SurfaceCells,
    poses: CameraPoses,
    criteria: ViewCriteria,
    chunk: int = 400_000,
    tree: cKDTree | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (pose index, cell index, gsd) triples where the pose is a valid view of the cell.
    `tree` may be a cKDTree of `cells.p` built once by the caller."""
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))
    if len(poses) == 0 or len(cells) == 0:
        return empty
    tree = tree if tree is not None else cKDTree(cells.p)
    r = max_useful_range_m(camera, criteria.gsd_max_m)
    near = tree.query_ball_point(poses.p, r)
    counts = np.fromiter((len(c) for c in near), dtype=np.int64, count=len(near))
    if counts.sum() == 0:
        return empty
    pose_idx = np.repeat(np.arange(len(poses)), counts)
    cell_idx = np.fromiter((j for c in near for j in c), dtype=np.int64, count=int(counts.sum()))
    R_wc = R_world_cam(poses.yaw, poses.pitch)  # (N, 3, 3)
    cos_max = np.cos(criteria.max_incidence_rad)
    out_p, out_c, out_g = [], [], []
    for s in range(0, len(pose_idx), chunk):
        pi, ci = pose_idx[s : s + chunk], cell_idx[s : s + chunk]
        C = poses.p[pi]
        P = cells.p[ci]
        d = C - P
        dist = np.linalg.norm(d, axis=1)
        cos_inc = np.einsum("ij,ij->i", cells.n[ci], d) / np.maximum(dist, 1e-9)
        ok = cos_inc >= cos_max
        R = R_wc[pi[ok]]
        p_cam = np.einsum("kji,kj->ki", R, (P[ok] - C[ok]))  # R^T (P - C)
        front = p_cam[:, 2] > 1e-3
        idx_ok = np.flatnonzero(ok)[front]
        p_cam = p_cam[front]
        R = R[front]
        _, _, _, inimg = camera.project(p_cam)
        idx_ok, p_cam, R = idx_ok[inimg], p_cam[inimg], R[inimg]
        if len(idx_ok) == 0:
            continue
        T_world = np.stack([cells.t1[ci[idx_ok]], cells.t2[ci[idx_ok]]], axis=2)  # (K, 3, 2)
        T_cam = np.einsum("kji,kjl->kil", R, T_world)
        g = worst_gsd(camera, p_cam, T_cam)
        sharp = g <= criteria.gsd_max_m * (1.0 + 1e-9)
        idx_ok, g = idx_ok[sharp], g[sharp]
        if len(idx_ok) == 0:
            continue
        vis = geometry.visible(C[idx_ok], P[idx_ok])
        out_p.append(pi[idx_ok[vis]])
        out_c.append(ci[idx_ok[vis]])
        out_g.append(g[vis])
    if not out_p:
        return empty
    return np.concatenate(out_p), np.concatenate(out_c), np.concatenate(out_g)


def count_views(
    geometry: StructureGeometry,
    camera: PlanningCamera,
    cells: SurfaceCells,
    poses: CameraPoses,
    criteria: ViewCriteria,
) -> np.ndarray:
    """(M,) number of valid views of each cell."""
    _, ci, _ = view_pairs(geometry, camera, cells, poses, criteria)
    return np.bincount(ci, minlength=len(cells)).astype(np.int64)
