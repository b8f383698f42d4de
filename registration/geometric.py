"""A geometric depth-edge detector after the sidewalk trip-hazard system: Canny edges on the depth
image are seeds; from each seed, regions of similar depth (neighbour to neighbour within
`similarity_m`) are grown on both sides of the edge within `radius_px`; the edge is a true depth
step when the two regions stay apart and their depths differ by more than `step_m`. Slits (a side
region narrower than `slit_max_width_px`, a gap between two parallel edges) are removed.
`sobel_edges` is the baseline: the depth gradient magnitude above a threshold."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from registration.config import GeometricConfig


@dataclass
class DepthEdges:
    mask: np.ndarray  # (H, W) bool, true depth-step edges
    seeds: np.ndarray  # (H, W) bool, Canny seeds
    steps_m: list[float]  # depth step of each accepted edge component
    labels: np.ndarray | None = None  # (H, W) int32: k + 1 on the pixels of accepted component k

    def step_map_m(self) -> np.ndarray:
        """(H, W) float32: each edge pixel's component step (m), NaN elsewhere."""
        out = np.full(self.mask.shape, np.nan, np.float32)
        if self.labels is not None and self.steps_m:
            lut = np.concatenate([[np.nan], np.asarray(self.steps_m, np.float32)])
            out = lut[self.labels].astype(np.float32)
        return out


def _filled(depth_m: np.ndarray, smooth_px: int, passes: int = 1) -> tuple[np.ndarray, np.ndarray]:
    valid = np.isfinite(depth_m) & (depth_m > 0)
    d = np.where(valid, depth_m, 0).astype(np.float32)
    # small holes (stereo rejections) take the mean of their valid 5x5 neighbours
    num = cv2.boxFilter(d, -1, (5, 5), normalize=False)
    den = cv2.boxFilter(valid.astype(np.float32), -1, (5, 5), normalize=False)
    hole = ~valid & (den >= 3)
    d[hole] = num[hole] / den[hole]
    valid = valid | hole
    for _ in range(passes if smooth_px > 1 else 0):
        d = cv2.medianBlur(d, 3 if smooth_px <= 3 else 5)  # OpenCV's float median takes 3 or 5
    return d, valid


