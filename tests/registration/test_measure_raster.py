"""Skeleton length, outlines and plane fits used by the measurements."""

import cv2
import numpy as np
import pytest

from registration.config import MeasureConfig
from registration.measure import fit_plane
from registration.raster import PlaneFrame, outline, pruned_length_px, rasterize, skeleton_length_px, thin


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 45.0, 80.0])
def test_skeleton_length_of_a_thick_line(angle_deg):
    m = np.zeros((300, 300), np.uint8)
    a = np.radians(angle_deg)
    p0 = np.array([150 - 100 * np.cos(a), 150 - 100 * np.sin(a)])
    p1 = np.array([150 + 100 * np.cos(a), 150 + 100 * np.sin(a)])
    cv2.line(m, tuple(np.round(p0).astype(int)), tuple(np.round(p1).astype(int)), 1, 5)
    sk = thin(m)
    assert sk.sum() < m.sum() / 3
    assert skeleton_length_px(sk) == pytest.approx(200.0, rel=0.06)
    m2 = m.copy()
    cv2.line(m2, (150, 150), (150 + int(6 * np.sin(a)), 150 - int(6 * np.cos(a))), 1, 2)  # a short spur
    assert pruned_length_px(thin(m2), 8) == pytest.approx(200.0, rel=0.08)


def test_plane_fit_and_outline():
    rng = np.random.default_rng(0)
    n_true = np.array([1.0, 0.2, 0.1]) / np.linalg.norm([1.0, 0.2, 0.1])
    frame = PlaneFrame.from_plane(n_true, -2.0, np.zeros(3))
    uv = rng.uniform(-0.2, 0.2, (2000, 2))
    pts = frame.to_3d(uv) + rng.normal(0, 0.001, (2000, 1)) * n_true
    pts[:100] += 0.05 * n_true  # outliers
    n, d, rms = fit_plane(pts, MeasureConfig())
    assert abs(abs(n @ n_true) - 1) < 1e-4 and rms < 0.002
    assert np.median(np.abs(pts[100:] @ n + d)) < 0.002
    disc = uv[np.linalg.norm(uv, axis=1) < 0.1]
    ring = outline(rasterize(disc, 0.004, 0.01))
    r = np.linalg.norm(ring, axis=1)
    assert 0.095 < np.median(r) < 0.115


def test_a_plane_from_a_normal_of_any_length_is_the_same_plane():
    n = np.array([1.0, 0.2, 0.1]) / np.linalg.norm([1.0, 0.2, 0.1])
    unit = PlaneFrame.from_plane(n, -2.0, np.zeros(3))
    scaled = PlaneFrame.from_plane(3.0 * n, -6.0, np.zeros(3))
    assert np.allclose(scaled.normal, unit.normal) and scaled.offset == pytest.approx(unit.offset)
    assert np.allclose(scaled.origin, unit.origin) and abs(unit.height(unit.origin)) < 1e-12
