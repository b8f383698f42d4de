"""Heights above a defect's plane from pairs of views by plane sweep (motion stereo).

The left-right stereo pair has a 0.11 m baseline: at 1.5 m a spall 20 mm deep moves the disparity
by under a pixel, and SGBM's block and smoothness terms flatten it. Two views of the flight taken
farther apart (0.2-0.6 m) see the same relief with several times the parallax. For every raster
cell of the region's plane (`PlaneFrame`) and every candidate height h along the plane's normal,
the point is projected into both views and the two images are sampled there; the height whose
patches (`patch_m` on the plane) agree best by zero-mean normalised cross-correlation is the
cell's height (parabola through the best score and its neighbours). Cells whose best score is
low or not clearly better than the sweep's ends are left unknown. A second sweep with a smaller
patch then searches near each cell's height only (`refine_patch_m`, `refine_range_m`): the large
patch settles the height without ambiguity, the small one rounds walls and floor off less.
A region's pairs first average their large-patch correlation (Okutomi and Kanade's multiple-baseline
stereo), and each pair searches only near the best height of that average: in a shadowed cavity a
single pair's correlation has broad false maxima, at heights that differ from pair to pair.

A relative pose error of the two views mostly adds a plane (offset and tilt) to the heights,
which the relief's levelling on the ring around the region removes (registration/relief.py).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from flightlog import CameraCalibration
from registration.config import ReliefConfig, SweepConfig
from registration.evidence import odd_px
from registration.raster import PlaneFrame
from registration.relief import ReliefAccumulator, ReliefMeasurement


@dataclass
class SweepView:
    """A gray image (float32) and its camera pose."""

    image: np.ndarray
    T_world_cam: np.ndarray

    @property
    def centre_world(self) -> np.ndarray:
        return self.T_world_cam[:3, 3]


def sweep_resolves(width_m: float, cfg: SweepConfig) -> bool:
    """Whether the sweep resolves a spall's depth: its widest inscribed disc (m) spans at least
    `cfg.min_resolved_patches` of the finest correlation patch (a narrower cavity's floor is
    averaged with the face and its walls)."""
    patch_m = cfg.refine_patch_m if cfg.refine_patch_m is not None else cfg.patch_m
    return width_m >= cfg.min_resolved_patches * patch_m


def _max_radius2(cam: CameraCalibration) -> float:
    """Squared normalised radius of the image's corners (undistorted), with a margin."""
    corners = np.array([[0, 0], [cam.width - 1, 0], [0, cam.height - 1], [cam.width - 1, cam.height - 1]])
    return 1.2 * float((cam.undistort_normalized(corners.astype(np.float64)) ** 2).sum(axis=1).max())


