"""Fine pixels inside the classifier's windows: cavities and crack lines segmented in one image
(spall_pixels, crack_pixels); the vote on the map, where an oblique view counts cos(incidence)^2
against a head-on one; and regions cut to the cells where views saw the pixels, needing both the
vote and the pixels."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flightlog import CLASS_ID, DEFECT_CLASSES, CameraCalibration
from registration.config import RegionConfig, VoteConfig
from registration.evidence import (
    OPENING_REACH_SHARE,
    CrackSegmentation,
    ImageEvidence,
    cavity_openings,
    crack_pixels,
    spall_pixels,
)
from registration.fusion import SurfaceMap
from registration.regions import group_regions
from registration.vote import CellVotes, MultiViewVoter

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


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_spall_pixels_hysteresis_takes_the_cavitys_lit_wall(seed):
    """A cavity whose core is in shadow and whose wall ring is lit, only a little darker than the
    face: the core alone passes 3 sigma; with hysteresis the cavity grows over the wall it touches,
    and not over a patch nearly as dark that holds only a pore (a blob too small to be a cavity)."""
    h, w = 200, 260
    img = _concrete(h, w, 3 + seed)
    yy, xx = np.mgrid[0:h, 0:w]
    rng = np.random.default_rng(4 + seed)
    r2 = (xx - 80) ** 2 + (yy - 100) ** 2
    core, cavity = r2 <= 12**2, r2 <= 20**2  # the wall: a ring 8 px wide around the core
    img[cavity] = 145.0 + rng.normal(0.0, 2.0, int(cavity.sum()))  # 5 grey levels darker
    img[core] = 70.0 + rng.normal(0.0, 12.0, int(core.sum()))
    patch = (np.abs(xx - 200) <= 12) & (np.abs(yy - 100) <= 12)
    img[patch] = 147.0 + rng.normal(0.0, 2.0, int(patch.sum()))
    img[(xx - 200) ** 2 + (yy - 100) ** 2 <= 2**2] = 60.0  # a pore in it, 5 px across
    img = np.clip(img, 0, 255).astype(np.uint8)
    region = np.ones((h, w), bool)
    args = dict(window_px=60.0, block_windows=1.5, k_sigma=3.0, min_size=0.16)
    plain = spall_pixels(img, region, **args)
    grown = spall_pixels(img, region, **args, k_sigma_low=2.0)
    assert (plain & cavity).sum() < 0.75 * cavity.sum()  # the core and a little of the wall
    assert (grown & cavity).sum() >= 0.9 * cavity.sum()
    near = cv2.dilate(cavity.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert (grown & ~near).sum() <= 0.05 * cavity.sum() and not grown[patch].any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cavity_openings_take_the_sunlit_wall_and_rim_not_the_bright_mottling_beyond(seed):
    """A cavity whose wall on one side faces the sun and reads brighter than the face, inside a
    freshly broken rim a little lighter than the face: the black-hat finds only the dark core; the
    opening takes the bright crescent and the rim, and of a bright streak of the surface that
    runs off from it no more than GrabCut's crop: a radius and the reach beyond the core."""
    h, w = 200, 260
    img = _concrete(h, w, 7 + seed)
    yy, xx = np.mgrid[0:h, 0:w]
    rng = np.random.default_rng(8 + seed)
    r2 = (xx - 100) ** 2 + (yy - 100) ** 2
    opening = r2 <= 24**2
    rim = opening & (r2 > 20**2)  # 4 px of lighter concrete
    wall = (r2 <= 20**2) & ((xx - 98) ** 2 + (yy - 98) ** 2 > 17.5**2)  # a crescent on the lower right
    img[opening] = 75.0 + rng.normal(0.0, 12.0, int(opening.sum()))
    img[rim] = 175.0 + rng.normal(0.0, 6.0, int(rim.sum()))
    img[wall] = 215.0 + rng.normal(0.0, 6.0, int(wall.sum()))
    streak = (np.abs(yy - 100) <= 2) & (xx < 76) & (xx > 5)  # bright mottling touching it
    img[streak] = 200.0
    img = np.clip(img, 0, 255).astype(np.uint8)
    region = np.ones((h, w), bool)
    args = dict(window_px=60.0, block_windows=1.5, k_sigma=3.0, min_size=0.16)
    core = spall_pixels(img, region, **args)
    grown = cavity_openings(img, region, core)
    assert (core & (wall | rim)).sum() < 0.3 * (wall | rim).sum()
    assert (core & opening).sum() < 0.75 * opening.sum()
    assert (grown & (wall | rim)).sum() >= 0.9 * (wall | rim).sum()
    assert (grown & opening).sum() >= 0.95 * opening.sum()
    radius = np.sqrt(core.sum() / np.pi)
    crop = radius + OPENING_REACH_SHARE * radius + 4.0
    from_core = cv2.distanceTransform((~core).astype(np.uint8), cv2.DIST_L2, 5)
    assert (from_core[grown] <= crop).all() and streak[from_core > crop].any()
    # the face's noise is not taken (the smoothness term rounds the streak off by a few pixels)
    near = cv2.dilate(opening.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    near |= cv2.dilate(streak.astype(np.uint8), np.ones((21, 21), np.uint8)) > 0
    assert (grown & ~near).sum() <= 0.02 * opening.sum()
    # outside the classifier's windows nothing is grown
    inside = np.zeros((h, w), bool)
    inside[:, 100:] = True
    assert not (cavity_openings(img, inside, core & inside) & ~inside).any()


def test_crack_pixels_keep_the_sharp_line_not_a_broad_stain():
    h, w = 200, 200
    img = _concrete(h, w, 2)
    yy, xx = np.mgrid[0:h, 0:w]
    centre = 60 + 6 * np.sin(yy / 25.0)  # a wavy crack 2 px wide, 35 grey levels dark
    crack = (np.abs(xx - centre) <= 1.0) & (yy > 15) & (yy < 185)
    img[crack] -= 35.0
    band = np.exp(-0.5 * ((xx - 140) / 3.0) ** 2) * ((yy > 30) & (yy < 170))  # a stain ~9 px wide
    img *= 1.0 - 0.22 * band
    img = np.clip(img, 0, 255).astype(np.uint8)
    region = np.ones((h, w), bool)
    stain = band > 0.5
    seg = CrackSegmentation(block_px=15, k_sigma=3.0, valley_fraction=1 / 3, valley_share=0.5)
    assert seg.sizes() == (15, 5)
    without = crack_pixels(img, region, CrackSegmentation(15, 3.0, 1 / 3, 0.0))
    assert without[stain].mean() > 0.3  # the wide black-hat alone reads the stain as a crack ...
    mask = crack_pixels(img, region, seg)
    assert not mask[stain].any()  # ... the valley test does not
    near = cv2.dilate(crack.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert (mask & crack).sum() >= 0.8 * crack.sum()
    assert (mask & ~near).sum() <= 0.1 * crack.sum()


def test_crack_pixel_sizes_follow_a_fine_gsd():
    """At 0.5 mm/px a 4 mm crack is 8 px wide: the fixed 5 px valley would call it a stain."""
    h, w = 300, 300
    img = _concrete(h, w, 3)
    yy, xx = np.mgrid[0:h, 0:w]
    crack = (np.abs(xx - (90 + 10 * np.sin(yy / 40.0))) <= 4.0) & (yy > 20) & (yy < 280)
    img[crack] -= 45.0
    band = np.exp(-0.5 * ((xx - 220) / 9.0) ** 2) * ((yy > 40) & (yy < 260))  # a 2.5 cm stain
    img *= 1.0 - 0.22 * band
    img = np.clip(img, 0, 255).astype(np.uint8)
    region = np.ones((h, w), bool)
    seg = CrackSegmentation(15, 3.0, 1 / 3, 0.5, max_width_m=0.005)
    assert seg.sizes(0.0055) == (15, 5) and seg.sizes(0.0005) == (31, 11)
    fixed = crack_pixels(img, region, seg)  # no GSD: the 15 / 5 px elements
    assert fixed[crack].mean() < 0.3
    fine = crack_pixels(img, region, seg, gsd_m_per_px=0.0005)
    assert fine[crack].mean() > 0.8 and not fine[band > 0.5].any()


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


def _plain_concrete(n: int, views: int) -> tuple[SurfaceMap, CellVotes]:
    """An n x n grid surface that `views` views of weight 1 each voted plain concrete."""
    surface = _grid_surface(n)
    votes = CellVotes(len(surface))
    votes.views[:] = views
    votes.weight[:] = views
    votes.prob_sum[:, 0] = views
    return surface, votes


def test_regions_are_cut_to_fine_cells_and_need_votes_pixels_and_a_mean_vote():
    n = 80
    surface = _grid_surface(n)
    votes = CellVotes(len(surface))
    views = 6
    votes.views[:] = views  # views of weight 1 each
    votes.weight[:] = views
    votes.prob_sum[:, 0] = views  # plain concrete everywhere ...
    decided_spall = _block(n, 5, 5, 25)  # ... but the windows' union around a spall,
    cavity = _block(n, 13, 13, 9)  # whose cavity the views segmented (5 of 6 saw each cell)
    lone_cavity = _block(n, 50, 5, 8)  # a dark blob the vote did not decide
    windows_only = _block(n, 5, 50, 20)  # spalling windows in which no view saw a cavity
    decided_edge = _block(n, 62, 20, 8)  # spalling windows whose edge touches a dark blob
    edge_cavity = _block(n, 66, 24, 12)  # mostly where the views voted plain concrete
    decided_crack = _block(n, 45, 45, 25)
    crack_line = decided_crack & (np.mgrid[0:n, 0:n][1].ravel() == 55)
    for m, cls in (
        (decided_spall, SPALLING),
        (windows_only, SPALLING),
        (decided_edge, SPALLING),
        (decided_crack, CRACK),
    ):
        votes.prob_sum[m] = 0.0
        votes.prob_sum[m, cls] = views
    looked = decided_spall | lone_cavity | decided_edge | edge_cavity
    votes.spall_seen[looked] = views
    votes.spall_weight[looked] = views
    votes.spall_sum[cavity | lone_cavity | edge_cavity] = 5.0
    votes.crack_sum[crack_line] = 4
    regions = group_regions(surface, votes, VoteConfig(), RegionConfig())
    assert sorted(r.kind for r in regions) == ["crack", "spalling"]
    spall = next(r for r in regions if r.kind == "spalling")
    assert spall.fine and set(spall.cells) == set(np.flatnonzero(cavity))
    crack = next(r for r in regions if r.kind == "crack")
    assert crack.fine and set(crack.cells) == set(np.flatnonzero(crack_line))
    # without the requirements the lone blob, the windows alone and the blob at the windows' edge
    # are regions too
    loose = RegionConfig(fine_needs_votes=(), require_fine=(), cut_needs_mean_vote=())
    kinds = sorted(r.kind for r in group_regions(surface, votes, VoteConfig(), loose))
    assert kinds == ["crack"] + ["spalling"] * 4
    edge = RegionConfig(cut_needs_mean_vote=())
    cut = [set(r.cells) for r in group_regions(surface, votes, VoteConfig(), edge)]
    assert set(np.flatnonzero(edge_cavity)) in cut


def test_a_spall_region_takes_the_rest_of_its_opening_after_the_mean_vote():
    """The cavity's dark cells pass the mean-vote test, with the rest of its opening beyond the
    windows' edge (voted plain concrete) they would not: the opening's cells join the region after
    the test, as far out as 0.6 of the cavity's radius. Opening cells beyond that or apart from it
    do not."""
    n = 60
    surface, votes = _plain_concrete(n, views := 6)
    decided = _block(n, 5, 5, 20)  # the spalling windows (columns and rows 5-24), spalling at 0.55
    votes.prob_sum[decided, 0] = 0.45 * views
    votes.prob_sum[decided, SPALLING] = 0.55 * views
    dark = _block(n, 15, 15, 10)  # the cavity's dark part, inside the windows
    # the rest of its opening beyond them, where the views voted concrete: 3 cm, within 0.6 of
    # the dark part's radius (5.6 cm), and opening cells of the face that carry on from it,
    # farther out
    ix = np.mgrid[0:n, 0:n][1].ravel()
    wall = _block(n, 25, 15, 10) & (ix <= 27)
    beyond = _block(n, 25, 15, 10) & (ix > 27)
    apart = _block(n, 40, 15, 4)  # opening pixels of the face, away from the cavity
    votes.spall_seen[:] = views
    votes.spall_weight[:] = views
    votes.spall_sum[dark] = 5.0
    assert [set(r.cells) for r in group_regions(surface, votes, VoteConfig(), RegionConfig())] == [
        set(np.flatnonzero(dark))
    ]
    # the dark cells with the wall's fail the mean vote ...
    assert np.nan_to_num(votes.mean()[dark | wall, SPALLING]).mean() < 0.5
    # ... yet with the openings the region keeps them: they join after its tests
    votes.spall_opening_sum[dark | wall | beyond | apart] = 5.0
    regions = group_regions(surface, votes, VoteConfig(), RegionConfig())
    assert [set(r.cells) for r in regions] == [set(np.flatnonzero(dark | wall))]


def test_a_group_of_crack_windows_holding_two_cracks_makes_two_regions():
    """The windows' union joins two cracks 30 cm apart into one group: its crack pixels are split
    where they lie more than `crack_split_gap_m` apart, so each crack is a region, and one crack
    broken by 4 cm where it narrows stays one region."""
    n = 70
    surface, votes = _plain_concrete(n, views := 6)
    windows = _block(n, 5, 5, 60)  # one group of crack windows, 60 cm across
    votes.prob_sum[windows] = 0.0
    votes.prob_sum[windows, CRACK] = views
    iy, ix = (a.ravel() for a in np.mgrid[0:n, 0:n])
    broken = windows & (ix == 15) & ~((iy >= 30) & (iy < 34))  # a crack with a 4 cm gap
    straight = windows & (ix == 45)  # a second crack 30 cm away
    votes.crack_sum[broken | straight] = 4
    regions = group_regions(surface, votes, VoteConfig(), RegionConfig())
    assert len(regions) == 2
    assert {frozenset(r.cells) for r in regions} == {
        frozenset(np.flatnonzero(broken)),
        frozenset(np.flatnonzero(straight)),
    }
    assert all(r.kind == "crack" and r.fine for r in regions)
    joined = group_regions(surface, votes, VoteConfig(), RegionConfig(crack_split_gap_m=None))
    assert [set(r.cells) for r in joined] == [set(np.flatnonzero(broken | straight))]


W = H = 100  # the voting views' image size


def _looking_at(target: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """T_world_cam of a camera at `eye` whose optical axis (+z) points at `target`."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T


def _uniform_evidence(crack: bool) -> ImageEvidence:
    probs = np.zeros((H, W, len(DEFECT_CLASSES)), np.float32)
    probs[..., CRACK if crack else 0] = 1.0
    return ImageEvidence(probs, np.full((H, W), crack), np.zeros((0, 4), np.int64), np.zeros(0, np.int64))


def _voter_over_a_face(cfg: VoteConfig) -> tuple[SurfaceMap, MultiViewVoter, np.ndarray]:
    """A 1 m square face, a voter over it and the face's centre."""
    surface = _grid_surface(101)
    cam = CameraCalibration(np.eye(4), (W, H), (200.0, 200.0, W / 2, H / 2))
    return surface, MultiViewVoter(surface, cam, cfg), np.array([0.5, 0.5, 0.0])


@pytest.mark.parametrize(("exp", "expected"), [(2.0, 0.25 / 1.25), (0.0, 0.5)])
def test_an_oblique_view_weighs_cos_squared_of_its_incidence(exp: float, expected: float):
    surface, voter, centre = _voter_over_a_face(VoteConfig(pixel_step=1, incidence_weight_exp=exp))
    head_on = _looking_at(centre, centre + np.array([0.0, 0.0, 1.0]))
    voter.add_view(0, 0, head_on, _uniform_evidence(crack=False))
    oblique = np.radians(60.0)
    eye = centre + np.array([np.sin(oblique), 0.0, np.cos(oblique)])
    voter.add_view(1, 1, _looking_at(centre, eye), _uniform_evidence(crack=True))  # cos^2 = 1/4
    votes = voter.votes
    near = np.linalg.norm(surface.vertices_world - centre, axis=1) <= 0.03
    both = near & (votes.views == 2)
    assert both.sum() >= 20  # both views counted on the cells around the centre, weights or not
    assert np.median(votes.mean()[both, CRACK]) == pytest.approx(expected, abs=0.02)
    assert np.median(votes.crack_fraction()[both]) == pytest.approx(expected, abs=0.02)


@pytest.mark.parametrize(("exp", "expected"), [(2.0, 4.0 / 5.0), (0.0, 0.5)])
def test_the_cavity_vote_weighs_a_view_by_its_pixels_on_the_cell(exp: float, expected: float):
    surface, voter, centre = _voter_over_a_face(VoteConfig(pixel_step=1, cavity_range_exp=exp))
    for index, (range_m, on_cavity) in enumerate([(0.5, True), (1.0, False)]):  # the near one: 4x the pixels
        ev = _uniform_evidence(crack=False)
        ev.spall_mask = np.full((H, W), on_cavity)
        ev.spall_opening_mask = np.full((H, W), on_cavity)
        voter.add_view(index, index, _looking_at(centre, centre + np.array([0.0, 0.0, range_m])), ev)
    votes = voter.votes
    near = np.linalg.norm(surface.vertices_world - centre, axis=1) <= 0.03
    both = near & (votes.spall_seen == 2)
    assert both.sum() >= 20
    assert np.median(votes.spall_fraction()[both]) == pytest.approx(expected, abs=0.02)
    assert np.median(votes.spall_opening_fraction()[both]) == pytest.approx(expected, abs=0.02)
    assert np.median(votes.mean()[both, 0]) == pytest.approx(1.0)  # the classifier's vote: not by range
