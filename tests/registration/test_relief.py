"""The relief of a segmented cavity from layers of heights that blur it (as correlation windows
and smoothing do): its cells keep the area, and its volume takes the depression just around them."""

import cv2
import numpy as np
import pytest

from registration.config import ReliefConfig
from registration.relief import ReliefAccumulator, inscribed_diameter_m, plane_of

RADIUS_M, DEPTH_M, BLUR_M = 0.05, 0.02, 0.006


def _layers(acc: ReliefAccumulator, n: int, rng: np.random.Generator) -> None:
    """`n` layers of a flat-bottomed cylinder cavity at the origin of the plane z = 0, blurred by a
    Gaussian of `BLUR_M`, with 0.5 mm of noise and a few cells missing in each."""
    res = acc.cfg.raster_m
    uv = acc.raster_uv()
    depth = np.where(np.linalg.norm(uv, axis=-1) < RADIUS_M, DEPTH_M, 0.0).astype(np.float32)
    depth = cv2.GaussianBlur(depth, (0, 0), BLUR_M / res)
    for _ in range(n):
        h = -depth + rng.normal(0.0, 0.0005, depth.shape)
        seen = rng.random(depth.shape) > 0.05
        p = np.column_stack([uv[seen], h[seen]])
        assert acc.add_view(p)


@pytest.mark.parametrize("margin_m", [0.0, 0.01])
def test_a_segmented_cavity_keeps_its_area_and_its_blurred_volume(margin_m):
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    # the region's 1 cm cells inside the cavity's outline (as the images segment it)
    g = np.arange(-0.06, 0.061, 0.01)
    cells = np.array([(x, y) for x in g for y in g if np.hypot(x, y) < RADIUS_M - 0.005])
    cfg = ReliefConfig(volume_margin_m=margin_m, segment_grow_fraction=0.0)  # the cells stay the extent
    acc = ReliefAccumulator(plane, cells, 0.01, cfg)
    _layers(acc, 5, np.random.default_rng(0))
    m = acc.measure(segmented=True)
    assert m is not None and not m.extent_from_depth
    footprint_m2 = acc.footprint.sum() * cfg.raster_m**2
    assert m.area_m2 == pytest.approx(footprint_m2)
    true_m3 = np.pi * RADIUS_M**2 * DEPTH_M
    assert m.max_depth_m == pytest.approx(DEPTH_M, rel=0.1)
    assert m.mean_depth_m == pytest.approx(m.volume_m3 / m.area_m2)
    if margin_m == 0.0:  # the blur's share outside the outline is lost
        assert m.volume_m3 < 0.92 * true_m3, m.volume_m3 / true_m3
        assert np.array_equal(m.volume_extent, acc.footprint)
    else:
        assert m.volume_m3 == pytest.approx(true_m3, rel=0.04), m.volume_m3 / true_m3
        assert m.volume_extent.sum() > acc.footprint.sum()
        # the sweep's path: the same extent and volume cells given to other layers
        w = acc.measure_within(m.extent, False, m.volume_extent)
        assert w.volume_m3 == pytest.approx(m.volume_m3, rel=0.05)
        assert w.area_m2 == pytest.approx(m.area_m2)


def _core_cells(radius_m: float) -> np.ndarray:
    g = np.arange(-0.06, 0.061, 0.01)
    return np.array([(x, y) for x in g for y in g if np.hypot(x, y) < radius_m])


