"""Stereo depth: rectification, SGBM with the left-right check, depth and points, on exact
synthetic pairs and on real EuRoC images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from flightlog import FlightLog, read_gray
from registration.depth_error.synthetic import Photometry, TexturedRect, concrete_texture, render_view
from registration.depth_error.targets import RigConfig, RigError, true_rig
from registration.stereo import (
    ConfidenceConfig,
    SgbmConfig,
    StereoConfig,
    StereoDepthEstimator,
    StereoRectifier,
)

# A rig with a visibly rotated right camera and strong distortion, used as its own calibration.
RIG = RigConfig(
    scale=0.5,
    error=RigError(
        yaw_rad=0.02, pitch_rad=0.01, yaw_per_deg_c_rad=0.0, baseline_scale=1.0, focal_scale=1.0, k1_delta=0.0
    ),
)


def _plane_scene(distance_m: float, tilt_rad: float, seed: int = 0):
    """A textured plane `distance_m` in front of cam0, turned by `tilt_rad` about the image y axis."""
    rng = np.random.default_rng(seed)
    R = cv2.Rodrigues(np.array([0.0, tilt_rad, 0.0]))[0]
    u, v = R[:, 0], R[:, 1]
    half = 3.0 * distance_m
    origin = np.array([0.0, 0.0, distance_m]) - half * u - half * v
    texel = distance_m / 229.0 / 2
    n = int(2 * half / texel)
    return [TexturedRect(origin, u, v, (2 * half, 2 * half), concrete_texture((n, n), texel, rng))], R[:, 2]


def _render(rects, cam0, cam1, seed=0):
    rng = np.random.default_rng(seed)
    left = render_view(rects, cam0, np.eye(4), supersample=1)
    right = render_view(rects, cam1, cam1.T_body_cam, supersample=1)
    photo = Photometry()
    return left, photo.apply(left.albedo, rng), photo.apply(right.albedo, rng)


@pytest.fixture(scope="module")
def rig():
    return true_rig(RIG, 20.0)


@pytest.fixture(scope="module")
def slanted(rig):
    rects, normal = _plane_scene(2.0, np.deg2rad(25))
    view, left, right = _render(rects, *rig)
    est = StereoDepthEstimator.for_min_depth(*rig, 1.0)
    return est, est.compute(left, right), view, normal


def test_rectification_aligns_rows(rig):
    rect = StereoRectifier.from_calibrations(*rig)
    p_in_cam0 = np.array([[0.3, -0.2, 2.0], [-0.4, 0.1, 3.5], [0.0, 0.0, 1.5]])
    px0 = rig[0].project(p_in_cam0)
    T = np.linalg.inv(rig[1].T_body_cam) @ rig[0].T_body_cam
    px1 = rig[1].project(p_in_cam0 @ T[:3, :3].T + T[:3, 3])
    r0 = cv2.undistortPoints(px0.reshape(-1, 1, 2), rig[0].K, rig[0].dist, R=rect.R_rect_left, P=rect.P_left)
    r1 = cv2.undistortPoints(
        px1.reshape(-1, 1, 2), rig[1].K, rig[1].dist, R=rect.R_rect_right, P=rect.P_right
    )
    np.testing.assert_allclose(r0[:, 0, 1], r1[:, 0, 1], atol=1e-6)
    disparity = r0[:, 0, 0] - r1[:, 0, 0]
    z_rect = (p_in_cam0 @ rect.R_rect_left.T)[:, 2]
    np.testing.assert_allclose(rect.f_px * rect.baseline_m / disparity, z_rect, rtol=1e-6)
    assert abs(rect.baseline_m - RIG.baseline_m) < 1e-9


def test_depth_of_a_slanted_plane(slanted):
    _est, depth, view, normal = slanted
    on_left = depth.on_left_image()
    known = view.depth_m > 0
    ok = on_left.valid & known
    assert ok.sum() > 0.5 * known.sum()
    rel = (on_left.depth_m[ok] - view.depth_m[ok]) / view.depth_m[ok]
    assert abs(np.median(rel)) < 0.01
    assert np.median(np.abs(rel)) < 0.02
    # The points lie on the plane n . p = n . (0, 0, 2) in the left camera frame.
    pts = on_left.p_in_left_m[ok].astype(np.float64)
    off_plane = pts @ normal - normal @ np.array([0.0, 0.0, 2.0])
    assert np.median(np.abs(off_plane)) < 0.02
    # And the rectified-grid point cloud is the same surface.
    cloud, gray = depth.points_in_left_m(min_confidence=0.2)
    assert len(cloud) == len(gray) > 1000
    assert np.median(np.abs(cloud @ normal - normal @ np.array([0.0, 0.0, 2.0]))) < 0.02


def test_image_edge_columns_are_matched_on_request(rig, slanted):
    """SGBM leaves an image's first min + num columns unmatched. Matching the right image over its
    full width keeps the left image's last columns through the left-right check; padding the left
    image matches its first columns; both about as well as the columns beside them."""
    _est, cropped, view, _normal = slanted
    left, right = _render(_plane_scene(2.0, np.deg2rad(25))[0], *rig)[1:]

    def depth(**sgbm):
        return StereoDepthEstimator.for_min_depth(*rig, 1.0, StereoConfig(sgbm=SgbmConfig(**sgbm))).compute(
            left, right
        )

    n = _est.cfg.sgbm.num_disparities_px
    known = view.depth_m > 0
    w = known.shape[1]

    def valid_share(d, band: slice) -> float:
        on_left = d.on_left_image()
        ok = (on_left.valid & known)[:, band]
        rel = (on_left.depth_m[:, band][ok] - view.depth_m[:, band][ok]) / view.depth_m[:, band][ok]
        assert not ok.any() or np.median(np.abs(rel)) < 0.025
        return ok.sum() / known[:, band].sum()

    right_band, left_band = slice(w - n, w), slice(n, 2 * n)
    full = depth(full_width_lr_check=True)
    assert valid_share(full, right_band) > valid_share(cropped, right_band) + 0.15
    assert valid_share(full, left_band) == valid_share(cropped, left_band)
    padded = depth(full_width_lr_check=True, match_left_edge=True)
    assert valid_share(padded, left_band) > valid_share(full, left_band) + 0.3


def test_confidence_follows_texture(rig):
    rects, _ = _plane_scene(2.0, 0.0, seed=1)
    rects[0].texture[:, : rects[0].texture.shape[1] // 2] = 0.5  # left half of the plane without texture
    _view, left, right = _render(rects, *rig, seed=1)
    depth = StereoDepthEstimator.for_min_depth(*rig, 1.0).compute(left, right).on_left_image()
    h, w = left.shape
    rows = slice(h // 4, 3 * h // 4)
    flat, textured = depth.confidence[rows, w // 8 : w // 3], depth.confidence[rows, 2 * w // 3 : 7 * w // 8]
    assert np.mean(textured) > 0.4
    assert np.mean(flat) < 0.3 * np.mean(textured)


def test_left_right_check_rejects_unmatched_pixels(rig):
    rng = np.random.default_rng(5)
    h, w = rig[0].height, rig[0].width
    left = cv2.GaussianBlur(rng.integers(0, 255, (h, w), dtype=np.uint8), (0, 0), 1.0)
    right = cv2.GaussianBlur(rng.integers(0, 255, (h, w), dtype=np.uint8), (0, 0), 1.0)  # unrelated
    no_check = StereoConfig(confidence=ConfidenceConfig(lr_check=False))
    loose = StereoDepthEstimator(*rig, no_check).compute(left, right)
    checked = StereoDepthEstimator(*rig).compute(left, right)
    assert checked.valid.mean() < 0.5 * loose.valid.mean()


def test_for_min_depth_covers_the_range(rig):
    est = StereoDepthEstimator.for_min_depth(*rig, 0.5)
    near, far = est.depth_range_m
    assert near <= 0.5 and est.cfg.sgbm.num_disparities_px % 16 == 0
    assert far > 10


def test_bad_inputs_are_rejected(rig):
    est = StereoDepthEstimator(*rig)
    with pytest.raises(ValueError, match="calibration says"):
        est.compute(np.zeros((10, 10), np.uint8), np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="to the right"):
        StereoRectifier.from_calibrations(rig[1], rig[0])


def test_real_euroc_depth_agrees_with_triangulated_features(euroc_micro: Path):
    """Dense SGBM depth on a real EuRoC pair against an independent sparse estimate: ORB
    matches between the raw images, triangulated with the same calibration."""
    log = FlightLog.open(euroc_micro)
    cam0, cam1 = log.camera("cam0"), log.camera("cam1")
    pair = log.stereo_pairs()[10]
    left, right = read_gray(pair.left), read_gray(pair.right)
    est = StereoDepthEstimator.for_min_depth(cam0, cam1, 0.8)
    depth = est.compute(left, right).on_left_image()
    assert depth.valid.mean() > 0.3

    orb = cv2.ORB_create(2000)
    k0, d0 = orb.detectAndCompute(left, None)
    k1, d1 = orb.detectAndCompute(right, None)
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(d0, d1)
    p0 = np.array([k0[m.queryIdx].pt for m in matches])
    p1 = np.array([k1[m.trainIdx].pt for m in matches])
    rect = est.rectifier
    r0 = cv2.undistortPoints(p0.reshape(-1, 1, 2), cam0.K, cam0.dist, R=rect.R_rect_left, P=rect.P_left)[:, 0]
    r1 = cv2.undistortPoints(p1.reshape(-1, 1, 2), cam1.K, cam1.dist, R=rect.R_rect_right, P=rect.P_right)[
        :, 0
    ]
    good = (np.abs(r0[:, 1] - r1[:, 1]) < 1.0) & (r0[:, 0] - r1[:, 0] > 2.0)  # epipolar-consistent matches
    assert good.sum() > 50
    x4 = cv2.triangulatePoints(rect.P_left, rect.P_right, r0[good].T, r1[good].T)
    p_rect = (x4[:3] / x4[3]).T
    z_sparse = (p_rect @ rect.R_left_rect.T)[:, 2]
    u, v = np.round(p0[good]).astype(int).T
    z_dense = depth.depth_m[v, u]
    both = np.isfinite(z_dense)
    assert both.sum() > 30
    rel = np.abs(z_dense[both] - z_sparse[both]) / z_sparse[both]
    assert np.median(rel) < 0.03
    assert np.mean(rel < 0.1) > 0.8
