"""Sub-pixel crack width (registration/crackwidth.py) on synthetic images of cracks of known width,
rendered the way sim/world does (area coverage: a pixel darkens by the share of it the crack covers,
times the interior's darkening), blurred by the optics and noisy; against the binary estimate."""

import cv2
import numpy as np
import pytest

from flightlog import CameraCalibration
from registration.config import CrackWidthConfig
from registration.crackwidth import metres_per_px_along, view_widths
from registration.raster import PlaneFrame

F_PX = 500.0
RANGE_M = 1.0  # the plane faces the camera at 1 m: 2 mm per pixel


def _camera() -> CameraCalibration:
    return CameraCalibration(np.eye(4), (240, 200), (F_PX, F_PX, 120.0, 100.0))


def _crack_image(width_px: float, angle_rad: float, seed: int, interior: float = 0.12):
    """(image uint8, crack mask) of a straight crack through the centre; coverage by 8x supersampling."""
    rng = np.random.default_rng(seed)
    h, w, ss = 200, 240, 8
    y, x = np.mgrid[0 : h * ss, 0 : w * ss].astype(np.float64)
    x, y = (x + 0.5) / ss - 120.0, (y + 0.5) / ss - 100.0
    dist = np.abs(-np.sin(angle_rad) * x + np.cos(angle_rad) * y)
    cov = (dist <= width_px / 2).reshape(h, ss, w, ss).mean(axis=(1, 3))
    albedo = 170.0 + rng.normal(0.0, 6.0, (h, w))  # concrete texture
    albedo = cv2.GaussianBlur(albedo, (0, 0), 1.5)
    img = albedo * (1.0 - cov * (1.0 - interior))
    img = cv2.GaussianBlur(img, (0, 0), 0.6) + rng.normal(0.0, 1.5, (h, w))  # optics, sensor noise
    mask = cov > 0.05
    mask[:, :30] = mask[:, -30:] = False  # away from the borders
    return np.clip(img, 0, 255).astype(np.uint8), mask


def _widths_m(width_px, angle, seed, method="profile", interior=0.12):
    img, mask = _crack_image(width_px, angle, seed, interior)
    plane = PlaneFrame.from_plane(np.array([0.0, 0.0, -1.0]), RANGE_M, np.array([0.0, 0.0, RANGE_M]))
    cfg = CrackWidthConfig(method=method)
    return view_widths(img, mask, _camera(), np.eye(4), plane, cfg)


@pytest.mark.parametrize("width_px", [0.25, 0.5, 1.0, 2.0, 3.0])
def test_profile_width_is_sub_pixel_and_beats_the_binary_floor(width_px):
    true_m = width_px * RANGE_M / F_PX
    for seed, angle in enumerate((0.0, 0.35, 1.0)):
        prof = _widths_m(width_px, angle, seed)
        assert prof is not None and prof.method == "profile"
        # Interior darkening 0.88 against the prior 0.85: a few percent; noise at a quarter pixel.
        assert abs(prof.mean_m - true_m) <= 0.12 * true_m + 0.1 * RANGE_M / F_PX, (width_px, angle)
        binary = _widths_m(width_px, angle, seed, "binary")
        assert binary.method == "binary"
        if width_px < 1.0:
            # one-pixel floor of the binary estimate
            assert binary.mean_m >= 0.9 * RANGE_M / F_PX
            assert abs(prof.mean_m - true_m) < abs(binary.mean_m - true_m)


def test_lighter_interior_reads_narrower_unless_configured():
    """A crack whose inside is not dark (shallow, filled) reads narrower by its contrast ratio: the
    interior contrast is a prior of the method, raised only where a crack fills whole pixels."""
    true_m = 1.0 * RANGE_M / F_PX
    light = _widths_m(1.0, 0.2, 3, interior=0.5)
    assert light.mean_m < 0.75 * true_m
    img, mask = _crack_image(1.0, 0.2, 3, interior=0.5)
    plane = PlaneFrame.from_plane(np.array([0.0, 0.0, -1.0]), RANGE_M, np.array([0.0, 0.0, RANGE_M]))
    cfg = CrackWidthConfig(interior_contrast=0.5)
    tuned = view_widths(img, mask, _camera(), np.eye(4), plane, cfg)
    assert abs(tuned.mean_m - true_m) < 0.15 * true_m


def test_too_few_pixels_gives_none():
    img, mask = _crack_image(1.0, 0.0, 0)
    small = np.zeros_like(mask)
    small[100, 100:102] = True
    plane = PlaneFrame.from_plane(np.array([0.0, 0.0, -1.0]), RANGE_M, np.array([0.0, 0.0, RANGE_M]))
    assert view_widths(img, small, _camera(), np.eye(4), plane, CrackWidthConfig()) is None


def test_a_plane_seen_edge_on_gives_no_width_instead_of_metres():
    """A badly tilted plane (a few cells' fit) nearly contains the rays: a pixel would stretch to metres
    on it. Those samples are dropped, and a plane seen only edge-on gives no width at all."""
    img, mask = _crack_image(1.0, 0.3, 0)
    cam = _camera()
    facing = PlaneFrame.from_plane(np.array([0.0, 0.0, -1.0]), RANGE_M, np.array([0.0, 0.0, RANGE_M]))
    ok = view_widths(img, mask, cam, np.eye(4), facing, CrackWidthConfig())
    assert ok is not None and ok.max_m < 0.01
    # the plane x = 0.001 m through the optical axis: every ray of the image's centre columns grazes it
    edge_on = PlaneFrame.from_plane(np.array([1.0, 0.0, 0.0]), -0.001, np.array([0.001, 0.0, RANGE_M]))
    pts = np.array([[120.0, 100.0], [121.0, 60.0]])
    normals = np.array([[1.0, 0.0], [0.0, 1.0]])
    assert np.isnan(metres_per_px_along(cam, np.eye(4), edge_on, pts, normals)).all()
    for method in ("profile", "binary"):
        got = view_widths(img, mask, cam, np.eye(4), edge_on, CrackWidthConfig(method=method))
        assert got is None or got.max_m < 0.05