@pytest.mark.parametrize("grow_fraction", [0.0, 0.5])
def test_a_segmented_core_grows_to_the_cavitys_wall(grow_fraction):
    """The images segment a cavity's dark core (here 70% of its radius): the depression around the
    cells outlines the cavity where its blurred depth falls to half the cells' depth."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    cfg = ReliefConfig(segment_grow_fraction=grow_fraction)
    acc = ReliefAccumulator(plane, _core_cells(0.7 * RADIUS_M), 0.01, cfg)
    _layers(acc, 5, np.random.default_rng(1))
    m = acc.measure(segmented=True)
    true_m2 = np.pi * RADIUS_M**2
    footprint_m2 = acc.footprint.sum() * cfg.raster_m**2
    assert footprint_m2 < 0.65 * true_m2
    if grow_fraction == 0.0:  # the cells are the extent: the core's area
        assert not m.extent_from_depth and m.area_m2 == pytest.approx(footprint_m2)
    else:
        assert m.extent_from_depth and m.extent[acc.footprint].all()
        assert m.grown_m2 == pytest.approx((m.extent.sum() - acc.footprint.sum()) * cfg.raster_m**2)
        assert m.area_m2 == pytest.approx(true_m2, rel=0.06), m.area_m2 / true_m2
        assert m.volume_m3 == pytest.approx(true_m2 * DEPTH_M, rel=0.06), m.volume_m3 / (true_m2 * DEPTH_M)
        assert m.max_depth_m == pytest.approx(DEPTH_M, rel=0.1)


def test_a_core_grows_no_farther_than_the_cavity_is_deep():
    """A shallow dish (8 mm) blurred wide: its depression reaches far past the cells, the growth
    stops one cavity depth away from them."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    cfg = ReliefConfig(segment_grow_fraction=0.5)
    acc = ReliefAccumulator(plane, _core_cells(0.6 * RADIUS_M), 0.01, cfg)
    uv = acc.raster_uv()
    depth = np.where(np.linalg.norm(uv, axis=-1) < RADIUS_M, 0.008, 0.0).astype(np.float32)
    depth = cv2.GaussianBlur(depth, (0, 0), 0.012 / cfg.raster_m)
    rng = np.random.default_rng(5)
    for _ in range(5):
        h = -depth + rng.normal(0.0, 0.0003, depth.shape)
        assert acc.add_view(np.column_stack([uv.reshape(-1, 2), h.reshape(-1)]))
    m = acc.measure(segmented=True)
    assert m.extent_from_depth and m.extent.sum() > acc.footprint.sum()
    core_m = np.percentile(depth[acc.footprint], 90)
    assert acc.dist_m[m.extent].max() <= core_m + 2 * cfg.raster_m


def test_a_core_grown_past_the_limit_keeps_its_cells():
    """Growth to more than `segment_grow_max` times the cells' area is taken for blur, not for the
    cavity (a core of 40% of the radius would have to grow 6-fold)."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    cfg = ReliefConfig(segment_grow_fraction=0.5)
    acc = ReliefAccumulator(plane, _core_cells(0.4 * RADIUS_M), 0.01, cfg)
    _layers(acc, 5, np.random.default_rng(4))
    m = acc.measure(segmented=True)
    assert not m.extent_from_depth
    assert m.area_m2 == pytest.approx(acc.footprint.sum() * cfg.raster_m**2)


def test_cells_on_a_flat_surface_do_not_grow():
    """Segmented cells where the layers see no depression (a dark stain, or a cavity too shallow
    for the depth): their depth is noise, and nothing is grown from it."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    cfg = ReliefConfig(segment_grow_fraction=0.5)
    acc = ReliefAccumulator(plane, _core_cells(RADIUS_M), 0.01, cfg)
    rng = np.random.default_rng(2)
    uv = acc.raster_uv().reshape(-1, 2)
    for _ in range(5):
        assert acc.add_view(np.column_stack([uv, rng.normal(0.0, 0.0005, len(uv))]))
    m = acc.measure(segmented=True)
    assert m is not None and not m.extent_from_depth
    assert m.area_m2 == pytest.approx(acc.footprint.sum() * cfg.raster_m**2)
    assert m.max_depth_m < 0.003


