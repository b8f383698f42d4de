"""2D rasters of surface cells on a local plane: outlines, and the skeleton of crack cells.

The skeleton is the morphological thinning of Gonzalez & Woods (hit-or-miss with the eight
rotations of two structuring elements, OpenCV's MORPH_HITMISS), repeated until stable.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class PlaneFrame:
    """A plane n . p + d = 0 with an in-plane basis (e1, e2); n points out of the surface."""

    normal: np.ndarray
    offset: float
    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray

    @classmethod
    def from_plane(cls, normal: np.ndarray, offset: float, near: np.ndarray) -> PlaneFrame:
        """The plane normal . p + offset = 0 (normal of any length; both are scaled to a unit normal),
        its origin the point of it nearest `near`."""
        norm = float(np.linalg.norm(normal))
        n, offset = np.asarray(normal, float) / norm, float(offset) / norm
        origin = near - (n @ near + offset) * n
        a = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e1 = np.cross(a, n)
        e1 /= np.linalg.norm(e1)
        return cls(n, float(offset), origin, e1, np.cross(n, e1))

    def height(self, p: np.ndarray) -> np.ndarray:
        """Signed distance above the plane (m), negative below (inside a depression)."""
        return np.asarray(p) @ self.normal + self.offset

    def to_2d(self, p: np.ndarray) -> np.ndarray:
        q = np.asarray(p) - self.origin
        return np.stack([q @ self.e1, q @ self.e2], axis=1)

    def to_3d(self, uv: np.ndarray) -> np.ndarray:
        return self.origin + uv[:, :1] * self.e1 + uv[:, 1:2] * self.e2


@dataclass
class CellRaster:
    mask: np.ndarray  # uint8 0/1
    lo_uv: np.ndarray  # plane coordinates of pixel (0, 0)'s centre
    res_m: float

    def pixel_to_uv(self, xy: np.ndarray) -> np.ndarray:
        return self.lo_uv + np.asarray(xy, float) * self.res_m


def rasterize(uv: np.ndarray, res_m: float, cell_m: float, pad_px: int = 3) -> CellRaster:
    """Each cell is drawn as a disc of the cell's spacing, so neighbouring cells touch."""
    lo = uv.min(axis=0) - pad_px * res_m - cell_m
    hi = uv.max(axis=0) + pad_px * res_m + cell_m
    w, h = np.ceil((hi - lo) / res_m).astype(int) + 1
    mask = np.zeros((h, w), np.uint8)
    xy = np.rint((uv - lo) / res_m).astype(np.int32)
    r = max(1, round(0.6 * cell_m / res_m))
    for x, y in xy:
        cv2.circle(mask, (int(x), int(y)), r, 1, -1)
    return CellRaster(mask, lo, res_m)


def smooth_mask(mask: np.ndarray, sigma_px: float) -> np.ndarray:
    """The mask with its edges smoothed (Gaussian blur, then half-level threshold)."""
    b = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), sigma_px)
    return (b >= 0.5).astype(np.uint8)


def outline(raster: CellRaster) -> np.ndarray:
    """Plane coordinates (K, 2) of the largest blob's outer contour."""
    contours, _ = cv2.findContours(raster.mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return np.zeros((0, 2))
    c = cv2.approxPolyDP(max(contours, key=cv2.contourArea), 1.0, True).reshape(-1, 2)
    return raster.pixel_to_uv(c)


def _thinning_kernels() -> list[np.ndarray]:
    a = np.array([[-1, -1, -1], [0, 1, 0], [1, 1, 1]], np.int32)
    b = np.array([[0, -1, -1], [1, 1, -1], [0, 1, 0]], np.int32)
    out = []
    for k in (a, b):
        for r in range(4):
            out.append(np.rot90(k, r).copy())
    return out


_KERNELS = _thinning_kernels()
KULPA_ORTH, KULPA_DIAG = 0.948, 1.343  # Kulpa (1977), unbiased chain-code length


def thin(mask: np.ndarray, max_iterations: int = 500) -> np.ndarray:
    """One-pixel-wide skeleton (uint8 0/1) of a binary mask."""
    img = (np.asarray(mask) > 0).astype(np.uint8)
    for _ in range(max_iterations):
        before = img.copy()
        for k in _KERNELS:
            img = img - cv2.morphologyEx(
                img, cv2.MORPH_HITMISS, k, borderType=cv2.BORDER_CONSTANT, borderValue=0
            )
        if np.array_equal(img, before):
            break
    return img


def skeleton_length_px(skel: np.ndarray) -> float:
    """Length of a skeleton along its 8-connected links (pixels). A diagonal link is counted only
    where no orthogonal pair of links already joins its two pixels. Kulpa's weights (0.948 per
    orthogonal, 1.343 per diagonal link) remove most of the chain code's bias on slanted lines."""
    s = np.asarray(skel) > 0
    n_orth = np.count_nonzero(s[:, :-1] & s[:, 1:]) + np.count_nonzero(s[:-1] & s[1:])
    dr = s[:-1, :-1] & s[1:, 1:] & ~(s[:-1, 1:] | s[1:, :-1])
    dl = s[:-1, 1:] & s[1:, :-1] & ~(s[:-1, :-1] | s[1:, 1:])
    return float(KULPA_ORTH * n_orth + KULPA_DIAG * (np.count_nonzero(dr) + np.count_nonzero(dl)))


def endpoints(skel: np.ndarray) -> np.ndarray:
    """Skeleton pixels with exactly one 8-neighbour."""
    s = (np.asarray(skel) > 0).astype(np.uint8)
    n = cv2.filter2D(s, cv2.CV_16S, np.ones((3, 3), np.float32), borderType=cv2.BORDER_CONSTANT) - s
    return (s > 0) & (n == 1)


def pruned_length_px(skel: np.ndarray, spur_px: int) -> float:
    """Skeleton length with spurs up to `spur_px` removed: end pixels are peeled `spur_px` times, and
    each surviving end gets the peeled length back (the true ends were peeled too)."""
    s = (np.asarray(skel) > 0).astype(np.uint8)
    total = skeleton_length_px(s)
    for _ in range(spur_px):
        e = endpoints(s)
        if not e.any():
            break
        nxt = s.copy()
        nxt[e] = 0
        if not nxt.any():
            return total  # a short line: keep it whole
        s = nxt
    return skeleton_length_px(s) + float(np.count_nonzero(endpoints(s))) * spur_px
