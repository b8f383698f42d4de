"""Each spall region's views aligned to the map before its cavities are voted again.

The map and the vote were made with the trajectory's poses. Where the trajectory is locally off,
the views of one spall from different passes (or from the same pass, as the error drifts) cast
its cavity a centimetre or more apart on the map, and only the overlap of their cavities gets the
vote (a smeared, smaller or larger outline). A shift along a flat face is invisible to the
geometry (ICP cannot see it), but not to the image: the spall's texture.

For each view of a region: the map's grey levels (TSDF colour, the mean of the views) are ray cast
into a patch of the view around the region, and the view's patch is aligned to them by a
translation (OpenCV's ECC, Evangelidis & Psarakis 2008). The template is the views' consensus, so
each view moves to where the others put the spall; the map frame does not move. A view whose
alignment is poor (correlation below `min_cc`) or moves more than `max_shift_m` is left out. With
at least `min_views` views aligned, the region's cavities and openings are voted again from those
views alone, each view's masks read at its aligned pixels, and the region is cut again from that
vote as `regions.group_regions` cuts it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from flightlog import CameraCalibration
from registration.config import ViewAlignConfig, VoteConfig
from registration.evidence import ImageEvidence
from registration.fusion import SurfaceMap
from registration.regions import Region, cluster_cells, with_opening_cells
from registration.vote import PixelRays, ViewRecord, cavity_per_cell, vote_hits

log = logging.getLogger(__name__)


@dataclass
class PatchShift:
    """Where a view's patch content lies against the map: the image shows what the map renders at
    pixel x at x + (du, dv)."""

    index: int
    du_px: float
    dv_px: float
    cc: float  # ECC's correlation coefficient after alignment


@dataclass
class _Patch:
    """A square patch of a view around a region: its corner and size (px), the region's range (m),
    and its pixels' columns, rows and ray directions (camera frame), row by row."""

    u0: int
    v0: int
    n: int
    range_m: float
    u: np.ndarray
    v: np.ndarray
    dirs: np.ndarray


def align_patch(
    view: np.ndarray, template: np.ndarray, cfg: ViewAlignConfig
) -> tuple[float, float, float] | None:
    """(du, dv, cc) translating `template` onto `view` (float32 patches of one size), or None where
    ECC does not converge."""
    warp = np.eye(2, 3, dtype=np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, cfg.iterations, 1e-5)
    try:
        cc, warp = cv2.findTransformECC(template, view, warp, cv2.MOTION_TRANSLATION, criteria, None, 3)
    except cv2.error:  # no convergence (flat patch, or it slid off)
        return None
    return float(warp[0, 2]), float(warp[1, 2]), float(cc)