def test_cells_above_their_plane_measure_no_spall():
    """Segmented cells on a raised patch (the ring's plane is not the surface around a cavity:
    the ground at a pier's foot, a corner): the layers give no relief rather than a depth whose
    volume sums to nothing."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    acc = ReliefAccumulator(plane, _core_cells(RADIUS_M), 0.01, ReliefConfig())
    rng = np.random.default_rng(3)
    uv = acc.raster_uv().reshape(-1, 2)
    raised = np.where(np.linalg.norm(uv, axis=-1) < RADIUS_M, 0.01, 0.0)
    for _ in range(5):
        assert acc.add_view(np.column_stack([uv, raised + rng.normal(0.0, 0.0005, len(uv))]))
    assert acc.measure(segmented=True) is None
    assert acc.measure_within(acc.footprint, False) is None


def test_a_segmented_cavitys_depth_is_measured_on_the_smoothed_raster():
    """Cells kept as the extent take their depth as any given extent does (`measure_within`): on
    the smoothed raster levelled around them. Three noisy layers (3 mm, as stereo at range): the
    99th percentile of the unsmoothed cells would read the noise as depth."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    cfg = ReliefConfig(segment_grow_fraction=0.0)
    acc = ReliefAccumulator(plane, _core_cells(RADIUS_M - 0.005), 0.01, cfg)
    uv = acc.raster_uv()
    depth = np.where(np.linalg.norm(uv, axis=-1) < RADIUS_M, DEPTH_M, 0.0).astype(np.float32)
    depth = cv2.GaussianBlur(depth, (0, 0), BLUR_M / cfg.raster_m)
    rng = np.random.default_rng(7)
    for _ in range(3):
        h = -depth + rng.normal(0.0, 0.003, depth.shape)
        assert acc.add_view(np.column_stack([uv.reshape(-1, 2), h.reshape(-1)]))
    m = acc.measure(segmented=True)
    assert m is not None and not m.extent_from_depth
    assert m.max_depth_m == pytest.approx(DEPTH_M, rel=0.15), m.max_depth_m
    w = acc.measure_within(m.extent, False, m.volume_extent)
    assert m.max_depth_m == pytest.approx(w.max_depth_m) and m.volume_m3 == pytest.approx(w.volume_m3)


@pytest.mark.parametrize("inset_m", [0.0, 0.008])
def test_a_deeper_pit_beside_the_cavity_does_not_set_its_max_depth(inset_m):
    """Layers blur a deeper pit just outside a shallow cavity's outline into its rim cells (as the
    sweep's correlation patch does): the max depth is read inside the rim, out of the blur's reach."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    cfg = ReliefConfig(max_depth_inset_m=inset_m, segment_grow_fraction=0.0, volume_margin_m=0.0)
    g = np.arange(-0.06, 0.061, 0.01)
    cells = np.array([(x, y) for x in g for y in g if np.hypot(x, y) < RADIUS_M - 0.005])
    acc = ReliefAccumulator(plane, cells, 0.01, cfg)
    shallow_m, pit_m, pit_at = 0.008, 0.03, np.array([RADIUS_M + 0.004, 0.0])
    uv = acc.raster_uv()
    depth = np.where(np.linalg.norm(uv, axis=-1) < RADIUS_M, shallow_m, 0.0)
    depth = np.where(np.linalg.norm(uv - pit_at, axis=-1) < 0.01, pit_m, depth).astype(np.float32)
    box_px = round(0.018 / cfg.raster_m)  # the sweep's correlation patch (18 mm) blurs the layers
    depth = cv2.blur(depth, (box_px, box_px))
    rng = np.random.default_rng(3)
    for _ in range(5):
        h = -depth + rng.normal(0.0, 0.0005, depth.shape)
        assert acc.add_view(np.column_stack([uv.reshape(-1, 2), h.ravel()]))
    m = acc.measure(segmented=True)  # the cells are the extent
    assert m is not None and not m.extent_from_depth
    if inset_m == 0.0:  # the rim reads the pit's blur
        assert m.max_depth_m > 1.3 * shallow_m, m.max_depth_m
    else:
        assert m.max_depth_m == pytest.approx(shallow_m, rel=0.1), m.max_depth_m


@pytest.mark.parametrize("share", [0.0, 0.75])
def test_a_patch_that_few_layers_saw_does_not_set_the_max_depth(share):
    """Four layers see a 20 mm cavity; in a patch inside it two of them found nothing (as sweep
    pairs without a match), and the two that did read it 60 mm deep: the max depth is read on the
    cells that most layers saw, out of the smoothing's reach of the patch."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    cfg = ReliefConfig(max_depth_min_layer_share=share, segment_grow_fraction=0.0, volume_margin_m=0.0)
    g = np.arange(-0.06, 0.061, 0.01)
    cells = np.array([(x, y) for x in g for y in g if np.hypot(x, y) < RADIUS_M - 0.005])
    acc = ReliefAccumulator(plane, cells, 0.01, cfg)
    uv = acc.raster_uv()
    patch = np.linalg.norm(uv - [0.02, 0.0], axis=-1) < 0.012
    rng = np.random.default_rng(5)
    for k in range(4):
        depth = np.where(np.linalg.norm(uv, axis=-1) < RADIUS_M, DEPTH_M, 0.0)
        if k < 2:
            depth = np.where(patch, 0.06, depth)
        h = -depth + rng.normal(0.0, 0.0005, depth.shape)
        seen = ~patch if k >= 2 else np.ones(depth.shape, bool)
        assert acc.add_view(np.column_stack([uv[seen], h[seen]]))
    m = acc.measure(segmented=True)  # the cells are the extent
    assert m is not None and not m.extent_from_depth
    if share == 0.0:  # any cell: the patch's 60 mm
        assert m.max_depth_m > 2.0 * DEPTH_M, m.max_depth_m
    else:
        assert m.max_depth_m == pytest.approx(DEPTH_M, rel=0.1), m.max_depth_m


