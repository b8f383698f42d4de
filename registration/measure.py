"""Measurements of one defect region on the surface map.

- Surface: a RANSAC plane (seeded, reproducible) through the cells of a ring around the region.
- Spalling: extent from the cells below that plane (or the voted cells), opening area (cell areas
  projected on the plane), max and mean depth below the plane, volume = sum(depth x projected area).
- Crack: length of the centreline of its cells' band on the plane (registration/centreline.py);
  width from the image of the best views (registration/crackwidth.py: the integrated darkening
  across the crack over its interior contrast, sub-pixel; or the binary distance-transform width),
  the median over the views.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from flightlog import CLASS_ID, CameraCalibration
from registration.centreline import centreline_length_px
from registration.config import MeasureConfig
from registration.crackwidth import ViewWidths, view_widths
from registration.fusion import SurfaceMap
from registration.raster import PlaneFrame, outline, pruned_length_px, rasterize, smooth_mask, thin
from registration.regions import Region, cluster_cells
from registration.vote import ViewRecord

CRACK, SPALLING = CLASS_ID["crack"], CLASS_ID["spalling"]


@dataclass
class DefectMeasurement:
    """One registered defect (world frame, SI units)."""

    id: str
    kind: str
    centroid_world: np.ndarray  # on the original surface (the fitted plane)
    normal_world: np.ndarray
    area_m2: float
    extent_m: float
    outline_world: np.ndarray  # (K, 3) on the plane
    confidence: float  # mean voted probability of the class over the region's cells
    views: int  # views that saw the region
    best_views: list[int]  # log frame indices, best first
    standoff_m: float  # mean camera range in the best views
    gsd_m_per_px: float
    cells: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, np.int64))
    max_depth_m: float | None = None
    mean_depth_m: float | None = None
    volume_m3: float | None = None
    length_m: float | None = None
    max_width_m: float | None = None
    mean_width_m: float | None = None
    plane_rms_m: float | None = None
    extent_source: str = "votes"
    depth_source: str | None = None  # spall: "mesh", "stereo" (views' stereo depth), "sweep", "groundtruth"
    # spall depth from layers of heights (stereo views or sweep pairs): the layers behind the
    # extent's median raster cell, and the share of its cells seen by enough of them
    depth_layers: int | None = None
    depth_coverage: float | None = None
    # False: the spall is narrower than the plane sweep resolves (SweepConfig.min_resolved_patches;
    # its depth and volume uncertain); None: not measured by the sweep
    depth_resolved: bool | None = None
    width_method: str | None = None  # crack: "profile" (sub-pixel) or "binary"
    geometric_edge_fraction: float | None = None  # share of the outline confirmed by depth edges
    # share of a ring just outside the outline that the map has (registration/coverage.py);
    # at the coverage edge (under CoverageConfig.min_share) the area, volume and length are lower
    # bounds, the centroid the imaged part's
    surroundings_mapped: float | None = None
    at_coverage_edge: bool = False
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None
    outline_wgs84: list[tuple[float, float, float]] = field(default_factory=list)


def fit_plane(points: np.ndarray, cfg: MeasureConfig, seed: int = 0) -> tuple[np.ndarray, float, float]:
    """(normal, offset, inlier rms) of the dominant plane through points: RANSAC over
    `cfg.ransac_iterations` three-point samples drawn with `seed`, the most inliers within
    `cfg.ransac_threshold_m` (the first such sample on a tie), refined by least squares on them.

    Reproducible: open3d's `segment_plane` scores its samples on parallel threads and, on equal
    inlier counts, keeps whichever came first, so the same points gave different planes (and
    regions) from run to run."""
    points = np.asarray(points, np.float64)
    if len(points) < 3:
        raise ValueError("a plane needs at least three points")
    rng = np.random.default_rng(seed)
    a, b, c = points[rng.integers(0, len(points), (3, cfg.ransac_iterations))]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12  # degenerate (repeated or collinear) samples score nothing
    n = n[ok] / norm[ok, None]
    if not len(n):
        raise ValueError("the points are collinear: no plane")
    d = -np.sum(n * a[ok], axis=1)
    chunk = max(1, 2_000_000 // len(points))  # samples scored at once (memory)
    inliers_per_sample = np.concatenate(
        [
            (np.abs(points @ n[i : i + chunk].T + d[i : i + chunk]) <= cfg.ransac_threshold_m).sum(axis=0)
            for i in range(0, len(n), chunk)
        ]
    )
    best = int(np.argmax(inliers_per_sample))
    n = n[best]
    inl = points[np.abs(points @ n + d[best]) <= cfg.ransac_threshold_m]
    # least-squares refinement on the inliers
    centre = inl.mean(axis=0)
    _, _, vt = np.linalg.svd(inl - centre, full_matrices=False)
    n2 = vt[2] * np.sign(vt[2] @ n)
    d2 = -float(n2 @ centre)
    rms = float(np.sqrt(np.mean((inl @ n2 + d2) ** 2)))
    return n2, d2, rms


class RegionMeasurer:
    def __init__(self, surface: SurfaceMap, cfg: MeasureConfig, cam: CameraCalibration, voxel_m: float):
        self.surface, self.cfg, self.cam, self.voxel_m = surface, cfg, cam, voxel_m
        self.tree = cKDTree(surface.vertices_world)
        self.area = surface.vertex_area_m2

    # ------------------------------------------------------------ surface
    def plane(self, cells: np.ndarray) -> tuple[PlaneFrame, float]:
        v = self.surface.vertices_world
        near = np.unique(np.concatenate(self.tree.query_ball_point(v[cells], self.cfg.ring_outer_m)))
        d, _ = cKDTree(v[cells]).query(v[near])
        ring = near[d > self.cfg.ring_inner_m]
        if len(ring) < 10:
            ring = near
        n, off, rms = fit_plane(v[ring], self.cfg)
        mean_n = self.surface.normals_world[cells].mean(axis=0)
        if n @ mean_n < 0:
            n, off = -n, -off
        return PlaneFrame.from_plane(n, off, v[cells].mean(axis=0)), rms

    def depression(self, cells: np.ndarray, plane: PlaneFrame) -> np.ndarray:
        """Cells below the plane by more than the floor, connected to the voted cells."""
        v = self.surface.vertices_world
        near = np.unique(np.concatenate(self.tree.query_ball_point(v[cells], self.cfg.spall_search_m)))
        deep = near[-plane.height(v[near]) >= self.cfg.spall_floor_m]
        if len(deep) == 0:
            return deep
        lab = cluster_cells(v[deep], 1.6 * self.voxel_m)
        voted = np.isin(deep, cells)
        keep = np.isin(lab, np.unique(lab[voted])) if voted.any() else np.zeros(len(deep), bool)
        return deep[keep]

    # ---------------------------------------------------------- measuring
    def measure(
        self,
        region: Region,
        region_id: str,
        records: list[ViewRecord],
        probs: np.ndarray,
        crack_fraction: np.ndarray,
        images=None,
    ) -> DefectMeasurement:
        """`images(frame_index) -> (image, crack_mask)` gives a view's image evidence for crack widths."""
        cells = region.cells
        plane, rms = self.plane(cells)
        source = "votes"
        if region.class_id == SPALLING:
            source = "pixels" if region.fine else "votes"
            if self.cfg.spall_extent == "depression":
                dep = self.depression(cells, plane)
                ok = len(dep) >= max(6, len(cells) // 10)
                iou = self.cfg.segment_iou
                if ok and region.fine:  # a segmented cavity: its cells, or the depression where the two agree
                    inter = len(np.intersect1d(dep, cells))
                    ok = iou is not None and inter / max(len(np.union1d(dep, cells)), 1) >= iou
                if ok:
                    cells, source = dep, "depression"
        v = self.surface.vertices_world[cells]
        proj_area = self.area[cells] * np.abs(self.surface.normals_world[cells] @ plane.normal)
        uv = plane.to_2d(v)
        w = proj_area / max(proj_area.sum(), 1e-12)
        centroid = plane.to_3d((uv * w[:, None]).sum(axis=0, keepdims=True))[0]
        raster = rasterize(uv, self.cfg.raster_m, self.voxel_m)
        out2d = outline(raster)
        views, best, standoff = self._views(cells, records)
        conf = (
            float(np.nanmean(probs[cells, region.class_id]))
            if region.class_id != CRACK
            else float(np.nanmean(np.maximum(np.nan_to_num(probs[cells, CRACK]), crack_fraction[cells])))
        )
        m = DefectMeasurement(
            id=region_id,
            kind=region.kind,
            centroid_world=centroid,
            normal_world=plane.normal,
            area_m2=float(proj_area.sum()),
            extent_m=max_extent(uv),
            outline_world=plane.to_3d(out2d),
            confidence=conf,
            views=views,
            best_views=best,
            standoff_m=standoff,
            gsd_m_per_px=standoff / float(self.cam.intrinsics[0]),
            cells=cells,
            plane_rms_m=rms,
            extent_source=source,
        )
        if region.class_id == SPALLING:
            depth = np.maximum(-plane.height(v), 0.0)
            m.max_depth_m = float(depth.max())
            m.mean_depth_m = float((depth * proj_area).sum() / max(proj_area.sum(), 1e-12))
            m.volume_m3 = float((depth * proj_area).sum())
            m.depth_source = "mesh"
        else:
            band = smooth_mask(raster.mask, 0.5 * self.voxel_m / self.cfg.raster_m)
            spur_px = round(self.cfg.crack_spur_m / self.cfg.raster_m)
            if self.cfg.crack_length == "centreline":
                length_px = centreline_length_px(band, spur_px, self.cfg.crack_branch_radii)
            else:
                length_px = pruned_length_px(thin(band), spur_px)
            m.length_m = length_px * self.cfg.raster_m
            widths = self._crack_widths(cells, records, best, images, plane)
            if widths:
                m.mean_width_m = float(np.median([w.mean_m for w in widths]))
                m.max_width_m = float(np.median([w.max_m for w in widths]))
                m.width_method = widths[0].method if len({w.method for w in widths}) == 1 else "mixed"
                if m.length_m is not None:
                    m.area_m2 = m.length_m * m.mean_width_m
        return m

    def _views(self, cells: np.ndarray, records: list[ViewRecord]) -> tuple[int, list[int], float]:
        scored = []
        for r in records:
            hit = np.isin(r.cells, cells)
            n = int(r.hits[hit].sum())
            if n > 0:
                scored.append((n, r.index, float(np.average(r.range_m[hit], weights=r.hits[hit]))))
        scored.sort(key=lambda s: -s[0])
        if not scored:
            return 0, [], float("nan")
        top = scored[: self.cfg.width_views]
        return len(scored), [s[1] for s in scored], float(np.mean([s[2] for s in top]))

    def _crack_widths(self, cells, records, best, images, plane: PlaneFrame) -> list[ViewWidths]:
        """Widths in the best views (registration/crackwidth.py): the crack's own pixels are those of
        the view's crack mask inside the cells' projected footprint."""
        if images is None:
            return []
        by_index = {r.index: r for r in records}
        out = []
        for idx in best[: self.cfg.width_views]:
            rec = by_index[idx]
            got = images(idx)
            if got is None:
                continue
            image, mask = got
            T_cam_world = np.linalg.inv(rec.T_world_cam)
            p = self.surface.vertices_world[cells] @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
            p = p[p[:, 2] > 0.05]
            if len(p) < 3:
                continue
            px = self.cam.project(p)
            foot = np.zeros(mask.shape, np.uint8)
            for x, y in np.round(px).astype(np.int32):
                cv2.circle(foot, (int(x), int(y)), self.cfg.crack_footprint_px, 1, -1)
            w = view_widths(image, mask & (foot > 0), self.cam, rec.T_world_cam, plane, self.cfg.crack_width)
            if w is not None:
                out.append(w)
        return out


def max_extent(uv: np.ndarray) -> float:
    if len(uv) < 2:
        return 0.0
    pts = uv
    if len(uv) >= 4:
        try:
            pts = uv[ConvexHull(uv).vertices]
        except Exception:  # collinear cells
            pts = uv
    d = pts[:, None, :] - pts[None, :, :]
    return float(np.sqrt((d**2).sum(-1)).max())
