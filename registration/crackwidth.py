"""Sub-pixel crack width from the image intensity across the crack.

A crack narrower than a pixel still darkens the pixels it crosses by the share of them it covers
(area coverage). Across the crack, the darkening profile D(s) = 1 - I(s) / I_background integrates
to the crack's width times the darkening of its interior against the concrete around it (the
interior contrast C): width = integral D ds / C, in pixels along the profile, times the metres per
pixel of that direction on the surface (range, obliquity and lens distortion through a ray-plane
intersection). This has no one-pixel floor, unlike twice the distance transform of a binary mask,
which `binary_widths_px` keeps as the fallback.

C is the interior's darkening: a configured prior for open cracks (shadowed gaps are dark), raised
to what the crack shows where it is wide enough for its core to fill a pixel. Darkening that is not
the opening (dirty or chipped margins along the crack) adds to the integral and reads as width.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from flightlog import CameraCalibration
from registration.config import CrackWidthConfig
from registration.raster import PlaneFrame, thin

MIN_COS_INCIDENCE = float(np.cos(np.radians(80.0)))


@dataclass
class ViewWidths:
    """Crack widths along the skeleton of one view (m), and how they were found."""

    widths_m: np.ndarray  # (K,) one per skeleton sample
    method: str  # "profile" or "binary"
    contrast: float | None = None  # interior contrast used (profile method)

    @property
    def mean_m(self) -> float:
        lo, hi = np.percentile(self.widths_m, [10, 90])
        mid = self.widths_m[(self.widths_m >= lo) & (self.widths_m <= hi)]
        return float(np.mean(mid if len(mid) else self.widths_m))

    @property
    def max_m(self) -> float:
        return float(np.percentile(self.widths_m, 95))


def skeleton_normals(skel: np.ndarray, radius_px: int) -> tuple[np.ndarray, np.ndarray]:
    """(points (K, 2) x, y of skeleton pixels, unit normals (K, 2)) from the principal direction of the
    skeleton pixels within `radius_px` of each."""
    ys, xs = np.nonzero(skel)
    pts = np.stack([xs, ys], axis=1).astype(np.float64)
    if len(pts) < 3:
        return pts, np.zeros_like(pts)
    from scipy.spatial import cKDTree

    tree = cKDTree(pts)
    normals = np.zeros_like(pts)
    for i, nb in enumerate(tree.query_ball_point(pts, radius_px)):
        q = pts[nb] - pts[nb].mean(axis=0)
        if len(nb) < 3:
            continue
        _, _, vt = np.linalg.svd(q, full_matrices=False)
        normals[i] = (-vt[0, 1], vt[0, 0])  # perpendicular to the tangent
    return pts, normals


def binary_widths_px(crack: np.ndarray) -> np.ndarray:
    """Twice the distance transform along the mask's skeleton, minus one pixel (pixel centres), at least
    one pixel: the binary estimate, floored at a pixel."""
    dt = cv2.distanceTransform(crack.astype(np.uint8), cv2.DIST_L2, 3)
    sk = thin(crack) > 0
    return np.maximum(2.0 * dt[sk] - 1.0, 1.0)


def profile_areas_px(
    image: np.ndarray, pts: np.ndarray, normals: np.ndarray, half_core_px: np.ndarray, cfg: CrackWidthConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(integrated darkening (px), peak darkening, background level) of the profile across the crack
    at each point. The background is the median of the profile beyond the core on both sides."""
    img = np.asarray(image, np.float32)
    if cfg.image_gamma != 1.0:
        img = (img / 255.0) ** cfg.image_gamma * 255.0
    step = cfg.profile_step_px
    s = np.arange(-cfg.profile_half_px, cfg.profile_half_px + 1e-9, step, dtype=np.float64)
    px = pts[:, None, :] + s[None, :, None] * normals[:, None, :]
    I = cv2.remap(
        img,
        px[..., 0].astype(np.float32),
        px[..., 1].astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=np.nan,
    )
    core = np.abs(s)[None, :] <= half_core_px[:, None]
    outer = ~core
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN profiles (off the image) are dropped below
        bg = np.nanmedian(np.where(outer, I, np.nan), axis=1)
        D = 1.0 - I / bg[:, None]
        area = np.nansum(np.where(core, D, 0.0), axis=1) * step
        peak = np.nanmax(np.where(core, D, np.nan), axis=1)
    ok = np.isfinite(I).all(axis=1) & (bg > cfg.min_background_dn)
    area[~ok], peak[~ok] = np.nan, np.nan
    return area, peak, bg


