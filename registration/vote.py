"""The multi-view vote on the surface map (CSSC paper): each view casts its pixels onto the mesh;
a cell takes, per view, the mean class probabilities of the pixels that hit it, and the per-view
means are averaged across views. Crack pixels are cast at full resolution and counted per view.

The average is weighted by how well each view places its pixels on the surface: a view's lateral
placement error on the surface grows as 1 / cos(incidence) (a pose or depth error moves an oblique
ray's hit along the surface), so a view weighs cos(incidence)^`VoteConfig.incidence_weight_exp`
(2: inverse variance). Counts of views (coverage, `min_views`) are not weighted.

The cavity vote (the segmented cavities and their openings, whose outlines give a spall's area) can
also be weighted by resolution: a view weighs range^-`VoteConfig.cavity_range_exp` on a cell (2: in
proportion to the pixels it puts there), since a cavity seen from twice the standoff is segmented
smaller and the many far views of a spall outvote its few near ones at the outline. Off by default:
with the true poses it helps, but where the trajectory smears a spall's views it leaves fewer views
to average the smear out (README).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightlog import DEFECT_CLASSES, CameraCalibration
from registration.config import VoteConfig
from registration.evidence import ImageEvidence
from registration.fusion import SurfaceMap


@dataclass
class ViewRecord:
    """What one view saw: its cells and how many of its rays hit each (for best views and crops)."""

    index: int
    t_ns: int
    T_world_cam: np.ndarray
    cells: np.ndarray  # (K,) vertex ids hit
    hits: np.ndarray  # (K,) rays per vertex
    range_m: np.ndarray  # (K,) mean distance along the ray
    boxes: np.ndarray  # (B, 4) defect windows of this view
    box_class: np.ndarray  # (B,)
    gsd_m_per_px: float | None = None  # the surface's metres per pixel (median range / focal)


@dataclass
class CellVotes:
    """Running sums of the vote per surface cell; sums are weighted by each view's weight on the
    cell (module docstring), counts are not."""

    n_cells: int
    prob_sum: np.ndarray = field(init=False)
    weight: np.ndarray = field(init=False)
    views: np.ndarray = field(init=False)
    crack_sum: np.ndarray = field(init=False)
    crack_extra_weight: np.ndarray = field(init=False)
    spall_sum: np.ndarray = field(init=False)
    spall_weight: np.ndarray = field(init=False)
    spall_seen: np.ndarray = field(init=False)
    spall_opening_sum: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.prob_sum = np.zeros((self.n_cells, len(DEFECT_CLASSES)))
        self.weight = np.zeros(self.n_cells)  # summed weights of the views that classified the cell
        self.views = np.zeros(self.n_cells, np.int32)  # views that classified the cell
        self.crack_sum = np.zeros(self.n_cells)  # summed weights of the views with crack pixels on it
        # ... of views that had crack pixels on it but did not classify it (between the grid's rays)
        self.crack_extra_weight = np.zeros(self.n_cells)
        self.spall_sum = np.zeros(self.n_cells)  # per view: weight x share of the rays on a cavity
        self.spall_weight = np.zeros(self.n_cells)
        self.spall_seen = np.zeros(self.n_cells, np.int32)  # views that looked for a cavity on the cell
        # as spall_sum, for the cavities' whole openings (ImageEvidence.spall_opening_mask)
        self.spall_opening_sum = np.zeros(self.n_cells)

    def mean(self) -> np.ndarray:
        """(N, C) weighted mean probabilities (NaN for cells no view classified)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.prob_sum / np.where(self.views > 0, self.weight, np.nan)[:, None]

    def crack_fraction(self) -> np.ndarray:
        """(N,) weighted share of the views that looked at a cell (classified it, or cast crack pixels
        on it between the classifying rays) that had crack pixels on it."""
        looked = self.weight + self.crack_extra_weight
        return np.where(looked > 0, self.crack_sum / np.maximum(looked, 1e-12), 0.0)

    def spall_fraction(self) -> np.ndarray:
        """(N,) weighted mean over the views that looked for a cavity on a cell of the share of its
        rays on one (0.5: the cavity's outline, like a pixel's majority)."""
        return self._per_spall_weight(self.spall_sum)

    def spall_opening_fraction(self) -> np.ndarray:
        """(N,) as `spall_fraction`, for the cavities' whole openings."""
        return self._per_spall_weight(self.spall_opening_sum)

    def _per_spall_weight(self, sums: np.ndarray) -> np.ndarray:
        return np.where(self.spall_weight > 0, sums / np.maximum(self.spall_weight, 1e-12), 0.0)

    def decide(self, cfg: VoteConfig) -> np.ndarray:
        """Class id per cell: the most probable defect class at or above its threshold, else 0; -1 where
        fewer than `min_views` views classified the cell."""
        p = self.mean()
        out = np.zeros(self.n_cells, np.int64)
        best = np.zeros(self.n_cells)
        for c, name in enumerate(DEFECT_CLASSES):
            if c == 0:
                continue
            pc = np.nan_to_num(p[:, c], nan=0.0)
            take = (pc >= cfg.thresholds.get(name, 0.5)) & (pc > best)
            out[take] = c
            best[take] = pc[take]
        out[self.views < cfg.min_views] = -1
        return out


