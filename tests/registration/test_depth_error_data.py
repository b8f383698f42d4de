"""The depth-error model's data: the exact synthetic renderer, the calibration frames, the
data set, and frames read from a flight log with ground-truth depth."""

from __future__ import annotations

import numpy as np
import pytest

from flightlog import FlightLog, FlightLogWriter, ImuCalibration
from registration.depth_error import (
    DepthErrorConfig,
    DepthErrorDataset,
    FlatTargetSweep,
    RigConfig,
    TargetPose,
    build_dataset,
    correct_depth,
    disparity_error_px,
    flat_target_frames,
    frames_from_log,
    nominal_rig,
    recess_frame,
)
from registration.depth_error.synthetic import TexturedRect, concrete_texture, render_view

SMALL = RigConfig(scale=0.5)


def test_renderer_depth_is_exact_for_a_tilted_plane():
    cam0, _ = nominal_rig(SMALL)
    rng = np.random.default_rng(0)
    normal = np.array([0.3, -0.2, -1.0])
    normal /= np.linalg.norm(normal)
    u = np.cross([0.0, 1.0, 0.0], normal)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    p0 = np.array([0.1, 0.0, 2.5])
    rect = TexturedRect(p0 - 6 * u - 6 * v, u, v, (12.0, 12.0), concrete_texture((600, 600), 0.02, rng))
    view = render_view([rect], cam0, np.eye(4), supersample=1)
    h, w = view.depth_m.shape
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    xy = cam0.undistort_normalized(np.stack([uu.ravel(), vv.ravel()], 1))
    rays = np.hstack([xy, np.ones((len(xy), 1))])
    z = (normal @ p0) / (rays @ normal)  # ray-plane intersection, rays have z = 1
    np.testing.assert_allclose(view.depth_m.ravel(), z, rtol=1e-5)
    assert 0.2 < view.albedo.mean() < 0.8 and view.albedo.std() > 0.02


def test_sweep_frames_cover_the_ranges():
    sweep = FlatTargetSweep(n_frames=4, seed=2, supersample=1, rig=SMALL, distance_m=(1.5, 3.0))
    frames = flat_target_frames(sweep)
    assert len(frames) == 4
    dist = sorted(f.truth["distance_m"] for f in frames)
    assert 1.5 <= dist[0] < 1.9 and 2.6 < dist[-1] <= 3.0  # Latin hypercube: one per quarter
    for f in frames:
        assert f.left.dtype == np.uint8 and f.left.shape == (240, 376)
        assert {"temperature_c", "exposure_gain"} <= set(f.scalars)
        hit = f.depth_true_m > 0
        assert hit.mean() > 0.6
        assert np.all(f.depth_true_m[hit] > 0.5)


def test_recess_frame_masks():
    sweep = FlatTargetSweep(supersample=1, rig=SMALL)
    rf = recess_frame(sweep, TargetPose(2.0, 0.0), recess_m=(0.4, 0.3, 0.05))
    floor = rf.frame.depth_true_m[rf.floor_mask]
    surface = rf.frame.depth_true_m[rf.surface_mask]
    assert rf.floor_mask.sum() > 500
    np.testing.assert_allclose(floor, 2.05, atol=1e-4)
    np.testing.assert_allclose(surface, 2.0, atol=1e-4)


def test_disparity_error_and_correction_are_consistent():
    rng = np.random.default_rng(0)
    z_true = rng.uniform(1, 6, 100)
    d_true = 50.0 / z_true
    d_meas = d_true + rng.normal(0, 0.3, 100)
    z_meas = 50.0 / d_meas
    err = disparity_error_px(d_meas, z_meas, z_true)
    np.testing.assert_allclose(err, d_meas - d_true, atol=1e-9)
    np.testing.assert_allclose(correct_depth(z_meas, d_meas, err, "disparity"), z_true, rtol=1e-9)
    np.testing.assert_allclose(correct_depth(z_meas, d_meas, z_meas - z_true, "depth"), z_true)


@pytest.fixture(scope="module")
def few_frames():
    return flat_target_frames(
        FlatTargetSweep(n_frames=3, seed=4, supersample=1, rig=SMALL, distance_m=(1.5, 3.0))
    )


def test_dataset_rows(few_frames, tmp_path):
    cfg = DepthErrorConfig(min_depth_m=0.8)
    ds = build_dataset(few_frames, cfg)
    assert ds.n_frames == 3 and len(ds) > 900
    assert "temperature_c" in ds.feature_names and "exposure_gain" not in ds.feature_names
    assert np.all(np.isfinite(ds.X))
    # Sampled pixels are inliers: their disparity error is below the gross-mismatch threshold.
    assert np.max(np.abs(ds.target("disparity"))) <= cfg.sampling.outlier_disparity_px + 1e-6
    assert np.median(np.abs(ds.depth_error_m) / ds.z_true_m) < 0.03
    ds.save(tmp_path / "ds.npz")
    back = DepthErrorDataset.load(tmp_path / "ds.npz")
    np.testing.assert_array_equal(back.X, ds.X)
    assert back.feature_names == ds.feature_names and back.n_measured == ds.n_measured
    with pytest.raises(ValueError, match="not a depth-error data set"):
        DepthErrorDataset.load(tmp_path / "missing.npz")


def test_frames_from_a_flight_log(few_frames, tmp_path):
    """A log with ground-truth depth (as sim/ writes it) feeds the model; a broken image is skipped."""
    root = tmp_path / "log"
    cams = {"cam0": few_frames[0].cam0, "cam1": few_frames[0].cam1}
    with FlightLogWriter(root, cams, ImuCalibration()) as w:
        for k, f in enumerate(few_frames):
            t = 1_000_000_000 + k * 50_000_000
            w.write_imu(t, np.zeros(3), np.array([0, 0, 9.81]))
            w.write_frame(t, {"cam0": f.left, "cam1": f.right}, depth_m={"cam0": f.depth_true_m})
    broken = sorted((root / "mav0" / "cam1" / "data").glob("*.png"))[1]
    broken.write_bytes(b"not a png")
    frames = list(frames_from_log(root))
    assert len(frames) == 2
    np.testing.assert_allclose(frames[0].depth_true_m, few_frames[0].depth_true_m, atol=1e-4)  # 0.2 mm steps
    ds = build_dataset(frames, DepthErrorConfig(min_depth_m=0.8))
    assert ds.n_frames == 2
    assert "temperature_c" not in ds.feature_names  # the log has no temperature


def test_log_without_depth_is_an_error(few_frames, tmp_path):
    from flightlog import LogError

    root = tmp_path / "log"
    cams = {"cam0": few_frames[0].cam0, "cam1": few_frames[0].cam1}
    with FlightLogWriter(root, cams, ImuCalibration()) as w:
        w.write_imu(1, np.zeros(3), np.zeros(3))
        w.write_frame(1, {"cam0": few_frames[0].left, "cam1": few_frames[0].right})
    with pytest.raises(LogError, match="no ground-truth depth"):
        list(frames_from_log(root))
    assert FlightLog.open(root).depth_stream("cam0") is None