def canny_seeds(depth_m: np.ndarray, valid: np.ndarray, cfg: GeometricConfig) -> np.ndarray:
    """Canny on the depth image in units of `canny_mm_per_level` (16-bit gradients, no 8-bit clipping)."""
    scale = 1000.0 / cfg.canny_mm_per_level
    z = depth_m * scale
    dx = cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=3)
    dy = cv2.Sobel(z, cv2.CV_32F, 0, 1, ksize=3)
    dx = np.clip(dx, -32000, 32000).astype(np.int16)
    dy = np.clip(dy, -32000, 32000).astype(np.int16)
    edges = cv2.Canny(dx, dy, cfg.canny_low, cfg.canny_high, L2gradient=True) > 0
    return edges & (cv2.erode(valid.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0)


@dataclass
class _Grown:
    """A grown region inside its window (x0, y0 of the window in the image)."""

    mask: np.ndarray  # (h, w) bool in the window
    x0: int
    y0: int

    def contains(self, x: int, y: int) -> bool:
        h, w = self.mask.shape
        return 0 <= x - self.x0 < w and 0 <= y - self.y0 < h and bool(self.mask[y - self.y0, x - self.x0])

    def median(self, depth: np.ndarray) -> float:
        h, w = self.mask.shape
        return float(np.median(depth[self.y0 : self.y0 + h, self.x0 : self.x0 + w][self.mask]))


def _grow(depth: np.ndarray, valid: np.ndarray, seed_xy: tuple[int, int], cfg: GeometricConfig) -> _Grown:
    """Connected region within `similarity_m` of the seed's depth, inside the radius window (relative to the
    seed: median filtering of a noisy step leaves a ramp that neighbour-to-neighbour growth would cross)."""
    h, w = depth.shape
    x, y = seed_xy
    r = cfg.radius_px
    x0, y0, x1, y1 = max(x - r, 0), max(y - r, 0), min(x + r + 1, w), min(y + r + 1, h)
    win = np.ascontiguousarray(depth[y0:y1, x0:x1])
    mask = np.zeros((y1 - y0 + 2, x1 - x0 + 2), np.uint8)
    mask[1:-1, 1:-1][~valid[y0:y1, x0:x1]] = 1  # invalid pixels block the growth
    tol = float(cfg.similarity_m)
    flags = 4 | cv2.FLOODFILL_MASK_ONLY | cv2.FLOODFILL_FIXED_RANGE | (255 << 8)
    cv2.floodFill(win, mask, (x - x0, y - y0), 0, tol, tol, flags)
    return _Grown(mask[1:-1, 1:-1] == 255, x0, y0)


def _width_px(region: np.ndarray) -> float:
    """Mean width of a region: twice its area over its perimeter."""
    cnts, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    perim = sum(cv2.arcLength(c, True) for c in cnts)
    return 2.0 * float(region.sum()) / max(perim, 1.0)


def detect_depth_edges(depth_m: np.ndarray, cfg: GeometricConfig | None = None, seeds_per_edge: int = 4
                       ) -> DepthEdges:  # fmt: skip
    """True depth-step edges of a z-depth image (m, NaN or 0 where invalid)."""
    cfg = cfg or GeometricConfig()
    depth, valid = _filled(np.asarray(depth_m, np.float32), cfg.smooth_px, cfg.smooth_passes)
    seeds = canny_seeds(depth, valid, cfg)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(seeds.astype(np.uint8), connectivity=8)
    gx = cv2.Sobel(depth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(depth, cv2.CV_32F, 0, 1, ksize=3)
    out = np.zeros(depth.shape, bool)
    labels = np.zeros(depth.shape, np.int32)
    steps = []
    off = 3  # px either side of the edge where the regions start
    h, w = depth.shape
    flat = lab.ravel()
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], np.arange(n + 1))
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < cfg.min_edge_pixels:
            continue
        pix = order[starts[k] : starts[k + 1]]
        ys, xs = np.divmod(pix, w)
        pick = np.linspace(0, len(xs) - 1, min(seeds_per_edge, len(xs))).astype(int)
        votes = []
        for i in pick:
            x, y = int(xs[i]), int(ys[i])
            g = np.array([gx[y, x], gy[y, x]])
            if not np.any(g):
                continue
            g = g / np.linalg.norm(g)
            a = (round(x - off * g[0]), round(y - off * g[1]))
            b = (round(x + off * g[0]), round(y + off * g[1]))
            if not all(0 <= p[0] < w and 0 <= p[1] < h and valid[p[1], p[0]] for p in (a, b)):
                continue
            ra, rb = _grow(depth, valid, a, cfg), _grow(depth, valid, b, cfg)
            if ra.contains(*b) or rb.contains(*a):
                votes.append(None)  # one region reaches the other side: a smooth ramp, not a step
                continue
            if min(_width_px(ra.mask), _width_px(rb.mask)) <= cfg.slit_max_width_px:
                votes.append(None)  # a slit between parallel edges
                continue
            votes.append(abs(ra.median(depth) - rb.median(depth)))
        good = [v for v in votes if v is not None and v > cfg.step_m]
        if votes and len(good) * 2 > len(votes):
            out.ravel()[pix] = True
            steps.append(float(np.median(good)))
            labels.ravel()[pix] = len(steps)
    return DepthEdges(out, seeds, steps, labels)


def sobel_edges(depth_m: np.ndarray, cfg: GeometricConfig | None = None) -> np.ndarray:
    """Baseline: |grad z| (Sobel, per pixel) above `sobel_threshold_m_per_px`."""
    cfg = cfg or GeometricConfig()
    depth, valid = _filled(np.asarray(depth_m, np.float32), cfg.smooth_px)
    gx = cv2.Sobel(depth, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(depth, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    return (np.hypot(gx, gy) > cfg.sobel_threshold_m_per_px) & (
        cv2.erode(valid.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    )


def edge_precision(detected: np.ndarray, truth: np.ndarray, tolerance_px: int = 3) -> tuple[float, float]:
    """(precision, recall) of edge pixels against true edge pixels, within a tolerance."""
    k = np.ones((2 * tolerance_px + 1,) * 2, np.uint8)
    near_truth = cv2.dilate(truth.astype(np.uint8), k) > 0
    near_det = cv2.dilate(detected.astype(np.uint8), k) > 0
    prec = float(near_truth[detected].mean()) if detected.any() else float("nan")
    rec = float(near_det[truth].mean()) if truth.any() else float("nan")
    return prec, rec


def true_steps(depth_gt_m: np.ndarray, step_m: float, window_px: int = 3) -> np.ndarray:
    """Pixels of a ground-truth depth image where the depth jumps by more than step_m within the window."""
    d = np.where(np.isfinite(depth_gt_m) & (depth_gt_m > 0), depth_gt_m, 0).astype(np.float32)
    k = np.ones((window_px, window_px), np.uint8)
    return (cv2.dilate(d, k) - cv2.erode(d, k)) > step_m