class PixelRays:
    """Unit ray directions (camera frame) of the original image's pixels on a grid."""

    def __init__(self, cam: CameraCalibration, step: int):
        self.step = step
        u, v = np.meshgrid(np.arange(0, cam.width, step), np.arange(0, cam.height, step))
        self.u, self.v = u.ravel(), v.ravel()
        self.dirs = self.of(cam, np.stack([self.u, self.v], axis=1).astype(np.float64))

    @staticmethod
    def of(cam: CameraCalibration, px: np.ndarray) -> np.ndarray:
        xy = cam.undistort_normalized(px)
        d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return d / np.linalg.norm(d, axis=1, keepdims=True)


def cast_pixels(surface: SurfaceMap, T_world_cam: np.ndarray, dirs_cam: np.ndarray, cfg: VoteConfig):
    """(vertex id or -1, range m, weight) of rays through pixels (`vote_hits` of their cast)."""
    return vote_hits(surface.cast_from(T_world_cam, dirs_cam), cfg)


def vote_hits(hit: dict[str, np.ndarray], cfg: VoteConfig):
    """(vertex id or -1, range m, weight) of cast rays (`SurfaceMap.cast`): grazing or far hits
    count as misses; the weight is cos(incidence)^`cfg.incidence_weight_exp` (module docstring)."""
    ok = (
        (hit["vertex"] >= 0)
        & (hit["cos_incidence"] >= np.cos(cfg.max_incidence_rad))
        & (hit["t_hit"] <= cfg.max_range_m)
    )
    vid = np.where(ok, hit["vertex"], -1)
    weight = np.clip(hit["cos_incidence"], 0.0, 1.0) ** cfg.incidence_weight_exp
    return vid, np.where(ok, hit["t_hit"], np.inf), np.where(ok, weight, 0.0)


def _per_cell(vid: np.ndarray, *values: np.ndarray, n_cells: int):
    """(cells hit, rays per cell, and per value array the mean over each cell's rays) of rays
    with vertex ids `vid` (all >= 0)."""
    cnt = np.bincount(vid, minlength=n_cells)
    cells = np.nonzero(cnt)[0]
    means = [np.bincount(vid, weights=x, minlength=n_cells)[cells] / cnt[cells] for x in values]
    return cells, cnt[cells], *means


def cavity_per_cell(
    vid: np.ndarray,
    w_ray: np.ndarray,
    range_m: np.ndarray,
    core: np.ndarray,
    opening: np.ndarray | None,
    cfg: VoteConfig,
    n_cells: int,
):
    """One view's cavity vote per cell: (cells, weight, share of the rays on a cavity, share on
    its opening or None) of rays with vertex ids `vid` (all >= 0), each ray weighing `w_ray` times
    range^-`cfg.cavity_range_exp` (module docstring); `core`, `opening`: each ray's value of the
    view's cavity and opening masks (None: no openings looked for)."""
    w = w_ray * range_m**-cfg.cavity_range_exp
    masks = (core,) if opening is None else (core, opening)
    cells, _, w_cell, on, *on_opening = _per_cell(vid, w, *masks, n_cells=n_cells)
    return cells, w_cell, on, (on_opening[0] if on_opening else None)


