"""The geometric depth-edge detector (registration/geometric.py) on the map: its edges in each
view's depth image are cast onto the fused surface, so each surface cell counts the views that saw
a depth step on it. Two uses:

- confirmation: the share of a spall's outline that lies on depth edges (`geometric_edge_fraction`);
- findings: clusters of depth-step cells seen in several views, away from every classified defect,
  are reported as their own findings ("depth_step": an offset the classifier cannot see, such as a
  shallow spall on clean concrete, a delamination's lip or a formwork offset), with the step height.

Steps larger than `max_step_m` are occluding boundaries (the structure's own corners against the
background), not offsets of the surface, and are left out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from registration.config import GeometricConfig
from registration.frames import FrameDepth
from registration.fusion import SurfaceMap
from registration.geometric import detect_depth_edges
from registration.regions import cluster_cells


@dataclass
class ViewEdges:
    """Depth-step edge pixels of one view on the rectified grid."""

    index: int
    T_world_rect: np.ndarray
    vu: np.ndarray  # (K, 2) int32 rows, columns
    step_m: np.ndarray  # (K,) float32


@dataclass
class EdgeCells:
    """Per surface cell: views with a depth edge on it, and the sum of their steps."""

    views: np.ndarray  # (N,) int32
    step_sum_m: np.ndarray  # (N,) float64
    frames: int = 0  # views the detector ran on

    def step_m(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.views > 0, self.step_sum_m / np.maximum(self.views, 1), np.nan)


@dataclass
class DepthStepFinding:
    id: str
    cells: np.ndarray = field(repr=False)
    centroid_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    normal_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    length_m: float = 0.0
    step_m: float = 0.0
    views: int = 0
    outline_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


class DepthStepCollector:
    """Runs the detector on every `frame_step`-th fused frame (pass 1); `cast(surface)` after fusion."""

    def __init__(self, cfg: GeometricConfig, rays_in_rect, fb_px_m: float | None = None):
        """`fb_px_m`: focal length x baseline of a stereo source (px m), for the range-dependent step
        threshold; None for noise-free (ground-truth) depth."""
        self.cfg = cfg
        self.rays_in_rect = rays_in_rect  # (u, v) -> (..., 3) rays of the rectified camera
        self.fb_px_m = fb_px_m
        self.views: list[ViewEdges] = []
        self._n = 0

    def add(self, frame: FrameDepth) -> None:
        self._n += 1
        if (self._n - 1) % self.cfg.frame_step:
            return
        edges = detect_depth_edges(frame.depth_rect_m, self.cfg)
        steps = edges.step_map_m()
        keep = edges.mask & (steps <= self.cfg.max_step_m)
        if self.fb_px_m is not None:
            # stereo: a step must stand `stereo_noise_sigmas` above the depth noise at its range,
            # sigma_z = z^2 / (f b) * sigma_disparity
            with np.errstate(invalid="ignore"):
                sigma_z = frame.depth_rect_m**2 / self.fb_px_m * self.cfg.stereo_disparity_sigma_px
                keep &= steps >= self.cfg.stereo_noise_sigmas * sigma_z
        vu = np.argwhere(keep).astype(np.int32)
        self.views.append(
            ViewEdges(frame.index, frame.T_world_rect.copy(), vu, steps[keep].astype(np.float32))
        )

    def cast(self, surface: SurfaceMap) -> EdgeCells:
        """Edge pixels onto the map (each view counts once per cell)."""
        n = len(surface)
        out = EdgeCells(np.zeros(n, np.int32), np.zeros(n), len(self.views))
        for v in self.views:
            if not len(v.vu):
                continue
            d = self.rays_in_rect(v.vu[:, 1].astype(np.float64), v.vu[:, 0].astype(np.float64))
            d = d / np.linalg.norm(d, axis=1, keepdims=True)
            hit = surface.cast_from(v.T_world_rect, d)
            ok = hit["vertex"] >= 0
            if not ok.any():
                continue
            cells = hit["vertex"][ok]
            uniq = np.unique(cells)
            out.views[uniq] += 1
            step = np.bincount(cells, weights=v.step_m[ok], minlength=n)
            cnt = np.bincount(cells, minlength=n)
            out.step_sum_m[uniq] += step[uniq] / cnt[uniq]
        return out


def edge_fraction(
    outline_world: np.ndarray, edge_xyz: np.ndarray, tol_m: float, step_m: float = 0.01
) -> float | None:
    """Share of an outline (closed polygon, world) within `tol_m` of an edge cell."""
    o = np.asarray(outline_world, float).reshape(-1, 3)
    if len(o) < 3 or not len(edge_xyz):
        return None if len(o) < 3 else 0.0
    pts = []
    for a, b in zip(o, np.roll(o, -1, axis=0), strict=True):
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / step_m)))
        pts.append(a + np.linspace(0, 1, k, endpoint=False)[:, None] * (b - a))
    d, _ = cKDTree(edge_xyz).query(np.concatenate(pts))
    return float(np.mean(d <= tol_m))


def findings(
    surface: SurfaceMap,
    edges: EdgeCells,
    defect_cells: list[np.ndarray],
    cfg: GeometricConfig,
    seen_views: np.ndarray | None = None,
) -> list[DepthStepFinding]:
    """Clusters of depth-step cells that are not near a classified defect. A cell counts when edges
    fell on it in `min_views` views and in `min_view_fraction` of the detector's views that saw it
    (`seen_views`: views of every fused frame per cell; the detector ran on every `frame_step`-th):
    stereo noise makes steps that come and go between views, a real offset stays."""
    v = surface.vertices_world
    need = np.full(len(v), float(cfg.min_views))
    if seen_views is not None:
        need = np.maximum(need, cfg.min_view_fraction * np.asarray(seen_views, float) / cfg.frame_step)
    ids = np.nonzero(edges.views >= need)[0]
    if not len(ids):
        return []
    if defect_cells:
        taken = np.unique(np.concatenate(defect_cells))
        if len(taken):
            d, _ = cKDTree(v[taken]).query(v[ids])
            ids = ids[d > cfg.near_defect_m]
    if not len(ids):
        return []
    labels = cluster_cells(v[ids], cfg.merge_gap_m)
    steps = edges.step_m()
    out = []
    for k in range(labels.max() + 1):
        cells = ids[labels == k]
        xyz = v[cells]
        centre = xyz.mean(axis=0)
        # length: the largest extent of the cluster (edges are thin lines on the surface)
        ext = np.linalg.svd(xyz - centre, full_matrices=False)
        along = (xyz - centre) @ ext[2][0]
        length = float(along.max() - along.min()) if len(cells) > 1 else 0.0
        if length < cfg.min_finding_length_m or len(cells) < cfg.min_finding_cells:
            continue
        n = surface.normals_world[cells].mean(axis=0)
        order = np.argsort(along)
        out.append(
            DepthStepFinding(
                id=f"G{len(out) + 1:03d}",
                cells=cells,
                centroid_world=centre,
                normal_world=n / max(np.linalg.norm(n), 1e-12),
                length_m=length,
                step_m=float(np.nanmedian(steps[cells])),
                views=int(edges.views[cells].max()),
                outline_world=xyz[order],
            )
        )
    return out
