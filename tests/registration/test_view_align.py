"""Spall regions' views aligned to the map's texture before their cavities are voted again."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from flightlog import CLASS_ID, DEFECT_CLASSES, CameraCalibration
from registration.config import ViewAlignConfig, VoteConfig
from registration.evidence import ImageEvidence
from registration.fusion import SurfaceMap
from registration.regions import Region, cluster_cells, with_opening_cells
from registration.view_align import RegionAligner
from registration.vote import MultiViewVoter, PixelRays

SPALLING = CLASS_ID["spalling"]
W = H = 120
CAVITY_M = np.array([0.30, 0.30])  # the dark disc's centre on the face (x, y), m
CAVITY_R_M = 0.04


def _textured_face(seed: int, n: int = 61, cell_m: float = 0.01) -> SurfaceMap:
    """A flat n x n grid in z = 0 with a blotchy concrete texture and a dark disc (the cavity)."""
    iy, ix = np.mgrid[0:n, 0:n]
    v = np.stack([ix.ravel() * cell_m, iy.ravel() * cell_m, np.zeros(n * n)], axis=1)
    k = (iy[:-1, :-1] * n + ix[:-1, :-1]).ravel()
    tri = np.concatenate([np.stack([k, k + 1, k + n], 1), np.stack([k + 1, k + n + 1, k + n], 1)])
    rng = np.random.default_rng(seed)
    grey = cv2.GaussianBlur(rng.normal(0.0, 1.0, (n, n)).astype(np.float32), (0, 0), 1.5)
    grey = 0.55 + 0.08 * grey / grey.std()
    grey[np.hypot(ix * cell_m - CAVITY_M[0], iy * cell_m - CAVITY_M[1]) <= CAVITY_R_M] = 0.2
    colors = np.repeat(grey.reshape(-1, 1), 3, axis=1).astype(np.float32)
    return SurfaceMap(v, np.tile([0.0, 0.0, 1.0], (n * n, 1)), colors, tri.astype(np.int32))


def _above(x: float, y: float, range_m: float = 1.0) -> np.ndarray:
    """T_world_cam of a camera at (x, y, range) looking straight down the -z axis at the face."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [x, y, range_m]
    return T


