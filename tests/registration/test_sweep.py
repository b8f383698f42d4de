"""Plane sweep between two views: heights of a textured wall with a flat-bottomed cavity, rendered
exactly (ray casting of the wall, the cavity's floor and its walls), and the spall figures from
pairs of views."""

import cv2
import numpy as np
import pytest

from flightlog import CameraCalibration
from registration.config import ReliefConfig, SweepConfig
from registration.relief import ReliefAccumulator, ReliefMeasurement, plane_of
from registration.sweep import (
    PairScores,
    SweepView,
    _highpass,
    agreeing_layers,
    heights_of,
    multi_baseline_guide,
    pair_scores,
    pick_pairs,
    sweep_reliefs,
    sweep_resolves,
)

F_PX, W, H = 458.0, 376, 240
CAM = CameraCalibration(np.eye(4), (W, H), (F_PX, F_PX, W / 2, H / 2))
DEPTH_M, RADIUS_M, STANDOFF_M = 0.02, 0.05, 1.4
TEX_MM = 1.0  # texture resolution on the wall


@pytest.fixture(scope="module")
def texture() -> np.ndarray:
    """A concrete-like random texture over 1.2 x 1.2 m of the wall, 1 mm per texel."""
    rng = np.random.default_rng(3)
    t = cv2.GaussianBlur(rng.random((1200, 1200)).astype(np.float32), (0, 0), 2.0)
    return (t - t.min()) / np.ptp(t) * 200 + 20


def _pair_heights(ref: SweepView, other: SweepView, plane, uv, res: float, cfg: SweepConfig):
    """(heights, scores) of one pair alone."""
    return heights_of(pair_scores(CAM, ref, other, plane, uv, res, cfg), cfg)


