"""Fine pixels inside the classifier's windows: cavities segmented in one image (spall_pixels), and
regions on the map cut to the cells where views saw them, needing both the vote and the pixels."""

from __future__ import annotations

import cv2
import numpy as np

from flightlog import CLASS_ID
from registration.config import RegionConfig, VoteConfig
from registration.evidence import spall_pixels
from registration.fusion import SurfaceMap
from registration.regions import group_regions
from registration.vote import CellVotes

CRACK, SPALLING = CLASS_ID["crack"], CLASS_ID["spalling"]


def _concrete(h: int, w: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(150.0 + rng.normal(0.0, 8.0, (h, w)), (0, 0), 1.0)


def test_spall_pixels_find_the_cavity_not_tie_holes_or_stains():
    h, w = 200, 260
    img = _concrete(h, w, 0)
    yy, xx = np.mgrid[0:h, 0:w]
    rng = np.random.default_rng(1)
    cavity = (xx - 80) ** 2 + ((yy - 100) / 0.8) ** 2 <= 16**2  # a 32 x 26 px spall
    img[cavity] = 75.0 + rng.normal(0.0, 15.0, int(cavity.sum()))  # rough, self-shadowed faces
    hole = (xx - 180) ** 2 + (yy - 60) ** 2 <= 3**2  # a form-tie hole, 6 px across
    img[hole] = 60.0
    stain = (np.abs(xx - 220) <= 3) & (yy > 20) & (yy < 190)  # a weathering streak
    img[stain] *= 0.72
    img = np.clip(img, 0, 255).astype(np.uint8)
    region = np.ones((h, w), bool)
    mask = spall_pixels(img, region, window_px=60.0, block_windows=1.5, k_sigma=3.0, min_size=0.16)
    assert (mask & cavity).sum() >= 0.85 * cavity.sum()
    near = cv2.dilate(cavity.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert (mask & ~near).sum() <= 0.05 * cavity.sum()  # neither the hole nor the streak
    assert not (mask & region)[hole].any() and not mask[stain].any()
    # outside the classifier's windows nothing is looked for
    left = np.zeros((h, w), bool)
    left[:, 150:] = True
    assert not spall_pixels(img, left, 60.0, 1.5, 3.0, 0.16)[cavity].any()


def _grid_surface(n: int, cell_m: float = 0.01) -> SurfaceMap:
    """A flat n x n vertex grid in the plane z = 0, two triangles per square."""
    iy, ix = np.mgrid[0:n, 0:n]
    v = np.stack([ix.ravel() * cell_m, iy.ravel() * cell_m, np.zeros(n * n)], axis=1)
    k = (iy[:-1, :-1] * n + ix[:-1, :-1]).ravel()
    tri = np.concatenate([np.stack([k, k + 1, k + n], 1), np.stack([k + 1, k + n + 1, k + n], 1)])
    normals = np.tile([0.0, 0.0, 1.0], (n * n, 1))
    return SurfaceMap(v, normals, np.full((n * n, 3), 0.5, np.float32), tri.astype(np.int32))


def _block(n: int, x0: int, y0: int, size: int) -> np.ndarray:
    iy, ix = np.mgrid[0:n, 0:n]
    return ((ix >= x0) & (ix < x0 + size) & (iy >= y0) & (iy < y0 + size)).ravel()


def test_regions_are_cut_to_fine_cells_and_need_votes_and_pixels():
    n = 80
    surface = _grid_surface(n)
    votes = CellVotes(len(surface))
    views = 6
    votes.views[:] = views
    votes.prob_sum[:, 0] = views  # plain concrete everywhere ...
    decided_spall = _block(n, 5, 5, 25)  # ... but the windows' union around a spall,
    cavity = _block(n, 13, 13, 9)  # whose cavity the views segmented (5 of 6 saw each cell)
    lone_cavity = _block(n, 50, 5, 8)  # a dark blob the vote did not decide
    windows_only = _block(n, 5, 50, 20)  # spalling windows in which no view saw a cavity
    decided_crack = _block(n, 45, 45, 25)
    crack_line = decided_crack & (np.mgrid[0:n, 0:n][1].ravel() == 55)
    for m, cls in ((decided_spall, SPALLING), (windows_only, SPALLING), (decided_crack, CRACK)):
        votes.prob_sum[m] = 0.0
        votes.prob_sum[m, cls] = views
    votes.spall_seen[decided_spall | lone_cavity] = views
    votes.spall_sum[cavity | lone_cavity] = 5.0
    votes.crack_views[crack_line] = 4
    regions = group_regions(surface, votes, VoteConfig(), RegionConfig())
    assert sorted(r.kind for r in regions) == ["crack", "spalling"]
    spall = next(r for r in regions if r.kind == "spalling")
    assert spall.fine and set(spall.cells) == set(np.flatnonzero(cavity))
    crack = next(r for r in regions if r.kind == "crack")
    assert crack.fine and set(crack.cells) == set(np.flatnonzero(crack_line))
    # without the requirements the lone blob and the windows alone are regions too
    loose = RegionConfig(fine_needs_votes=(), require_fine=())
    kinds = sorted(r.kind for r in group_regions(surface, votes, VoteConfig(), loose))
    assert kinds == ["crack", "spalling", "spalling", "spalling"]