def _views(surface: SurfaceMap, cam: CameraCalibration, errors_m: list[tuple[float, float]]):
    """Per view: the image its true pose sees, its cavity mask, and the pose the trajectory gives
    it (off by `errors_m` along the face)."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    dirs = PixelRays.of(cam, np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64))
    out = []
    for k, (ex, ey) in enumerate(errors_m):
        true = _above(*(CAVITY_M + np.array([0.01 * (k - 1), -0.01 * k])))  # views 1 cm apart
        grey = np.nan_to_num(surface.cast_from(true, dirs, grey=True)["grey"], nan=0.55).reshape(H, W)
        image = np.clip(grey * 255.0, 0, 255).astype(np.uint8)
        probs = np.zeros((H, W, len(DEFECT_CLASSES)), np.float32)
        probs[..., SPALLING] = 1.0
        ev = ImageEvidence(probs, np.zeros((H, W), bool), np.zeros((0, 4), np.int64), np.zeros(0, np.int64))
        ev.spall_mask = image < 0.35 * 255
        est = true.copy()
        est[:2, 3] += [ex, ey]
        out.append((image, ev, est))
    return out


def _centre_and_area(surface: SurfaceMap, cells: np.ndarray) -> tuple[np.ndarray, float]:
    a = surface.vertex_area_m2[cells]
    return (surface.vertices_world[cells, :2] * a[:, None]).sum(0) / a.sum(), float(a.sum())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_views_aligned_to_the_map_vote_the_cavity_where_the_map_shows_it(seed: int):
    surface = _textured_face(seed)
    cam = CameraCalibration(np.eye(4), (W, H), (240.0, 240.0, W / 2, H / 2))
    # the trajectory puts two views 2 cm off one way and one view 1.5 cm the other way
    views = _views(surface, cam, [(0.02, 0.0), (0.02, 0.005), (-0.015, -0.01)])
    voter = MultiViewVoter(surface, cam, VoteConfig(pixel_step=1))
    for k, (_, ev, est) in enumerate(views):
        voter.add_view(k, k, est, ev)
    votes = voter.votes
    as_flown = np.nonzero((votes.spall_seen >= 2) & (votes.spall_fraction() >= 0.5))[0]
    labels = cluster_cells(surface.vertices_world[as_flown], 0.02)
    as_flown = as_flown[labels == np.argmax(np.bincount(labels))]  # the cavity, not dark mottling
    centre_flown, _ = _centre_and_area(surface, as_flown)
    assert np.linalg.norm(centre_flown - CAVITY_M) > 0.008  # the smear moves the voted cavity

    aligner = RegionAligner(
        surface,
        cam,
        voter.records,
        lambda i: views[i][:2],
        VoteConfig(pixel_step=1),
        ViewAlignConfig(min_views=3),
        merge_gap_m=0.02,
    )
    region, shifts = aligner.refine(Region(SPALLING, as_flown, fine=True))
    assert len(shifts) == 3
    # each view's shift is its pose error in pixels (the image's v axis runs along -y of the face)
    errors_px = np.array([[0.02, 0.0], [0.02, 0.005], [-0.015, -0.01]]) * 240.0
    got_px = np.array([[sh.du_px, sh.dv_px] for sh in shifts])
    assert got_px == pytest.approx(errors_px * [1.0, -1.0], abs=0.5)
    centre, area = _centre_and_area(surface, region.cells)
    assert np.linalg.norm(centre - CAVITY_M) < 0.003
    assert area == pytest.approx(np.pi * CAVITY_R_M**2, rel=0.15)


def test_a_view_of_plain_texture_gives_no_alignment_and_the_region_stays():
    surface = _textured_face(0)
    surface.colors[:] = 0.55  # no texture anywhere: nothing to align on
    cam = CameraCalibration(np.eye(4), (W, H), (240.0, 240.0, W / 2, H / 2))
    views = _views(surface, cam, [(0.02, 0.0), (0.0, 0.0), (-0.02, 0.0)])
    voter = MultiViewVoter(surface, cam, VoteConfig(pixel_step=1))
    for k, (_, ev, est) in enumerate(views):
        voter.add_view(k, k, est, ev)
    cells = np.arange(0, 50)
    aligner = RegionAligner(
        surface, cam, voter.records, lambda i: views[i][:2], VoteConfig(pixel_step=1), ViewAlignConfig(), 0.02
    )
    region, shifts = aligner.refine(Region(SPALLING, cells, fine=True))
    assert shifts == [] and np.array_equal(region.cells, cells)


@pytest.mark.parametrize("corner", [(0, 0), (30, 41), (W - 24, H - 24)])
def test_a_patch_is_blurred_as_the_whole_image_would_be(corner: tuple[int, int]):
    """The patch is blurred with only the image around it, at the image's edges too."""
    surface = _textured_face(0)
    cam = CameraCalibration(np.eye(4), (W, H), (240.0, 240.0, W / 2, H / 2))
    cfg = ViewAlignConfig(blur_px=1.5)
    aligner = RegionAligner(surface, cam, [], lambda i: None, VoteConfig(), cfg, 0.02)
    image = np.random.default_rng(1).integers(0, 256, (H, W), dtype=np.uint8)
    u0, v0 = corner
    patch = SimpleNamespace(u0=u0, v0=v0, n=24)
    whole = cv2.GaussianBlur(image.astype(np.float32) / 255.0, (0, 0), 1.5)
    got = aligner._blurred_patch(image, patch)
    assert got == pytest.approx(whole[v0 : v0 + 24, u0 : u0 + 24], abs=1e-6)


def test_the_map_grey_level_is_interpolated_across_the_hit_triangle():
    """`SurfaceMap.cast` with grey: the barycentric mix of the hit triangle's vertex colours."""
    surface = _textured_face(0)
    cam = CameraCalibration(np.eye(4), (W, H), (240.0, 240.0, W / 2, H / 2))
    T = _above(0.3, 0.3)
    dirs = PixelRays.of(cam, np.array([[10.0, 20.0], [60.5, 60.5], [100.0, 7.0]]))
    hit = surface.cast_from(T, dirs, grey=True)
    p_world = T[:3, 3] + hit["t_hit"][:, None] * (dirs @ T[:3, :3].T)
    # on the unit-spaced grid, the grey level is bilinear within each half cell's triangle
    cell = 0.01
    ix, iy = p_world[:, 0] / cell, p_world[:, 1] / cell
    i0, j0 = np.floor(ix).astype(int), np.floor(iy).astype(int)
    fx, fy = ix - i0, iy - j0
    g = surface.colors[:, 0].reshape(61, 61)
    g00, g10, g01, g11 = g[j0, i0], g[j0, i0 + 1], g[j0 + 1, i0], g[j0 + 1, i0 + 1]
    below = fx + fy <= 1.0  # triangle (k, k+1, k+n) of the cell, else (k+1, k+n+1, k+n)
    lower = g00 + fx * (g10 - g00) + fy * (g01 - g00)
    upper = g11 + (1 - fx) * (g01 - g11) + (1 - fy) * (g10 - g11)
    want = np.where(below, lower, upper)
    assert hit["grey"] == pytest.approx(want, abs=1e-5)
    miss = surface.cast_from(_above(5.0, 5.0), dirs, grey=True)
    assert np.isnan(miss["grey"]).all() and (miss["vertex"] == -1).all()


