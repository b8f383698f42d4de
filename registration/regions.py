"""Grouping decided surface cells into defect regions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from flightlog import CLASS_ID, DEFECT_CLASSES
from registration.config import RegionConfig, VoteConfig
from registration.evidence import OPENING_REACH_SHARE
from registration.fusion import SurfaceMap
from registration.vote import CellVotes

CRACK, SPALLING = CLASS_ID["crack"], CLASS_ID["spalling"]


@dataclass
class Region:
    class_id: int
    cells: np.ndarray  # vertex ids of the surface map
    fine: bool = False  # cut to the class's fine pixels (crack pixels, spall cavities)

    @property
    def kind(self) -> str:
        return DEFECT_CLASSES[self.class_id]


def cluster_cells(points: np.ndarray, radius_m: float) -> np.ndarray:
    """Component label per point; points closer than radius_m join."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    pairs = cKDTree(points).query_pairs(radius_m, output_type="ndarray")
    n = len(points)
    g = (
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        if len(pairs)
        else coo_matrix((n, n))
    )
    return connected_components(g, directed=False)[1]


def group_regions(
    surface: SurfaceMap, votes: CellVotes, vote_cfg: VoteConfig, cfg: RegionConfig
) -> list[Region]:
    """Per class, cells with the class's fine pixels (crack pixels, spall cavities) in enough views
    plus the classifier's decided cells, grouped; a group with fine pixels is cut to them (the
    windows' union is 2-3x a small defect), one without keeps the classifier's cells. A cut spall
    group keeps its one cavity (the blob most views saw); a cut crack group is split where its
    pixels lie more than `cfg.crack_split_gap_m` apart (one region per crack). For the
    classes in `cfg.fine_needs_votes` a group of fine pixels only, which the vote did not decide,
    is dropped; for those in `cfg.require_fine` a group without fine pixels is; for those in
    `cfg.cut_needs_mean_vote` a cut part whose cells are not voted the class on average is. A
    spall part that stands then takes the cells of the rest of its opening (`with_opening_cells`)."""
    decided = votes.decide(vote_cfg)
    probs = votes.mean()
    area = surface.vertex_area_m2
    seen = votes.views >= vote_cfg.min_views
    fine = {
        CRACK: seen & (votes.crack_fraction() >= vote_cfg.crack_min_fraction),
        SPALLING: (votes.spall_seen >= vote_cfg.min_views)
        & (votes.spall_fraction() >= vote_cfg.spall_min_fraction),
    }
    # cells on a cavity's whole opening (all False where openings were not looked for)
    opening = (votes.spall_seen >= vote_cfg.min_views) & (
        votes.spall_opening_fraction() >= vote_cfg.spall_min_fraction
    )
    out: list[Region] = []
    for cls in (SPALLING, CRACK):
        name = DEFECT_CLASSES[cls]
        ids = np.nonzero(fine[cls] | (decided == cls))[0]
        labels = cluster_cells(surface.vertices_world[ids], cfg.merge_gap(name))
        for k in range(labels.max() + 1 if len(labels) else 0):
            cells = ids[labels == k]
            if name in cfg.fine_needs_votes and not (decided[cells] == cls).any():
                continue  # fine pixels alone, where the vote across views did not decide the class
            cut = bool(fine[cls][cells].any())
            if not cut and name in cfg.require_fine:
                continue
            for part in _cut_parts(surface, votes, cells, fine[cls], cls, cfg) if cut else [cells]:
                if (
                    cut
                    and name in cfg.cut_needs_mean_vote
                    and not (np.nan_to_num(probs[part, cls]).mean() >= vote_cfg.thresholds.get(name, 0.5))
                ):
                    continue  # the pixels lie where the views mostly voted another class
                if cut and cls == SPALLING and opening.any():
                    part = with_opening_cells(surface, part, opening, cfg.merge_gap(name))
                small = area[part].sum() < cfg.min_area_m2.get(name, 0.0)
                if len(part) >= cfg.min_cells.get(name, 1) and not small:
                    out.append(Region(cls, part, cut))
    return out


def with_opening_cells(
    surface: SurfaceMap,
    part: np.ndarray,
    opening: np.ndarray,
    gap_m: float,
    reach_share: float = OPENING_REACH_SHARE,
) -> np.ndarray:
    """A spall's cavity cells with the cells of the rest of its opening (`opening`, bool per cell:
    on the cavities' whole openings in enough views) connected to them and no farther from them
    than `reach_share` of the cavity's radius (of a disc of its area), as in the images. The
    walls and rim join after the region's tests, which the cavity's dark core alone passes or
    fails: their cells lie at its edge, where the classifier's windows vote it less."""
    v = surface.vertices_world
    radius = np.sqrt(float(surface.vertex_area_m2[part].sum()) / np.pi)
    centre = v[part].mean(axis=0)
    reach = float(np.linalg.norm(v[part] - centre, axis=1).max()) + reach_share * radius
    cand = np.nonzero(opening & (np.linalg.norm(v - centre, axis=1) <= reach))[0]
    cand = cand[~np.isin(cand, part)]
    if len(cand) == 0:
        return part
    dist, _ = cKDTree(v[part]).query(v[cand])
    cand = cand[dist <= reach_share * radius]
    cells = np.concatenate([part, cand])
    labels = cluster_cells(v[cells], gap_m)
    return cells[np.isin(labels, np.unique(labels[: len(part)]))]


def _cut_parts(
    surface: SurfaceMap, votes: CellVotes, cells: np.ndarray, fine: np.ndarray, cls: int, cfg: RegionConfig
) -> list[np.ndarray]:
    """A group cut to its fine pixels (the fine pixels, not the coarse windows): a spall's one
    cavity, the blob most views saw; a group's cracks, its pixels split by `cfg.crack_split_gap_m`."""
    cells = cells[fine[cells]]
    if cls == SPALLING:
        parts = cluster_cells(surface.vertices_world[cells], cfg.merge_gap("spalling"))
        score = np.bincount(parts, weights=votes.spall_sum[cells])
        return [cells[parts == int(np.argmax(score))]]
    if cfg.crack_split_gap_m is None:
        return [cells]
    parts = cluster_cells(surface.vertices_world[cells], cfg.crack_split_gap_m)
    return [cells[parts == k] for k in range(parts.max() + 1)]