def _sample(cam: CameraCalibration, view: SweepView, X_world: np.ndarray, shape, max_r2: float) -> np.ndarray:
    """The view's intensities at world points (H*W, 3) as an (H, W) raster; NaN outside the image,
    beyond the squared normalised radius `max_r2` (`_max_radius2`) or behind the camera."""
    R, t = view.T_world_cam[:3, :3], view.T_world_cam[:3, 3]
    p_cam = (X_world - t) @ R
    front = p_cam[:, 2] > 1e-3
    # far outside the field of view the distortion polynomial folds points back into the image
    xn = p_cam[:, :2] / np.where(front, p_cam[:, 2], 1.0)[:, None]
    front &= np.einsum("ij,ij->i", xn, xn) <= max_r2
    px = np.full((len(X_world), 2), -1e6, np.float32)
    if front.any():
        px[front] = cam.project(p_cam[front]).astype(np.float32)
    H, W = shape
    mx, my = px[:, 0].reshape(H, W), px[:, 1].reshape(H, W)
    out = cv2.remap(view.image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    h, w = view.image.shape[:2]
    inside = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
    return np.where(inside, out, np.nan).astype(np.float32)


def _zncc(a: np.ndarray, b: np.ndarray, k: int) -> np.ndarray:
    """Zero-mean normalised cross-correlation of k x k patches of two rasters (NaN: not sampled)."""
    valid = np.isfinite(a) & np.isfinite(b)
    a0, b0 = np.where(valid, a, 0.0).astype(np.float32), np.where(valid, b, 0.0).astype(np.float32)
    box = lambda x: cv2.boxFilter(x, -1, (k, k), normalize=False, borderType=cv2.BORDER_CONSTANT)  # noqa: E731
    n = box(valid.astype(np.float32))
    sa, sb = box(a0), box(b0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = box(a0 * b0) - sa * sb / n
        va = box(a0 * a0) - sa * sa / n
        vb = box(b0 * b0) - sb * sb / n
        score = cov / np.sqrt(np.maximum(va * vb, 1e-12))
    score[(n < 0.8 * k * k) | (va <= 1e-6 * n) | (vb <= 1e-6 * n)] = np.nan
    return score


@dataclass
class PairScores:
    """One view pair's correlation over the sweep: ZNCC (levels, H, W) of the large patch and of the
    small one (None: no second pass) at each height level (m above the plane)."""

    heights: np.ndarray
    coarse: np.ndarray
    fine: np.ndarray | None


def pair_scores(
    cam: CameraCalibration,
    ref: SweepView,
    other: SweepView,
    plane: PlaneFrame,
    uv: np.ndarray,
    raster_m: float,
    cfg: SweepConfig,
    face: np.ndarray | None = None,
) -> PairScores:
    """The two views' correlation at every height of the sweep for the raster cells at plane
    coordinates `uv` (H, W, 2), `raster_m` apart; `other` aligned to `ref` across the baseline
    first (`residual_shift_m` on the `face` cells, (H, W) bool, all: None)."""
    H, W = uv.shape[:2]
    base = plane.to_3d(uv.reshape(-1, 2))
    heights = np.arange(-cfg.depth_range_m, cfg.height_range_m + 1e-12, cfg.step_m)
    max_r2 = _max_radius2(cam)
    patches = [cfg.patch_m] + ([cfg.refine_patch_m] if cfg.refine_patch_m is not None else [])
    ks = [max(3, odd_px(p / raster_m)) for p in patches]  # in raster cells
    if cfg.highpass_m > 0:
        ref, other = (_highpass(cam, v, plane, cfg.highpass_m) for v in (ref, other))
    if cfg.align_max_m > 0:
        face = np.ones((H, W), bool) if face is None else face
        shift = residual_shift_m(cam, ref, other, plane, base, face, raster_m, max_r2, cfg.align_max_m)
        base = (base, base + shift[0] * plane.e1 + shift[1] * plane.e2)
    scores = _scores(cam, ref, other, plane, base, heights, (H, W), ks, max_r2)
    return PairScores(heights, scores[0], scores[1] if len(scores) > 1 else None)


def heights_of(
    ps: PairScores, cfg: SweepConfig, guide_m: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(height (H, W) m, NaN where unknown; best score) of a pair's cells. `guide_m` (H, W; NaN:
    none): the large patch's best is searched only within `cfg.refine_range_m` of it. With a small
    patch, a second search within `cfg.refine_range_m` of each cell's first height: the large
    patch finds the height without ambiguity, the small one blurs the cavity's walls and floor
    less. A cell keeps its first height where the second is not confident."""
    heights = ps.heights
    coarse = ps.coarse
    if guide_m is not None:
        near = np.abs(heights[:, None, None] - guide_m[None]) <= cfg.refine_range_m + 1e-9
        coarse = np.where(near | ~np.isfinite(guide_m)[None], coarse, np.nan)
    h, top = _best(coarse, heights, cfg.step_m, cfg.min_score)
    if ps.fine is None or not np.isfinite(h).any():
        return h, top
    near = np.abs(heights[:, None, None] - h[None]) <= cfg.refine_range_m + 1e-9  # False where h is NaN
    h_fine, top_fine = _best(np.where(near, ps.fine, np.nan), heights, cfg.step_m, cfg.min_score)
    take = np.isfinite(h_fine)
    return np.where(take, h_fine, h), np.where(take, top_fine, top)


def _highpass(cam: CameraCalibration, view: SweepView, plane: PlaneFrame, sigma_m: float) -> SweepView:
    """The view with its image's smooth shading removed: minus a Gaussian blur `sigma_m` wide on
    the plane (in pixels at the view's distance from it). The correlation of two smooth
    intensity ramps is high whatever their shift, so a shaded cavity wall would match at many
    heights."""
    range_m = max(abs(float(plane.height(view.centre_world[None])[0])), 1e-3)
    sigma_px = sigma_m * float(cam.K[0, 0]) / range_m
    img = view.image.astype(np.float32)
    return SweepView(img - cv2.GaussianBlur(img, (0, 0), sigma_px), view.T_world_cam)


def multi_baseline_guide(
    pairs: list[PairScores], cfg: SweepConfig, face: np.ndarray
) -> tuple[np.ndarray, list[float]]:
    """(height per cell (H, W) m, NaN where unknown; each pair's height offset m) of the best of the
    pairs' large-patch correlations averaged over pairs (Okutomi and Kanade's multiple-baseline
    stereo): a pair's false match sits at a height that depends on its baseline, the true one at
    the same height in all of them, so the average settles cells where single pairs match a
    shadowed cavity's shading at the wrong height. Each pair's curves are first moved by its
    offset, the median height of its own best matches on the `face` cells (a relative pose error
    along the baseline is a height), so the guide for pair i is guide + offset[i]."""
    offsets, moved = [], []
    step = cfg.step_m
    for ps in pairs:
        h, _ = _best(ps.coarse, ps.heights, step, cfg.min_score)
        on_face = h[face & np.isfinite(h)]
        off = float(np.median(on_face)) if len(on_face) else 0.0
        n = len(ps.heights)
        k = int(np.clip(round(off / step), 1 - n, n - 1))
        shifted = np.full_like(ps.coarse, np.nan)
        if k >= 0:
            shifted[: n - k] = ps.coarse[k:]
        else:
            shifted[-k:] = ps.coarse[: n + k]
        offsets.append(k * step)
        moved.append(shifted)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # levels no pair sampled
        mean = np.nanmean(np.stack(moved), axis=0)
    guide, _ = _best(mean, pairs[0].heights, step, -1.0)
    return guide, offsets


def residual_shift_m(
    cam: CameraCalibration,
    ref: SweepView,
    other: SweepView,
    plane: PlaneFrame,
    base: np.ndarray,
    face: np.ndarray,
    raster_m: float,
    max_r2: float,
    max_m: float,
    iterations: int = 3,
) -> np.ndarray:
    """(2,) shift (m, along the plane's e1, e2) of `other`'s sampling that aligns its image of the
    plane with `ref`'s across the baseline, by phase correlation of both views sampled on the
    plane's raster on the `face` cells ((H, W) bool; the region's relief has its own parallax),
    re-estimated after each shift. The two views' relative pose error moves the whole raster;
    across the epipolar line no height can undo that, and the sweep would find nothing (along it,
    a shift is a height: left to the sweep).
    Zero where the views overlap too little, or the shift found is larger than `max_m` or under a
    quarter of a raster cell."""
    shape = face.shape
    a = _sample(cam, ref, base, shape, max_r2)
    if (np.isfinite(a) & face).sum() < 0.25 * face.size or min(shape) < 8:
        return np.zeros(2)
    d = other.centre_world - ref.centre_world
    along = np.array([d @ plane.e1, d @ plane.e2])
    along = along / np.linalg.norm(along) if np.linalg.norm(along) > 1e-6 else np.zeros(2)
    window = cv2.createHanningWindow(shape[::-1], cv2.CV_64F)
    shift = np.zeros(2)
    for _ in range(iterations):
        b = _sample(cam, other, base + shift[0] * plane.e1 + shift[1] * plane.e2, shape, max_r2)
        both = np.isfinite(a) & np.isfinite(b) & face
        if both.sum() < 0.25 * face.size:
            return np.zeros(2)
        a0 = np.where(both, a - a[both].mean(), 0.0).astype(np.float64)
        b0 = np.where(both, b - b[both].mean(), 0.0).astype(np.float64)
        (dx, dy), _ = cv2.phaseCorrelate(a0, b0, window)  # b(x) = a(x - d): sample b at x + d
        step = np.array([dx, dy]) * raster_m
        step -= (step @ along) * along
        shift += step
        if np.linalg.norm(shift) > max_m:
            return np.zeros(2)
        if np.linalg.norm(step) < 0.05 * raster_m:
            break
    # below a quarter cell the estimate is at its own bias (0.5 mm of a true 0 on the synthetic
    # cavity), and so small an offset costs the 30 mm patches nothing
    return shift if np.linalg.norm(shift) >= 0.25 * raster_m else np.zeros(2)


def _scores(cam, ref, other, plane, base, heights, shape, ks: list[int], max_r2: float) -> list[np.ndarray]:
    """Per patch size k in `ks`, the ZNCC (len(heights), H, W) of the two views' k x k patches
    around the raster points `base` (H*W, 3, world; or a pair: the points sampled in `ref`, those
    in `other`) moved by each height along the plane's normal; each height's two images are
    sampled once for all sizes."""
    base_ref, base_other = base if isinstance(base, tuple) else (base, base)
    scores = [np.full((len(heights), *shape), np.nan, np.float32) for _ in ks]
    for i, h in enumerate(heights):
        a = _sample(cam, ref, base_ref + h * plane.normal, shape, max_r2)
        b = _sample(cam, other, base_other + h * plane.normal, shape, max_r2)
        for stack, k in zip(scores, ks, strict=True):
            stack[i] = _zncc(a, b, k)
    return scores


def _best(scores: np.ndarray, heights: np.ndarray, step_m: float, min_score: float):
    """(height (H, W), NaN where unknown; best score) from scores over heights: the best level,
    refined by a parabola through it and its neighbours; unknown where the best score is below
    `min_score`, or the best is at the end of the levels searched (or next to an unsearched one)."""
    filled = np.where(np.isfinite(scores), scores, -np.inf)
    best = np.argmax(filled, axis=0)
    top = np.take_along_axis(filled, best[None], 0)[0]
    lo, hi = np.clip(best - 1, 0, len(heights) - 1), np.clip(best + 1, 0, len(heights) - 1)
    s_lo = np.take_along_axis(filled, lo[None], 0)[0]
    s_hi = np.take_along_axis(filled, hi[None], 0)[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        denom = s_lo - 2 * top + s_hi
        offset = np.where(np.isfinite(denom) & (denom < 0), 0.5 * (s_lo - s_hi) / denom, 0.0)
    h_best = heights[best] + np.clip(offset, -0.5, 0.5) * step_m
    interior = (best > 0) & (best < len(heights) - 1) & np.isfinite(s_lo) & np.isfinite(s_hi)
    ok = np.isfinite(top) & (top >= min_score) & interior
    return np.where(ok, h_best, np.nan), np.where(np.isfinite(top), top, np.nan)


def pick_pairs(centres_world: np.ndarray, cfg: SweepConfig) -> list[tuple[int, int]]:
    """Pairs (reference, other) of view positions (N, 3), best views first, up to `cfg.pairs`: each
    view with the farthest other view within the baseline range, and with the farthest on the
    opposite side of it too, so that the pairs' occlusions (a cavity wall hidden from one view)
    fall on different cells and the median across pairs removes them. No pair twice."""
    out: list[tuple[int, int]] = []
    seen: set[frozenset[int]] = set()
    for i in range(len(centres_world)):
        d = centres_world - centres_world[i]
        b = np.linalg.norm(d, axis=1)
        ok = np.nonzero((b >= cfg.min_baseline_m) & (b <= cfg.max_baseline_m))[0]
        ok = [int(j) for j in ok[np.argsort(-b[ok])] if frozenset((i, int(j))) not in seen]
        if not ok:
            continue
        picks = [ok[0]]
        opposite = [j for j in ok[1:] if d[j] @ d[ok[0]] < 0]
        if opposite:
            picks.append(opposite[0])
        for j in picks:
            if len(out) < cfg.pairs:
                out.append((i, j))
                seen.add(frozenset((i, j)))
    return out


def agreeing_layers(depth_m: np.ndarray, cfg: ReliefConfig) -> np.ndarray | None:
    """Which view pairs agree on a region's mean depth (m per pair, NaN: not seen), as a bool per
    pair, or None when too few do. All pairs that saw it, when at least `cfg.min_views` did and
    their spread (standard deviation) is within `cfg.sweep.agree_rel` of their median plus
    `cfg.sweep.agree_abs_m`. Otherwise those within that band of the median, when at least
    `cfg.min_views` and `cfg.sweep.agree_min_share` of the pairs are, and none of the others reads
    the spall deeper.

    A pair on weakly textured concrete can match noise and read any depth: a consensus of the
    others stands without it. A pair whose poses are locally wrong by more than the spall sweeps
    the flat surface beside it and reads it shallow, and a few such pairs can agree with each
    other and outvote the right ones, which read it deeper: then the spall is left to stereo,
    whose depth does not depend on the trajectory."""
    seen = np.isfinite(depth_m)
    if seen.sum() < cfg.min_views:
        return None
    med = float(np.median(depth_m[seen]))
    band = cfg.sweep.agree_rel * abs(med) + cfg.sweep.agree_abs_m
    if float(np.std(depth_m[seen])) <= band:
        return seen
    off = np.where(seen, depth_m - med, 0.0)  # from the median, 0 where not seen
    agree = seen & (np.abs(off) <= band)
    n = int(agree.sum())
    if n < cfg.min_views or n < cfg.sweep.agree_min_share * seen.sum() or (off > band).any():
        return None
    return agree


def sweep_reliefs(
    regions: list[tuple[str, PlaneFrame, np.ndarray, list[int]]],
    view_of: Callable[[int], SweepView | None],
    cam: CameraCalibration,
    cfg: ReliefConfig,
    cell_m: float,
    on_region: Callable[[], None] | None = None,
    segmented: set[str] | frozenset[str] = frozenset(),
    segment_iou: float | None = None,
    extents: dict[str, ReliefMeasurement] | None = None,
) -> dict[str, ReliefMeasurement]:
    """Relief figures of regions (id, plane, cell positions in the plane (K, 2), view indices best
    first) with one layer of heights per view pair of the region's best `cfg.views` views
    (`pick_pairs`); otherwise as `relief.measure_reliefs` (`view_of(index)`: a view or None when it
    is unusable; `on_region()` after each region).

    `extents`: per region, a measurement of the same raster (the stereo layers') whose extent is
    kept: stereo outlines a cavity sharply where it resolves it, the sweep measures its depth where
    enough of its pairs agree (`agreeing_layers`, with those pairs only; otherwise no measurement:
    the stereo one stands). The other
    regions take the sweep's own extent."""
    out = {}
    layer_cfg = cfg.model_copy(update={"smooth_px": cfg.sweep.smooth_px})
    for rid, plane, uv, views in regions:
        acc = ReliefAccumulator(plane, uv, cell_m, layer_cfg, cfg.sweep.edge_fraction)
        grid = acc.raster_uv()
        face = acc.dist_m >= cfg.ring_inner_m  # the surface around the region's cells
        loaded = [sv for sv in (view_of(int(v)) for v in views[: cfg.views]) if sv is not None]
        if len(loaded) >= 2:
            centres = np.array([sv.centre_world for sv in loaded])
            scores = [
                pair_scores(cam, loaded[a], loaded[b], plane, grid, cfg.raster_m, cfg.sweep, face)
                for a, b in pick_pairs(centres, cfg.sweep)
            ]
            guide, offsets = None, [0.0] * len(scores)
            if cfg.sweep.multi_baseline and len(scores) >= 2:
                guide, offsets = multi_baseline_guide(scores, cfg.sweep, face)
            for ps, off in zip(scores, offsets, strict=True):
                h, _ = heights_of(ps, cfg.sweep, None if guide is None else guide + off)
                ok = np.isfinite(h)
                acc.add_view(plane.to_3d(grid[ok]) + h[ok][:, None] * plane.normal)
        given = (extents or {}).get(rid)
        if given is not None and given.extent is not None:
            agree = agreeing_layers(acc.layer_depths_m(given.extent), cfg)
            m = None  # without a consensus of pairs the stereo measurement stands
            if agree is not None:
                acc.keep_layers(agree)
                m = acc.measure_within(given.extent, given.extent_from_depth, given.volume_extent)
                share = cfg.sweep.stereo_resolved_share
                if m is not None and given.extent_from_depth and given.max_depth_m < share * m.max_depth_m:
                    # stereo read it shallow and outlined only its deeper middle
                    m = acc.measure() or m
            if m is not None:
                m.grown_m2 = given.grown_m2
        else:
            m = acc.measure(rid in segmented, segment_iou)
        if m is not None:
            m.depth_source = "sweep"
            out[rid] = m
        if on_region is not None:
            on_region()
    return out