class RegionAligner:
    """Aligns a spall region's views to the map and votes its cavities again (module docstring).
    `evidence(index) -> (image, ImageEvidence) | None` gives a view's image and its masks."""

    def __init__(
        self,
        surface: SurfaceMap,
        cam: CameraCalibration,
        records: list[ViewRecord],
        evidence: Callable[[int], tuple[np.ndarray, ImageEvidence] | None],
        vote_cfg: VoteConfig,
        cfg: ViewAlignConfig,
        merge_gap_m: float,
    ):
        self.surface, self.cam, self.records, self.evidence = surface, cam, records, evidence
        self.vote_cfg, self.cfg, self.merge_gap_m = vote_cfg, cfg, merge_gap_m
        self.f_px = float(cam.intrinsics[0])

    def _patch(self, rec: ViewRecord, centre_world: np.ndarray, radius_m: float) -> _Patch | None:
        """The square patch around the region in a view, or None where it is not whole in it."""
        T_cam_world = np.linalg.inv(rec.T_world_cam)
        p = T_cam_world[:3, :3] @ centre_world + T_cam_world[:3, 3]
        if p[2] <= 0.05:
            return None
        u, v = self.cam.project(p[None])[0]
        half = int(np.ceil(radius_m * self.f_px / p[2])) + self.cfg.margin_px
        u0, v0 = round(float(u)) - half, round(float(v)) - half
        if u0 < 0 or v0 < 0 or u0 + 2 * half > self.cam.width or v0 + 2 * half > self.cam.height:
            return None  # the patch must lie whole in the image
        n = 2 * half
        uu, vv = np.meshgrid(np.arange(u0, u0 + n), np.arange(v0, v0 + n))
        uu, vv = uu.ravel(), vv.ravel()
        dirs = PixelRays.of(self.cam, np.stack([uu, vv], axis=1).astype(np.float64))
        return _Patch(u0, v0, n, float(p[2]), uu, vv, dirs)

    def shift(self, rec: ViewRecord, image: np.ndarray, patch: _Patch, hit: dict) -> PatchShift | None:
        """Where the view's patch lies against the map's grey levels cast through it (`hit`: the
        patch rays' `SurfaceMap.cast_from` with grey), or None (too little map, poor or too far)."""
        n = patch.n
        tmpl = hit["grey"].reshape(n, n)
        seen = np.isfinite(tmpl)
        if seen.mean() < self.cfg.min_map_share:
            return None
        tmpl = np.where(seen, tmpl, np.nanmean(tmpl)).astype(np.float32)
        got = align_patch(self._blurred_patch(image, patch), tmpl, self.cfg)
        if got is None:
            return None
        du, dv, cc = got
        if cc < self.cfg.min_cc or np.hypot(du, dv) * patch.range_m / self.f_px > self.cfg.max_shift_m:
            return None
        return PatchShift(rec.index, du, dv, cc)

    def _blurred_patch(self, image: np.ndarray, patch: _Patch) -> np.ndarray:
        """The patch of the image (0-1) blurred as the whole image would be: blurred with the
        kernel's reach of the image around it (clipped at the image's edges)."""
        reach = int(np.ceil(4.0 * self.cfg.blur_px)) + 1
        y0, x0 = max(patch.v0 - reach, 0), max(patch.u0 - reach, 0)
        y1 = min(patch.v0 + patch.n + reach, image.shape[0])
        x1 = min(patch.u0 + patch.n + reach, image.shape[1])
        crop = image[y0:y1, x0:x1].astype(np.float32) / 255.0
        blurred = cv2.GaussianBlur(crop, (0, 0), self.cfg.blur_px)
        r, c = patch.v0 - y0, patch.u0 - x0
        return np.ascontiguousarray(blurred[r : r + patch.n, c : c + patch.n])

    def refine(self, region: Region) -> tuple[Region, list[PatchShift]]:
        """The region cut again from the vote of its aligned views, and their shifts; the region
        unchanged (and no shifts) where fewer than `cfg.min_views` views align."""
        s = self.surface
        v = s.vertices_world
        cells = region.cells
        centre = v[cells].mean(axis=0)
        radius = float(np.linalg.norm(v[cells] - centre, axis=1).max()) + self.cfg.search_m
        near = np.nonzero(np.linalg.norm(v - centre, axis=1) <= radius)[0]
        in_region = np.isin(np.arange(len(v)), cells)
        views = [r for r in self.records if np.isin(r.cells, cells).any()]
        core_sum, open_sum, weight = np.zeros(len(v)), np.zeros(len(v)), np.zeros(len(v))
        seen = np.zeros(len(v), np.int32)
        shifts = []
        for rec in views:
            patch = self._patch(rec, centre, radius)
            if patch is None:
                continue
            got = self.evidence(rec.index)
            if got is None:
                continue
            image, ev = got
            if ev.spall_mask is None:
                continue
            hit = self.surface.cast_from(rec.T_world_cam, patch.dirs, grey=True)
            sh = self.shift(rec, image, patch, hit)
            if sh is None:
                continue
            shifts.append(sh)
            self._vote(rec, ev, patch, sh, hit, near, core_sum, open_sum, weight, seen)
        if len(shifts) < self.cfg.min_views:
            return region, []
        with np.errstate(invalid="ignore", divide="ignore"):
            core = np.where(weight > 0, core_sum / weight, 0.0)
            opening = np.where(weight > 0, open_sum / weight, 0.0)
        enough = seen >= self.vote_cfg.min_views
        fine = enough & (core >= self.vote_cfg.spall_min_fraction)
        ids = np.nonzero(fine)[0]
        if len(ids) == 0:
            return region, []
        labels = cluster_cells(v[ids], self.merge_gap_m)
        # the blob that overlaps the region's cells most (the same cavity), by its vote
        score = np.bincount(labels, weights=core[ids] * (1.0 + in_region[ids]))
        part = ids[labels == int(np.argmax(score))]
        open_cells = enough & (opening >= self.vote_cfg.spall_min_fraction)
        if open_cells.any():
            part = with_opening_cells(s, part, open_cells, self.merge_gap_m)
        return Region(region.class_id, np.sort(part), region.fine), shifts

    def _vote(
        self, rec, ev, patch: _Patch, sh: PatchShift, hit: dict, near, core_sum, open_sum, weight, seen
    ) -> None:
        """Add one aligned view's cavity and opening masks to the region's vote as the voter adds
        a view's (`vote.cavity_per_cell`; one ray a pixel; `hit`: the patch rays' cast)."""
        u, v = patch.u, patch.v
        vid, rng, w = vote_hits(hit, self.vote_cfg)
        # the image shows what the map renders at pixel x at x + shift: read the masks there,
        # interpolated (a shift rounded to whole pixels would smear the views by up to half a pixel)
        us, vs = (u + sh.du_px).astype(np.float32), (v + sh.dv_px).astype(np.float32)
        ok = (vid >= 0) & np.isin(vid, near)
        if ev.spall_searched is not None:
            ok &= _sample(ev.spall_searched, us, vs) >= 0.5
        if not ok.any():
            return
        at_shift = lambda m: None if m is None else _sample(m, us, vs)[ok]  # noqa: E731
        cells, w_cell, on_core, on_opening = cavity_per_cell(
            vid[ok],
            w[ok],
            rng[ok],
            at_shift(ev.spall_mask),
            at_shift(ev.spall_opening_mask),
            self.vote_cfg,
            len(core_sum),
        )
        core_sum[cells] += w_cell * on_core
        if on_opening is not None:
            open_sum[cells] += w_cell * on_opening
        weight[cells] += w_cell
        seen[cells] += 1


def _sample(mask: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """A boolean mask read bilinearly at float pixel positions (0 outside the image)."""
    n, width = len(u), 1024  # remap's maps: rows of at most 1024 points
    rows = -(-n // width)
    pad = lambda x: np.pad(x.astype(np.float32), (0, rows * width - n)).reshape(rows, width)  # noqa: E731
    got = cv2.remap(mask.astype(np.float32), pad(u), pad(v), cv2.INTER_LINEAR, borderValue=0.0)
    return got.ravel()[:n].astype(np.float64)