def _render(texture: np.ndarray, centre_world: np.ndarray) -> SweepView:
    """The wall is z = 0 (normal +z, towards the camera) with a cylinder cavity at the origin; the
    camera looks straight down from `centre_world` (its x along the world's x, y along -y)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = centre_world
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d = np.stack([(u - W / 2) / F_PX, (v - H / 2) / F_PX, np.ones_like(u)], axis=-1) @ T[:3, :3].T
    o = T[:3, 3]
    hit = o + d * ((0.0 - o[2]) / d[..., 2])[..., None]  # the wall's plane
    inside = np.hypot(hit[..., 0], hit[..., 1]) < RADIUS_M
    floor = o + d * ((-DEPTH_M - o[2]) / d[..., 2])[..., None]
    on_floor = inside & (np.hypot(floor[..., 0], floor[..., 1]) < RADIUS_M)
    # otherwise the ray enters the cavity and meets its wall: where it crosses the cylinder
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = 2 * (o[0] * d[..., 0] + o[1] * d[..., 1])
    c = o[0] ** 2 + o[1] ** 2 - RADIUS_M**2
    t_wall = (-b + np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))) / np.maximum(2 * a, 1e-12)
    wall = o + d * t_wall[..., None]
    p = np.where(on_floor[..., None], floor, np.where(inside[..., None], wall, hit))
    # the wall's texture unrolled around the cylinder; floor and face share the face texture
    px = p[..., 0] * 1000 / TEX_MM + 600
    py = np.where(inside & ~on_floor, p[..., 2] * 1000 / TEX_MM + 300, p[..., 1] * 1000 / TEX_MM + 600)
    img = cv2.remap(texture, px.astype(np.float32), py.astype(np.float32), cv2.INTER_LINEAR)
    return SweepView(img.astype(np.float32), T)


def test_pairs_take_the_farthest_views_in_range_on_both_sides():
    x = np.arange(0.0, 1.01, 0.05)
    centres = np.stack([x, np.zeros_like(x), np.ones_like(x)], axis=1)
    order = [10, 9, 11, 4, 16, 6, 14]  # best views first: the middle of the pass
    c = centres[order]
    cfg = SweepConfig(pairs=5, min_baseline_m=0.2, max_baseline_m=0.4)
    pairs = pick_pairs(c, cfg)
    assert len(pairs) == 5 and len({frozenset(p) for p in pairs}) == 5
    for a, b in pairs:
        assert 0.2 - 1e-9 <= np.linalg.norm(c[a] - c[b]) <= 0.4 + 1e-9
    # the best view pairs with the farthest view in range on each side of it
    (r0, o0), (r1, o1) = pairs[:2]
    assert r0 == r1 == 0
    assert np.linalg.norm(c[o0] - c[0]) == pytest.approx(0.3)
    assert (c[o0, 0] - c[0, 0]) * (c[o1, 0] - c[0, 0]) < 0
    assert pick_pairs(c, SweepConfig(min_baseline_m=0.9, max_baseline_m=1.0)) == []


def _pair_over_the_cavity(texture: np.ndarray, half_size_m: float, res: float):
    """Two views 0.4 m apart over the cavity, its plane and the raster (H, W, 2) around it."""
    a = _render(texture, np.array([-0.2, 0.0, STANDOFF_M]))
    b = _render(texture, np.array([0.2, 0.02, STANDOFF_M]))
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    g = np.arange(-half_size_m, half_size_m + 1e-9, res)
    return a, b, plane, np.stack(np.meshgrid(g, g), axis=-1)


def test_sweep_recovers_a_cavity_too_shallow_for_the_stereo_baseline(texture):
    # 20 mm at 1.4 m: 0.5 px of disparity with the 0.11 m stereo baseline; 0.4 m apart, 1.9 px
    res = 0.004
    a, b, plane, uv = _pair_over_the_cavity(texture, 0.12, res)
    h, score = _pair_heights(a, b, plane, uv, res, SweepConfig())
    xyz = plane.to_3d(uv.reshape(-1, 2)).reshape(uv.shape[0], uv.shape[1], 3)
    r = np.hypot(xyz[..., 0], xyz[..., 1])
    floor = r < RADIUS_M - 0.02
    face = (r > RADIUS_M + 0.03) & (np.abs(xyz[..., :2]).max(axis=-1) < 0.1)  # patches inside the raster
    assert np.isfinite(h[floor]).mean() > 0.9 and np.isfinite(h[face]).mean() > 0.9
    assert np.nanmedian(h[floor]) == pytest.approx(-DEPTH_M, abs=0.002)
    assert abs(np.nanmedian(h[face])) < 0.001
    assert np.nanmedian(score[face]) > 0.8
    # an untextured pair gives no heights rather than wrong ones
    flat = SweepView(np.full((H, W), 100.0, np.float32), a.T_world_cam)
    h_flat, _ = _pair_heights(flat, SweepView(flat.image, b.T_world_cam), plane, uv, res, SweepConfig())
    assert not np.isfinite(h_flat).any()


def test_spall_figures_from_pairs_of_views(texture):
    xs = np.arange(-0.3, 0.31, 0.1)
    views = [_render(texture, np.array([x, 0.01 * k, STANDOFF_M])) for k, x in enumerate(xs)]
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    # the region's cells: the map's 1 cm cells within the cavity, seen slightly smaller
    g = np.arange(-0.06, 0.061, 0.01)
    cells = np.array([(x, y) for x in g for y in g if np.hypot(x, y) < RADIUS_M - 0.01])
    order = list(np.argsort(np.abs(xs)))  # best views: the most fronto-parallel first
    cfg = ReliefConfig()
    got = sweep_reliefs([("s1", plane, cells, order)], lambda i: views[i], CAM, cfg, 0.01)
    m = got["s1"]
    true_area = np.pi * RADIUS_M**2
    assert m.views >= 3
    assert m.max_depth_m == pytest.approx(DEPTH_M, rel=0.15)
    assert m.area_m2 == pytest.approx(true_area, rel=0.2)
    assert m.volume_m3 == pytest.approx(true_area * DEPTH_M, rel=0.2)
    assert np.linalg.norm(m.centroid_uv) < 0.01
    # an extent given by other layers (stereo's outline) is kept; the sweep measures depth in it
    acc = ReliefAccumulator(plane, cells, 0.01, cfg)
    disc = np.linalg.norm(acc.raster_uv(), axis=-1) < RADIUS_M
    given = ReliefMeasurement(0.0, 0.0, 0.0, 0.0, 0, np.zeros((0, 2)), np.zeros(2), 1.0, False, disc)
    within = sweep_reliefs(
        [("s1", plane, cells, order)], lambda i: views[i], CAM, cfg, 0.01, extents={"s1": given}
    )
    w = within["s1"]
    assert w.area_m2 == pytest.approx(disc.sum() * cfg.raster_m**2) and not w.extent_from_depth
    # (the correlation patch and the smoothing round the vertical wall off inside the rim)
    assert w.mean_depth_m == pytest.approx(DEPTH_M, rel=0.2)
    assert w.volume_m3 == pytest.approx(true_area * DEPTH_M, rel=0.2)
    # unreadable views are skipped; with fewer than two left there is no measurement
    assert sweep_reliefs([("s1", plane, cells, order)], lambda i: None, CAM, cfg, 0.01) == {}


def test_refinement_with_a_smaller_patch_sharpens_the_cavity_wall(texture):
    res = 0.004
    a, b, plane, uv = _pair_over_the_cavity(texture, 0.1, res)
    r = np.hypot(uv[..., 0], uv[..., 1])
    truth = np.where(r < RADIUS_M, -DEPTH_M, 0.0)
    rim = np.abs(r - RADIUS_M) < 0.015  # where the 30 mm patch straddles face and floor
    coarse, _ = _pair_heights(a, b, plane, uv, res, SweepConfig(refine_patch_m=None))
    fine, _ = _pair_heights(a, b, plane, uv, res, SweepConfig())  # the default: refined
    err_coarse = np.nanmedian(np.abs(coarse - truth)[rim])
    err_fine = np.nanmedian(np.abs(fine - truth)[rim])
    assert err_fine < 0.8 * err_coarse, (err_fine, err_coarse)
    assert np.isfinite(fine[rim]).mean() >= np.isfinite(coarse[rim]).mean()
    floor = r < RADIUS_M - 0.02
    assert np.nanmedian(fine[floor]) == pytest.approx(-DEPTH_M, abs=0.002)


def test_alignment_keeps_the_sweep_working_with_a_relative_pose_error(texture):
    res = 0.004
    a, b, plane, uv = _pair_over_the_cavity(texture, 0.12, res)
    r = np.hypot(uv[..., 0], uv[..., 1])
    floor = r < RADIUS_M - 0.02
    face = (r > RADIUS_M + 0.03) & (np.abs(uv).max(axis=-1) < 0.1)
    T = b.T_world_cam.copy()
    T[1, 3] += 0.01  # the pair's relative pose 1 cm off across the baseline (a trajectory error)
    wrong = SweepView(b.image, T)
    h_raw, _ = _pair_heights(a, wrong, plane, uv, res, SweepConfig(align_max_m=0.0))
    assert np.isfinite(h_raw[face]).mean() < 0.1  # across the epipolar line no height matches
    aligned = SweepConfig()
    assert aligned.align_max_m >= 0.02
    h, _ = _pair_heights(a, wrong, plane, uv, res, aligned)
    assert np.isfinite(h[floor]).mean() > 0.9 and np.isfinite(h[face]).mean() > 0.9
    # the relief's levelling removes the offset the error leaves; the depth below the face is right
    assert np.nanmedian(h[floor]) - np.nanmedian(h[face]) == pytest.approx(-DEPTH_M, abs=0.002)
    # with the right pose the alignment changes nothing
    h_true, _ = _pair_heights(a, b, plane, uv, res, aligned)
    assert abs(np.nanmedian(h_true[face])) < 0.001
    assert np.nanmedian(h_true[floor]) == pytest.approx(-DEPTH_M, abs=0.002)


@pytest.mark.parametrize("wrong_below_x", [-1.0, 0.15])
def test_pairs_that_disagree_leave_the_depth_to_stereo(texture, wrong_below_x):
    """Views whose poses are wrong by more than the spall (a locally wrong trajectory) sweep the flat
    wall beside it: they agree with each other and read it flat, outvoting the right pairs."""
    xs = np.arange(-0.4, 0.41, 0.1)
    views = []
    for k, x in enumerate(xs):
        centre = np.array([x, 0.01 * k, STANDOFF_M])
        if x < wrong_below_x:  # the view saw the wall 0.25 m beside where its pose says
            seen = _render(texture, centre + np.array([0.0, 0.25, 0.0]))
            T = seen.T_world_cam.copy()
            T[1, 3] -= 0.25
            views.append(SweepView(seen.image, T))
        else:
            views.append(_render(texture, centre))
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    g = np.arange(-0.06, 0.061, 0.01)
    cells = np.array([(x, y) for x in g for y in g if np.hypot(x, y) < RADIUS_M - 0.01])
    region = [("s1", plane, cells, list(np.argsort(np.abs(xs))))]
    disc = (
        np.linalg.norm(ReliefAccumulator(plane, cells, 0.01, ReliefConfig()).raster_uv(), axis=-1) < RADIUS_M
    )
    stereo = ReliefMeasurement(0.0, 0.0, 0.0, 0.0, 0, np.zeros((0, 2)), np.zeros(2), 1.0, True, disc)

    def swept(sweep: SweepConfig):
        cfg = ReliefConfig(sweep=sweep)
        return sweep_reliefs(region, lambda i: views[i], CAM, cfg, 0.01, extents={"s1": stereo}).get("s1")

    checked, unchecked = swept(SweepConfig()), swept(SweepConfig(agree_rel=1e6))
    if wrong_below_x < -0.5:  # all poses right: the pairs agree on the depth
        assert checked.views >= 4
        assert checked.mean_depth_m == pytest.approx(DEPTH_M, rel=0.2)
    else:  # the wrong pairs outvote the right ones: the sweep reads the spall flat
        assert unchecked.views >= 3 and unchecked.mean_depth_m < 0.2 * DEPTH_M
        assert checked is None  # the pairs disagree: no figure, stereo's stands


def test_a_consensus_of_pairs_stands_without_those_that_read_noise():
    """Pair depths over a spall's outline (mm), measured on flown demos: a pair on weakly textured
    concrete can read anything, a pair with wrong poses reads the face beside the spall (flat)."""
    cfg = ReliefConfig()
    # pairs that agree within the spread allowed are all kept (world 0, a 4 mm mean depth)
    d = np.array([2.3, 3.6, 3.8, 3.0, 2.8, 3.0, 6.5, 5.0]) * 1e-3
    assert agreeing_layers(d, cfg).all()
    # world 21 with the true trajectory, true mean depth 21 mm: six pairs agree, two read noise
    d = np.array([20.2, 20.0, 19.7, 12.2, 19.8, -9.1, 18.1, 20.1]) * 1e-3
    assert agreeing_layers(d, cfg).tolist() == [True, True, True, False, True, False, True, True]
    # pairs that did not see it do not count
    assert agreeing_layers(np.array([14.6, 16.3, 15.7, np.nan]) * 1e-3, cfg).tolist() == [True] * 3 + [False]
    # three pairs read it flat and one deeper: wrong poses can outvote the right pair, so no consensus
    assert agreeing_layers(np.array([0.02, 0.18, -0.05, 18.4]) * 1e-3, cfg) is None
    # no majority (a 14 mm spall on weakly textured concrete)
    assert agreeing_layers(np.array([7.7, 5.4, 2.6, -23.2, -16.7, -9.8, -30.2, -15.4]) * 1e-3, cfg) is None
    # too few pairs
    assert agreeing_layers(np.array([20.0, 20.0, np.nan, np.nan]) * 1e-3, cfg) is None
    four = cfg.model_copy(update={"min_views": 4})
    assert agreeing_layers(np.array([20.0, 20.0, 20.0, 2.0]) * 1e-3, four) is None


def _peaks(heights: np.ndarray, shape, peaks: list[tuple[np.ndarray, float, float]]) -> np.ndarray:
    """Correlation curves (levels, H, W): a floor of 0.1 and Gaussian peaks (cell mask, height m,
    score) 4 mm wide."""
    out = np.full((len(heights), *shape), 0.1, np.float32)
    for mask, h0, score in peaks:
        bump = score * np.exp(-(((heights - h0) / 0.004) ** 2)).astype(np.float32)
        out[:, mask] = np.maximum(out[:, mask], bump[:, None])
    return out


def test_averaged_pairs_settle_cells_where_single_pairs_match_at_the_wrong_height():
    """Each pair matches a shadowed floor 20 mm deep (0.6) but scores higher (0.7) at a false
    height that depends on its baseline; the third pair's poses are 4 mm off along its baseline,
    which moves all its heights."""
    cfg = SweepConfig(refine_patch_m=None)
    heights = np.arange(-cfg.depth_range_m, cfg.height_range_m + 1e-12, cfg.step_m)
    shape = (8, 8)
    floor = np.zeros(shape, bool)
    floor[2:6, 2:6] = True
    face = ~floor
    pairs = []
    for false_m, off in ((-0.09, 0.0), (-0.06, 0.0), (-0.10, 0.004)):
        curves = _peaks(
            heights, shape, [(face, off, 0.9), (floor, -0.02 + off, 0.6), (floor, false_m + off, 0.7)]
        )
        pairs.append(PairScores(heights, curves, None))
    alone = [heights_of(ps, cfg)[0] for ps in pairs]
    assert all(
        np.allclose(h[floor], f + o, atol=1e-3)
        for h, (f, o) in zip(alone, ((-0.09, 0), (-0.06, 0), (-0.1, 0.004)), strict=True)
    )
    guide, offsets = multi_baseline_guide(pairs, cfg, face)
    assert offsets == pytest.approx([0.0, 0.0, 0.004])
    assert np.allclose(guide[floor], -0.02, atol=1e-3) and np.allclose(guide[face], 0.0, atol=1e-3)
    for ps, off in zip(pairs, offsets, strict=True):
        h, _ = heights_of(ps, cfg, guide + off)
        assert np.allclose(h[floor], -0.02 + off, atol=1e-3) and np.allclose(h[face], off, atol=1e-3)


def test_smooth_shading_is_removed_at_the_same_size_on_the_plane_from_any_distance():
    """A cavity wall's smooth shading correlates with itself at any shift; the texture stays."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    rng = np.random.default_rng(0)
    u = np.arange(W, dtype=np.float32)
    ramp = np.tile(u * 0.5, (H, 1))
    texture = rng.normal(0.0, 5.0, (H, W)).astype(np.float32)
    near, far = (SweepView(ramp + texture, np.diag([1.0, -1.0, -1.0, 1.0]) @ np.eye(4)) for _ in range(2))
    near.T_world_cam[:3, 3], far.T_world_cam[:3, 3] = (0.0, 0.0, 1.0), (0.0, 0.0, 2.0)
    inner = (slice(40, H - 40), slice(60, W - 60))
    for view in (near, far):
        out = _highpass(CAM, view, plane, 0.03).image
        assert np.abs(out[inner] - texture[inner]).std() < 0.2 * texture.std()  # the ramp is gone
    # the Gaussian is 30 mm on the plane: 13.7 px from 1 m, 6.9 px from 2 m
    bump = np.zeros((H, W), np.float32)
    bump[H // 2, W // 2] = 1.0
    widths = []
    for view in (near, far):
        out = _highpass(CAM, SweepView(bump, view.T_world_cam), plane, 0.03).image
        widths.append(np.sum(out[H // 2] < 0))  # the blurred part subtracted around the spike
    assert widths[0] > 1.6 * widths[1]


@pytest.mark.parametrize("stereo_depth_share", [0.4, 1.0])
def test_a_depression_stereo_read_shallow_takes_the_sweeps_extent(texture, stereo_depth_share):
    """Stereo outlined only the cavity's middle (half its radius), as where it reads the cavity
    shallow: the sweep's own depression is the extent where stereo read under 0.7 of the pairs'
    max depth; a depression stereo resolved keeps its outline."""
    xs = np.arange(-0.3, 0.31, 0.1)
    views = [_render(texture, np.array([x, 0.01 * k, STANDOFF_M])) for k, x in enumerate(xs)]
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    g = np.arange(-0.06, 0.061, 0.01)
    cells = np.array([(x, y) for x in g for y in g if np.hypot(x, y) < RADIUS_M - 0.01])
    region = [("s1", plane, cells, list(np.argsort(np.abs(xs))))]
    middle = (
        np.linalg.norm(ReliefAccumulator(plane, cells, 0.01, ReliefConfig()).raster_uv(), axis=-1)
        < 0.5 * RADIUS_M
    )
    stereo = ReliefMeasurement(
        0.0, stereo_depth_share * DEPTH_M, 0.0, 0.0, 0, np.zeros((0, 2)), np.zeros(2), 1.0, True, middle
    )
    middle_m2 = middle.sum() * ReliefConfig().raster_m ** 2

    def area(share: float) -> float:
        cfg = ReliefConfig(sweep=SweepConfig(stereo_resolved_share=share))
        return sweep_reliefs(region, lambda i: views[i], CAM, cfg, 0.01, extents={"s1": stereo})["s1"].area_m2

    assert area(0.0) == pytest.approx(middle_m2)  # stereo's outline, however shallow stereo read it
    if stereo_depth_share < 0.7:
        assert area(0.7) == pytest.approx(np.pi * RADIUS_M**2, rel=0.2)
    else:
        assert area(0.7) == pytest.approx(middle_m2)


def test_the_sweep_resolves_spalls_four_finest_patches_wide():
    cfg = SweepConfig()  # the finest patch: refine_patch_m, 18 mm
    assert sweep_resolves(0.085, cfg) and sweep_resolves(4 * 0.018, cfg)
    assert not sweep_resolves(0.042, cfg)
    assert not sweep_resolves(0.10, SweepConfig(refine_patch_m=None))  # the 30 mm patch alone