class MultiViewVoter:
    """Adds views one by one; `votes` holds the result."""

    def __init__(self, surface: SurfaceMap, cam: CameraCalibration, cfg: VoteConfig):
        self.surface, self.cam, self.cfg = surface, cam, cfg
        self.rays = PixelRays(cam, cfg.pixel_step)
        # a sparse 9 x 9 grid of rays over the image for a view's GSD
        u, v = np.meshgrid(np.linspace(0, cam.width - 1, 9), np.linspace(0, cam.height - 1, 9))
        self._gsd_dirs = PixelRays.of(cam, np.stack([u.ravel(), v.ravel()], axis=1))
        self.votes = CellVotes(len(surface))
        self.records: list[ViewRecord] = []

    def view_gsd_m(self, T_world_cam: np.ndarray) -> float | None:
        """The surface's metres per pixel seen from a pose: the median range of a sparse grid of
        rays over the focal length (None when no ray hits the map)."""
        _, rng, _ = cast_pixels(self.surface, T_world_cam, self._gsd_dirs, self.cfg)
        rng = rng[np.isfinite(rng)]
        return float(np.median(rng)) / float(self.cam.intrinsics[0]) if len(rng) else None

    def add_view(
        self,
        index: int,
        t_ns: int,
        T_world_cam: np.ndarray,
        ev: ImageEvidence,
        gsd_m_per_px: float | None = None,
    ) -> None:
        n_cells = len(self.surface)
        vid, rng, w_ray = cast_pixels(self.surface, T_world_cam, self.rays.dirs, self.cfg)
        p = ev.probs[self.rays.v, self.rays.u]
        classified = (vid >= 0) & np.all(np.isfinite(p), axis=1)
        hit = vid >= 0
        cells, hits, range_m = _per_cell(vid[hit], rng[hit], n_cells=n_cells)
        self.records.append(
            ViewRecord(
                index,
                t_ns,
                T_world_cam,
                cells.astype(np.int32),
                hits.astype(np.int32),
                range_m.astype(np.float32),
                ev.boxes,
                ev.box_class,
                gsd_m_per_px,
            )
        )
        votes = self.votes
        w_view = np.zeros(n_cells)  # this view's weight on the cells it classified (0: not classified)
        if classified.any():
            seen, _, w, *pc = _per_cell(vid[classified], w_ray[classified], *p[classified].T, n_cells=n_cells)
            votes.prob_sum[seen] += w[:, None] * np.stack(pc, axis=1)
            votes.weight[seen] += w
            votes.views[seen] += 1
            w_view[seen] = w
        if ev.spall_mask is not None:  # on the ray grid, whose rays were cast above
            use = hit if ev.spall_searched is None else hit & ev.spall_searched[self.rays.v, self.rays.u]
            if use.any():
                on_grid = lambda m: None if m is None else m[self.rays.v, self.rays.u][use]  # noqa: E731
                looked, w, on, opening = cavity_per_cell(
                    vid[use],
                    w_ray[use],
                    rng[use],
                    on_grid(ev.spall_mask),
                    on_grid(ev.spall_opening_mask),
                    self.cfg,
                    n_cells,
                )
                votes.spall_sum[looked] += w * on
                votes.spall_weight[looked] += w
                votes.spall_seen[looked] += 1
                if opening is not None:
                    votes.spall_opening_sum[looked] += w * opening
        if ev.crack_mask.any():
            yy, xx = np.nonzero(ev.crack_mask)
            d = PixelRays.of(self.cam, np.stack([xx, yy], axis=1).astype(np.float64))
            cv, _, cw = cast_pixels(self.surface, T_world_cam, d, self.cfg)
            if (cv >= 0).any():
                on, _, w = _per_cell(cv[cv >= 0], cw[cv >= 0], n_cells=n_cells)
                # a cell between the classifying grid's rays counts as looked at too, with the crack
                # rays' weight (so the fraction stays <= 1)
                extra = w_view[on] == 0
                votes.crack_sum[on] += np.where(extra, w, w_view[on])
                votes.crack_extra_weight[on[extra]] += w[extra]
