"""The relief of a defect region from layers of heights: height relative to the surrounding
surface on a fine raster in the region's plane, the median over many layers.

The fused TSDF mesh averages every view into 1 cm voxels within its truncation band, which flattens
depressions of a few millimetres; here each layer is kept apart. A layer is one view's stereo depth
points, or the heights of a plane sweep between two views of the flight (registration/sweep.py,
the default: several times the stereo baseline). Each layer's points go onto the raster of the
region's plane (`PlaneFrame`, from the mesh), a plane is fitted to that layer's own points on the
ring around the region (which removes its pose and depth-scale error relative to the others), and
the heights above it are averaged per raster cell. Across layers each cell takes the median. The
spall's extent is the part of the raster that lies deeper than a floor below that plane (for
sweep layers: than half the depression's depth), connected to the region; its area, depth and
volume follow.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import cv2
import numpy as np

from registration.config import ReliefConfig
from registration.raster import PlaneFrame

MIN_DEPTH_CELLS = 10  # fewer cells than this inside a rim: the whole extent is read instead


@dataclass
class ReliefMeasurement:
    area_m2: float
    max_depth_m: float
    mean_depth_m: float
    volume_m3: float
    views: int  # views that contributed
    outline_uv: np.ndarray  # (K, 2) extent outline in plane coordinates
    centroid_uv: np.ndarray  # (2,)
    coverage: float  # share of the extent's raster cells seen by at least `min_views_per_cell` views
    extent_from_depth: bool = True  # False: the extent is the region's segmented cells
    extent: np.ndarray | None = field(default=None, repr=False)  # (H, W) the extent on the raster
    depth_source: str = "stereo"  # what the layers were: "stereo" (or ground-truth) depth, or "sweep"
    # (H, W) where the volume was integrated when that is more than the extent (a segmented
    # cavity's cells and the depression just around them); None: the extent
    volume_extent: np.ndarray | None = field(default=None, repr=False)
    # a segmented cavity's cells grown over the depression around them: the raster area added to
    # theirs (m^2; the raster's discs around the cells cover more than the cells, so the area is
    # the cells' plus this); None: not grown
    grown_m2: float | None = None
    cell_layers: int = 0  # layers (views or view pairs) behind the extent's median raster cell
    inscribed_m: float = 0.0  # the extent's widest inscribed disc's diameter (m)


class ReliefAccumulator:
    """Heights of one region from view after view; `measure()` gives the spall's figures."""

    def __init__(
        self,
        plane: PlaneFrame,
        region_uv: np.ndarray,
        cell_m: float,
        cfg: ReliefConfig,
        edge_fraction: float = 0.0,
    ):
        """`edge_fraction` > 0: the extent's edge is where the depth reaches this share of the
        depression's depth (90th percentile) when that is deeper than the floor: heights from
        correlation windows blur a cavity's wall into a slope that crosses half its height at the
        wall (registration/sweep.py)."""
        self.plane, self.cfg = plane, cfg
        self.edge_fraction = edge_fraction
        res = cfg.raster_m
        pad = cfg.ring_outer_m + cfg.search_m + 2 * res
        self.lo = region_uv.min(axis=0) - pad
        hi = region_uv.max(axis=0) + pad
        self.shape = tuple(int(x) for x in np.ceil((hi - self.lo) / res).astype(int)[::-1] + 1)  # (H, W)
        foot = np.zeros(self.shape, np.uint8)
        xy = np.rint((region_uv - self.lo) / res).astype(np.int32)
        r = max(1, round(0.6 * cell_m / res))
        for x, y in xy:
            cv2.circle(foot, (int(x), int(y)), r, 1, -1)
        self.footprint = foot > 0  # the region's voted cells
        dist_m = cv2.distanceTransform((~self.footprint).astype(np.uint8), cv2.DIST_L2, 5) * res
        self.dist_m = dist_m
        self.ring = (dist_m >= cfg.ring_inner_m) & (dist_m <= cfg.ring_outer_m)
        self.window = dist_m <= cfg.ring_outer_m + cfg.search_m
        self.layers: list[np.ndarray] = []

    @property
    def views(self) -> int:
        return len(self.layers)

    def keep_layers(self, keep: np.ndarray) -> None:
        """Drop the layers where `keep` (bool per layer, in the order added) is False."""
        self.layers = [layer for layer, k in zip(self.layers, keep, strict=True) if k]

    def raster_uv(self) -> np.ndarray:
        """(H, W, 2) plane coordinates of the raster's cells."""
        H, W = self.shape
        jj, ii = np.meshgrid(np.arange(W), np.arange(H))
        return self.lo + np.stack([jj, ii], axis=-1) * self.cfg.raster_m

    def uv_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        res = self.cfg.raster_m
        return self.lo, self.lo + (np.asarray(self.shape[::-1]) - 1) * res

    def add_view(self, p_world: np.ndarray) -> bool:
        """Add one view's points (N, 3, world; any subset of its depth map). False (and nothing added)
        if the view does not cover enough of the ring to fit its own surface plane."""
        c = self.cfg
        p = np.asarray(p_world, np.float64).reshape(-1, 3)
        h = self.plane.height(p)
        near = np.abs(h) <= c.max_height_m
        uv = self.plane.to_2d(p[near])
        h = h[near]
        ij = np.rint((uv - self.lo) / c.raster_m).astype(np.int64)
        H, W = self.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < W) & (ij[:, 1] >= 0) & (ij[:, 1] < H)
        flat = ij[inside, 1] * W + ij[inside, 0]
        h, uv = h[inside], uv[inside]
        inwin = self.window.ravel()[flat]
        flat, h, uv = flat[inwin], h[inwin], uv[inwin]
        if self.ring.ravel()[flat].sum() < c.min_ring_points:
            return False
        self.layers.append((flat, h.astype(np.float32), uv.astype(np.float32)))
        return True

    def _layer(self, flat, h, uv, ring: np.ndarray) -> np.ndarray | None:
        """One view's heights above its own plane through its ring points (trimmed), per cell."""
        c = self.cfg
        H, W = self.shape
        on_ring = ring.ravel()[flat]
        if on_ring.sum() < c.min_ring_points:
            return None
        A = np.column_stack([uv[on_ring], np.ones(int(on_ring.sum()))]).astype(np.float64)
        y = h[on_ring].astype(np.float64)
        keep = np.ones(len(y), bool)
        coef = np.zeros(3)
        for _ in range(3):
            coef = np.linalg.lstsq(A[keep], y[keep], rcond=None)[0]
            r = y - A @ coef
            s = 1.4826 * np.median(np.abs(r[keep])) + 1e-5
            keep = np.abs(r) <= c.ring_trim_sigma * s
        rel = h - (uv @ coef[:2].astype(np.float32) + np.float32(coef[2]))
        s = np.bincount(flat, weights=rel, minlength=H * W)
        n = np.bincount(flat, minlength=H * W)
        with np.errstate(invalid="ignore", divide="ignore"):
            layer = (s / n).reshape(H, W).astype(np.float32)
        layer[n.reshape(H, W) < c.min_points_per_cell] = np.nan
        return layer

    def height_m(self, ring: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(median height over views (H, W), NaN where unseen; views per cell), each view levelled
        on `ring` (default: the ring around the region's cells)."""
        ring = self.ring if ring is None else ring
        layers = [x for x in (self._layer(*v, ring) for v in self.layers) if x is not None]
        if not layers:
            return np.full(self.shape, np.nan, np.float32), np.zeros(self.shape, np.int32)
        stack = np.stack(layers)
        count = np.isfinite(stack).sum(axis=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN cells
            med = np.nanmedian(stack, axis=0)
        med[count < self.cfg.min_views_per_cell] = np.nan
        return med.astype(np.float32), count

    def _depth_below(self, h: np.ndarray) -> np.ndarray:
        """Depth below the plane (m, 0 where unknown) of heights `h`: small holes filled, smoothed."""
        c = self.cfg
        depth = -_fill_holes(h, np.isfinite(h), c.hole_fill_px)
        if c.smooth_px > 1:
            valid = np.isfinite(depth)
            k = (c.smooth_px, c.smooth_px)
            num = cv2.blur(np.where(valid, depth, 0).astype(np.float32), k)
            den = cv2.blur(valid.astype(np.float32), k)
            with np.errstate(invalid="ignore", divide="ignore"):
                depth = np.where(valid, num / den, np.nan)
        return np.nan_to_num(depth, nan=0.0)

    def _ring_around(self, mask: np.ndarray) -> np.ndarray:
        """The reference ring around a mask of the raster (and the region's cells)."""
        c = self.cfg
        outside = cv2.distanceTransform((~(mask | self.footprint)).astype(np.uint8), cv2.DIST_L2, 5)
        ring = (outside * c.raster_m >= c.ring_inner_m) & (outside * c.raster_m <= c.ring_outer_m)
        return ring & self.window

    def _extent(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(extent mask, depth below the plane (>= 0)) of the depression that touches the region."""
        c = self.cfg
        depth0 = self._depth_below(h)
        extent = self._connected(depth0 >= c.floor_m)
        if extent is not None and self.edge_fraction > 0:
            edge_m = self.edge_fraction * float(np.percentile(depth0[extent], 90))
            if edge_m > c.floor_m:
                extent = self._connected(depth0 >= edge_m)
        if extent is None:
            return None
        return _close(extent, c.close_px), np.clip(depth0, 0.0, None)

    def _connected(self, deep: np.ndarray) -> np.ndarray | None:
        """The parts of `deep` within the search distance that touch the region's cells."""
        deep = deep & (self.dist_m <= self.cfg.search_m)
        _, lab = cv2.connectedComponents(deep.astype(np.uint8), connectivity=8)
        hit = np.unique(lab[self.footprint & deep])
        hit = hit[hit > 0]
        return np.isin(lab, hit) if len(hit) else None

    def measure(self, segmented: bool = False, segment_iou: float | None = None) -> ReliefMeasurement | None:
        """Extent, area, depth and volume of the depression; None if too few views or no depression.
        The ring is moved out of the depression found and the views levelled again (the voted cells
        can be smaller than the spall, and a ring inside it would lift the reference plane).

        `segmented`: the region's cells are a cavity segmented in the images, and its extent: they
        are grown over the depression around them where it is deep enough (`_grown_segment`, off
        by default), or else only their depth is measured, as `measure_within` does
        (`extent_from_depth` False; None if they lie above the ring's plane). The layers' outline
        is blurred (correlation windows, smoothing) and the images' is not. `segment_iou` (not
        None): the depression found in depth is the extent instead where it agrees with the cells
        this much (intersection over union)."""
        c = self.cfg
        if self.views < c.min_views:
            return None
        h, count = self.height_m()
        got = self._depression(h, count)
        if segmented:
            if got is not None:
                inter = float((got[0] & self.footprint).sum())
                union = float((got[0] | self.footprint).sum())
                if segment_iou is not None and inter / max(union, 1.0) >= segment_iou:
                    return self._figures(*got)
                grown = self._grown_segment(got[1])
                if grown is not None:
                    m = self.measure_within(grown, True, self._volume_extent(got, grown))
                    if m is not None:
                        m.grown_m2 = float(grown.sum() - self.footprint.sum()) * c.raster_m**2
                        return m
            return self.measure_within(self.footprint, False, self._volume_extent(got))
        return None if got is None else self._figures(*got)

    def _grown_segment(self, depth: np.ndarray) -> np.ndarray | None:
        """A segmented cavity's cells grown over the depression around them out to where its depth
        falls to `cfg.segment_grow_fraction` of the cells' depth (90th percentile) and at most
        `cfg.segment_grow_depths` times that depth away from them, or None (off, too shallow to
        tell, or grown past `cfg.segment_grow_max` times the cells' area).

        The images segment a cavity's dark core, the rest of its opening at best in part
        (`evidence.cavity_openings`), and the layers' depth is blurred past its wall (correlation
        windows, smoothing), so neither outline is the cavity's: a blurred wall crosses half its
        depth where the wall is, and a wall of broken concrete (45 degrees or steeper) runs out no
        farther than the cavity is deep.
        `depth`: below the plane levelled outside the depression (m, >= 0)."""
        c = self.cfg
        if c.segment_grow_fraction <= 0:
            return None
        core_m = float(np.percentile(depth[self.footprint], 90))
        edge_m = c.segment_grow_fraction * core_m
        if edge_m <= c.floor_m:
            return None
        deep = self._connected((depth >= edge_m) & (self.dist_m <= c.segment_grow_depths * core_m))
        if deep is None:
            return None
        grown = _close(deep | self.footprint, c.close_px)
        return grown if grown.sum() <= c.segment_grow_max * self.footprint.sum() else None

    def _volume_extent(
        self, got: tuple[np.ndarray, np.ndarray, np.ndarray] | None, extent: np.ndarray | None = None
    ) -> np.ndarray:
        """A segmented cavity's extent (default: its cells) and the depression found in depth within
        `cfg.volume_margin_m` of it: the layers' blur (correlation windows, smoothing) spreads
        the cavity's depth past its outline, and the depth there is still the cavity's volume."""
        if got is None or self.cfg.volume_margin_m <= 0:
            return self.footprint if extent is None else extent
        if extent is None:
            extent, dist_m = self.footprint, self.dist_m
        else:
            dist_m = cv2.distanceTransform((~extent).astype(np.uint8), cv2.DIST_L2, 5) * self.cfg.raster_m
        return extent | (got[0] & (dist_m <= self.cfg.volume_margin_m))

    def measure_within(
        self, extent: np.ndarray, from_depth: bool = True, volume_extent: np.ndarray | None = None
    ) -> ReliefMeasurement | None:
        """Depth and volume over a given extent (a mask of this raster, e.g. found with other
        layers; the volume over `volume_extent` when given), the layers levelled on the ring
        around both; None if too few views or the extent lies above that plane."""
        if self.views < self.cfg.min_views or extent.shape != self.shape or not extent.any():
            return None
        both = extent if volume_extent is None else extent | volume_extent
        h, count = self.height_m(self._ring_around(both))
        depth = self._depth_below(h)
        if self._above_plane(extent, depth):
            return None
        m = self._figures(extent, depth, count, volume_extent)
        m.extent_from_depth = from_depth
        return m

    def _above_plane(self, extent: np.ndarray, depth: np.ndarray) -> bool:
        """Whether most of the extent lies above its reference plane (median depth below the plane
        under -`cfg.floor_m`): the ring is not the surface around a cavity (a corner, the ground at
        a pier's foot), and the layers measure no spall there."""
        return float(np.median(depth[extent])) < -self.cfg.floor_m

    def layer_depths_m(self, extent: np.ndarray, min_seen: float = 0.3) -> np.ndarray:
        """Each layer's mean depth (m) below its own plane through the ring around `extent` (a mask
        of this raster) over the extent's cells; NaN for a layer that sees under `min_seen` of
        them or too little of the ring."""
        ring = self._ring_around(extent)
        n = max(int(extent.sum()), 1)
        out = np.full(len(self.layers), np.nan)
        for i, v in enumerate(self.layers):
            layer = self._layer(*v, ring)
            if layer is None:
                continue
            seen = np.isfinite(layer) & extent
            if seen.sum() >= min_seen * n:
                out[i] = -float(layer[seen].mean())
        return out

    def _depression(
        self, h: np.ndarray, count: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(extent, depth, views per cell) of the depression in the heights `h` (levelled on the
        region's ring), the ring moved out of it."""
        c = self.cfg
        got = self._extent(h)
        for _ in range(c.ring_iterations):
            if got is None:
                return None
            ring = self._ring_around(got[0])
            if ring.sum() < 0.3 * self.ring.sum():
                break  # the depression fills the window: keep the first ring
            h, count = self.height_m(ring)
            got = self._extent(h)
        return None if got is None else (got[0], got[1], count)

    def _figures(
        self, extent: np.ndarray, d: np.ndarray, count: np.ndarray, volume_extent: np.ndarray | None = None
    ) -> ReliefMeasurement:
        """Area and depths over `extent`, the volume over `volume_extent` (default: the extent).
        `d`: depth below the plane (m, signed: the noise of flat cells sums to about nothing)."""
        c = self.cfg
        cell = c.raster_m**2
        area = float(extent.sum()) * cell
        vol = max(float(d[extent if volume_extent is None else volume_extent].sum()) * cell, 0.0)
        d = np.clip(d, 0.0, None)
        ys, xs = np.nonzero(extent)
        w = d[extent] + 1e-9
        centroid = self.lo + np.array([np.average(xs, weights=w), np.average(ys, weights=w)]) * c.raster_m
        cnts, _ = cv2.findContours(extent.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        big = max(cnts, key=cv2.contourArea).reshape(-1, 2)
        return ReliefMeasurement(
            area_m2=area,
            max_depth_m=float(np.percentile(d[self._max_depth_cells(extent, count)], c.max_depth_percentile)),
            mean_depth_m=vol / max(area, 1e-12),
            volume_m3=vol,
            views=self.views,
            outline_uv=self.lo + big.astype(float) * c.raster_m,
            centroid_uv=centroid,
            coverage=float(np.mean(count[extent] >= c.min_views_per_cell)),
            cell_layers=int(np.median(count[extent])),
            inscribed_m=inscribed_diameter_m(extent, c.raster_m),
            extent=extent,
            volume_extent=volume_extent,
        )

    def _max_depth_cells(
        self, extent: np.ndarray, count: np.ndarray, min_cells: int = MIN_DEPTH_CELLS
    ) -> np.ndarray:
        """The extent's cells its max depth is read on: inside its rim (`cfg.max_depth_inset_m`),
        with every cell of their smoothing window seen by at least `cfg.max_depth_min_layer_share`
        of the layers that the extent's median cell has (`count`: layers per cell); the cells
        inside the rim where under `min_cells` are."""
        c = self.cfg
        inside = _inside(extent, c.max_depth_inset_m / c.raster_m, min_cells)
        if c.max_depth_min_layer_share <= 0:
            return inside
        need = max(c.min_views_per_cell, int(np.ceil(c.max_depth_min_layer_share * np.median(count[extent]))))
        well_seen = (count >= need).astype(np.uint8)
        if c.smooth_px > 1:  # the smoothing carries a poorly seen cell's depth this far
            well_seen = cv2.erode(well_seen, np.ones((c.smooth_px, c.smooth_px), np.uint8))
        cells = inside & (well_seen > 0)
        return cells if cells.sum() >= min_cells else inside


def _depth_inside_px(mask: np.ndarray) -> np.ndarray:
    """Each cell's distance (px) to the outside of `mask`; the raster's border counts as outside."""
    return cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]


def inscribed_diameter_m(mask: np.ndarray, cell_m: float) -> float:
    """Diameter (m) of the widest disc inside a mask of a raster of `cell_m` cells."""
    if not mask.any():
        return 0.0
    return 2.0 * float(_depth_inside_px(mask).max()) * cell_m


def _inside(mask: np.ndarray, inset_px: float, min_cells: int = MIN_DEPTH_CELLS) -> np.ndarray:
    """The cells of `mask` farther than `inset_px` from its outline; `mask` where under `min_cells`
    are (a small extent)."""
    if inset_px <= 0:
        return mask
    inner = _depth_inside_px(mask) > inset_px
    return inner if inner.sum() >= min_cells else mask


def _fill_holes(h: np.ndarray, seen: np.ndarray, px: int) -> np.ndarray:
    if px <= 0 or seen.all():
        return h
    k = (2 * px + 1, 2 * px + 1)
    num = cv2.boxFilter(np.where(seen, h, 0).astype(np.float32), -1, k, normalize=False)
    den = cv2.boxFilter(seen.astype(np.float32), -1, k, normalize=False)
    out = h.copy()
    hole = ~seen & (den > 0)
    out[hole] = num[hole] / den[hole]
    return out


def _close(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, k) > 0


def plane_of(normal_world: np.ndarray, centroid_world: np.ndarray) -> PlaneFrame:
    """The plane through a point with a normal (a defect's reference surface)."""
    n = np.asarray(normal_world, float)
    c = np.asarray(centroid_world, float)
    return PlaneFrame.from_plane(n, -float(n @ c), c)


def _world_box(acc: ReliefAccumulator) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = acc.uv_bounds()
    uv = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [lo[0], hi[1]], [hi[0], hi[1]]])
    corners = acc.plane.to_3d(uv)
    off = acc.cfg.max_height_m * acc.plane.normal
    pts = np.concatenate([corners + off, corners - off])
    return pts.min(axis=0), pts.max(axis=0)


def measure_reliefs(
    regions: list[tuple[str, PlaneFrame, np.ndarray, list[int]]],
    view_points,
    cfg: ReliefConfig,
    cell_m: float,
    on_view=None,
    segmented: set[str] | frozenset[str] = frozenset(),
    segment_iou: float | None = None,
) -> dict[str, ReliefMeasurement]:
    """Relief figures of regions (id, plane, cell positions in the plane (K, 2), view indices best
    first). `view_points(index) -> (points (N, 3) world, pixels) | None` gives a view's depth; each
    view is computed once for all regions that use it. `on_view()` is called after each view.
    Regions in `segmented` are cavities segmented in the images (`ReliefAccumulator.measure`,
    `segment_iou`)."""
    edge = cfg.stereo_edge_fraction
    accs = {rid: ReliefAccumulator(plane, uv, cell_m, cfg, edge) for rid, plane, uv, _ in regions}
    boxes = {rid: _world_box(a) for rid, a in accs.items()}
    users: dict[int, list[str]] = {}
    for rid, _, _, views in regions:
        for v in views[: cfg.views]:
            users.setdefault(int(v), []).append(rid)
    for index in sorted(users):
        got = view_points(index)
        if got is not None:
            p = got[0]
            for rid in users[index]:
                lo, hi = boxes[rid]
                inside = np.all((p >= lo) & (p <= hi), axis=1)
                if inside.any():
                    accs[rid].add_view(p[inside])
        if on_view is not None:
            on_view()
    out = {}
    for rid, acc in accs.items():
        m = acc.measure(rid in segmented, segment_iou)
        if m is not None:
            out[rid] = m
    return out
