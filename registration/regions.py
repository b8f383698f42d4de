"""Grouping decided surface cells into defect regions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from flightlog import CLASS_ID, DEFECT_CLASSES
from registration.config import RegionConfig, VoteConfig
from registration.fusion import SurfaceMap
from registration.vote import CellVotes

CRACK, SPALLING = CLASS_ID["crack"], CLASS_ID["spalling"]


@dataclass
class Region:
    class_id: int
    cells: np.ndarray  # vertex ids of the surface map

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
    """Spalls: cells decided as spalling. Cracks: cells with crack pixels in enough views, plus
    classifier crack areas in which no crack pixel was found."""
    decided = votes.decide(vote_cfg)
    area = surface.vertex_area_m2
    seen = votes.views >= vote_cfg.min_views
    crack_px = seen & (votes.crack_fraction() >= vote_cfg.crack_min_fraction)
    crack_coarse = decided == CRACK
    out: list[Region] = []
    for cls, mask in ((SPALLING, decided == SPALLING), (CRACK, crack_px | crack_coarse)):
        name = DEFECT_CLASSES[cls]
        ids = np.nonzero(mask)[0]
        labels = cluster_cells(surface.vertices_world[ids], cfg.merge_gap_m.get(name, 0.02))
        for k in range(labels.max() + 1 if len(labels) else 0):
            cells = ids[labels == k]
            if cls == CRACK and crack_px[cells].any():
                cells = cells[crack_px[cells]]  # the fine crack pixels, not the coarse windows
            if len(cells) < cfg.min_cells.get(name, 1) or area[cells].sum() < cfg.min_area_m2.get(name, 0.0):
                continue
            out.append(Region(cls, cells))
    return out