@pytest.mark.parametrize("segment_iou", [None, 0.7])
def test_a_segmented_cavity_is_outlined_by_its_cells_not_by_the_blurred_depression(segment_iou):
    """The images outline a cavity sharply (here exactly, on 4 mm cells); the layers blur its wall
    past the outline, so their depression at the 3 mm floor overlaps the cells well (IoU >= 0.7)
    and is still larger than the cavity. The cells keep the area; with `segment_iou` 0.7 the
    depression's outline is taken instead, as it was before."""
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    cfg = ReliefConfig(segment_grow_fraction=0.0)
    cell_m = 0.004  # each cell's footprint reaches 0.6 of a cell past its centre
    g = np.arange(-0.07, 0.0701, cell_m)
    cells = np.array([(x, y) for x in g for y in g if np.hypot(x, y) < RADIUS_M - 0.6 * cell_m])
    acc = ReliefAccumulator(plane, cells, cell_m, cfg)
    _layers(acc, 5, np.random.default_rng(6))
    m = acc.measure(segmented=True, segment_iou=segment_iou)
    true_m2 = np.pi * RADIUS_M**2
    h, count = acc.height_m()
    depression = acc._depression(h, count)[0]
    iou = (depression & acc.footprint).sum() / (depression | acc.footprint).sum()
    assert iou >= 0.7, iou  # the two agree ...
    assert depression.sum() * cfg.raster_m**2 > 1.12 * true_m2  # ... and the blur widens the depression
    if segment_iou is None:
        assert not m.extent_from_depth
        assert m.area_m2 == pytest.approx(true_m2, rel=0.06), m.area_m2 / true_m2
    else:
        assert m.extent_from_depth and m.area_m2 > 1.1 * true_m2, m.area_m2 / true_m2


def test_the_extents_inscribed_width_is_its_widest_disc():
    """The width a spall's depth is resolved by (`SweepConfig.min_resolved_patches`): a 10 x 3 cm
    ellipse is 3 cm wide, a 10 cm disc 10 cm, whatever their areas."""
    res = 0.002
    uv = np.stack(np.meshgrid(np.arange(-0.08, 0.08, res), np.arange(-0.08, 0.08, res)), axis=-1)
    ellipse = (uv[..., 0] / 0.05) ** 2 + (uv[..., 1] / 0.015) ** 2 < 1.0
    disc = np.hypot(uv[..., 0], uv[..., 1]) < 0.05
    assert inscribed_diameter_m(ellipse, res) == pytest.approx(0.03, abs=2 * res)
    assert inscribed_diameter_m(disc, res) == pytest.approx(0.10, abs=2 * res)
    edge = np.zeros((20, 20), bool)
    edge[:, :8] = True  # a band at the raster's border is as wide as it is (the border is not its edge)
    assert inscribed_diameter_m(edge, res) == pytest.approx(8 * res, abs=2 * res)
    assert inscribed_diameter_m(np.zeros((5, 5), bool), res) == 0.0


def test_a_segmented_cavity_reports_its_inscribed_width():
    plane = plane_of(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    g = np.arange(-0.06, 0.061, 0.01)
    cells = np.array([(x, y) for x in g for y in g if np.hypot(x, y) < RADIUS_M - 0.005])
    acc = ReliefAccumulator(plane, cells, 0.01, ReliefConfig(segment_grow_fraction=0.0))
    _layers(acc, 5, np.random.default_rng(0))
    m = acc.measure(segmented=True)
    # the cells' discs reach 0.6 cell past the outermost cell centres (4 cm from the centre)
    assert 0.08 <= m.inscribed_m <= 0.10