def _voted_cavity(surface: SurfaceMap, core: np.ndarray, opening: np.ndarray) -> np.ndarray:
    """The voted cavity as the aligner cuts it: the largest blob of cells voted a cavity, with the
    rest of its opening."""
    ids = np.nonzero(core)[0]
    labels = cluster_cells(surface.vertices_world[ids], 0.02)
    part = ids[labels == np.argmax(np.bincount(labels))]
    return with_opening_cells(surface, part, opening, 0.02) if opening.any() else part


@pytest.mark.parametrize("openings", [False, True])
@pytest.mark.parametrize("range_exp", [0.0, 2.0])
def test_the_aligned_vote_weighs_views_as_the_voter_does(range_exp: float, openings: bool):
    """Views on their true poses: the re-vote of the aligned views gives the voter's cavity, with
    the cavity range weight on or off, with openings or without. One near view sees the true
    cavity; two far views see it 2 px wider, which only the range weight outvotes."""
    surface = _textured_face(3)
    cam = CameraCalibration(np.eye(4), (W, H), (240.0, 240.0, W / 2, H / 2))
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    dirs = PixelRays.of(cam, np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64))
    cfg = VoteConfig(pixel_step=1, cavity_range_exp=range_exp)
    voter = MultiViewVoter(surface, cam, cfg)
    views = []
    for k, (dx, dy, range_m) in enumerate([(0.0, 0.0, 0.8), (0.01, -0.01, 2.0), (-0.01, 0.01, 2.0)]):
        T = _above(CAVITY_M[0] + dx, CAVITY_M[1] + dy, range_m)
        grey = np.nan_to_num(surface.cast_from(T, dirs, grey=True)["grey"], nan=0.55).reshape(H, W)
        image = np.clip(grey * 255.0, 0, 255).astype(np.uint8)
        probs = np.zeros((H, W, len(DEFECT_CLASSES)), np.float32)
        probs[..., SPALLING] = 1.0
        ev = ImageEvidence(probs, np.zeros((H, W), bool), np.zeros((0, 4), np.int64), np.zeros(0, np.int64))
        core = (image < 0.35 * 255).astype(np.uint8)
        if k:  # a far view reads the cavity 2 px (4 cm) wider
            core = cv2.dilate(core, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
        ev.spall_mask = core.astype(bool)
        if openings:
            ev.spall_opening_mask = cv2.dilate(core, np.ones((3, 3), np.uint8)).astype(bool)
        voter.add_view(k, k, T, ev)
        views.append((image, ev))
    votes = voter.votes
    seen = votes.spall_seen >= cfg.min_views
    want = _voted_cavity(
        surface,
        seen & (votes.spall_fraction() >= cfg.spall_min_fraction),
        seen & (votes.spall_opening_fraction() >= cfg.spall_min_fraction),
    )
    aligner = RegionAligner(
        surface, cam, voter.records, lambda i: views[i], cfg, ViewAlignConfig(min_views=3), merge_gap_m=0.02
    )
    region, shifts = aligner.refine(Region(SPALLING, want, fine=True))
    assert len(shifts) == 3 and all(np.hypot(s.du_px, s.dv_px) < 0.3 for s in shifts)
    _, want_area = _centre_and_area(surface, want)
    _, got_area = _centre_and_area(surface, region.cells)
    # (the views' sub-pixel shifts move the cells on the cavity's edge)
    assert got_area == pytest.approx(want_area, rel=0.1)
    assert len(np.setxor1d(region.cells, want)) <= 0.1 * len(want)
    # the setting decides the cavity: the far views' wider one stands only without the range weight
    disc_m2 = np.pi * CAVITY_R_M**2
    assert want_area < 1.4 * disc_m2 if range_exp else want_area > 1.6 * disc_m2