def metres_per_px_along(
    cam: CameraCalibration, T_world_cam: np.ndarray, plane: PlaneFrame, pts: np.ndarray, normals: np.ndarray
) -> np.ndarray:
    """Length on the plane (m) of one pixel step along each normal: two ray-plane intersections. NaN
    where a ray meets the plane behind the camera or within `MIN_COS_INCIDENCE` of grazing (a small
    region's plane can be badly tilted; there a pixel would stretch to metres)."""

    def on_plane(px: np.ndarray) -> np.ndarray:
        xy = cam.undistort_normalized(px)
        d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ T_world_cam[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = T_world_cam[:3, 3]
        dn = d @ plane.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -(o @ plane.normal + plane.offset) / dn
        t[(np.abs(dn) < MIN_COS_INCIDENCE) | ~(t > 0)] = np.nan
        return o + t[:, None] * d

    a, b = on_plane(pts - 0.5 * normals), on_plane(pts + 0.5 * normals)
    return np.linalg.norm(b - a, axis=1)


def view_widths(
    image: np.ndarray,
    crack: np.ndarray,
    cam: CameraCalibration,
    T_world_cam: np.ndarray,
    plane: PlaneFrame,
    cfg: CrackWidthConfig,
) -> ViewWidths | None:
    """Widths of the crack pixels `crack` (bool mask of one crack in one view)."""
    if crack.sum() < 3:
        return None
    skel = thin(crack) > 0
    pts, normals = skeleton_normals(skel, cfg.normal_radius_px)
    good = np.linalg.norm(normals, axis=1) > 0.5
    if cfg.sample_every_px > 1:
        good &= (np.arange(len(pts)) % cfg.sample_every_px) == 0
    pts, normals = pts[good], normals[good]
    if len(pts) < cfg.min_samples:
        return None
    m_per_px = metres_per_px_along(cam, T_world_cam, plane, pts, normals)
    if cfg.method == "binary":
        return _binary(crack, cam, T_world_cam, plane, pts, normals)
    dt = cv2.distanceTransform(crack.astype(np.uint8), cv2.DIST_L2, 3)
    half_core = np.maximum(
        dt[pts[:, 1].astype(int), pts[:, 0].astype(int)] + cfg.core_margin_px, cfg.min_core_px
    )
    area, peak, _ = profile_areas_px(image, pts, normals, half_core, cfg)
    ok = np.isfinite(area) & np.isfinite(m_per_px)
    if ok.sum() < cfg.min_samples:
        return _binary(crack, cam, T_world_cam, plane, pts, normals)
    contrast = max(cfg.interior_contrast, float(np.percentile(peak[ok], cfg.contrast_percentile)))
    w = np.clip(area[ok], 0.0, None) / contrast * m_per_px[ok]
    return ViewWidths(w, "profile", contrast)


def _binary(crack, cam, T_world_cam, plane, pts, normals) -> ViewWidths | None:
    w_px = binary_widths_px(crack)
    if not len(w_px):
        return None
    m_per_px = metres_per_px_along(cam, T_world_cam, plane, pts, normals)
    if not np.isfinite(m_per_px).any():
        return None
    return ViewWidths(w_px * float(np.nanmedian(m_per_px)), "binary")
