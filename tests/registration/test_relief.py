"""The relief of a segmented cavity from layers of heights that blur it (as correlation windows
and smoothing do): its cells keep the area, and its volume takes the depression just around them."""

import cv2
import numpy as np
import pytest

from registration.config import ReliefConfig
from registration.relief import ReliefAccumulator, plane_of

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
    cfg = ReliefConfig(volume_margin_m=margin_m)
    acc = ReliefAccumulator(plane, cells, 0.01, cfg)
    _layers(acc, 5, np.random.default_rng(0))
    # IoU 1.0: the blurred depression never matches the cells exactly, so the cells are the extent
    m = acc.measure(segment_iou=1.0)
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
