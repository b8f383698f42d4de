"""Stereo front end: RANSAC with the gyro prior, KLT tracking, stereo matching, bucketing, ids."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import vio
from flightlog import FlightLog, read_gray
from vio.camera import PinholeCamera, StereoRig
from vio.options import FrontEndOptions
from vio.ransac import two_point_ransac


def test_two_point_ransac_finds_outliers():
    rng = np.random.default_rng(0)
    n = 200
    p = rng.uniform([-3, -2, 3], [3, 2, 10], (n, 3))
    R = Rotation.from_rotvec([0.02, -0.05, 0.01]).as_matrix()
    t = np.array([0.2, 0.05, 0.1])
    q = p @ R.T + t
    xy0, xy1 = p[:, :2] / p[:, 2:], q[:, :2] / q[:, 2:]
    xy1 += rng.normal(0, 0.3 / 450, xy1.shape)
    bad = rng.choice(n, 40, replace=False)
    xy1[bad] += rng.uniform(0.02, 0.05, (40, 2)) * rng.choice([-1, 1], (40, 2))
    inl = two_point_ransac(xy0, xy1, R, 1.5 / 450, 60, rng)
    assert not inl[bad].any()
    good = np.setdiff1d(np.arange(n), bad)
    assert inl[good].mean() > 0.95
    # Pure rotation: every correct match agrees.
    xy1r = (p @ R.T)[:, :2] / (p @ R.T)[:, 2:]
    assert two_point_ransac(xy0, xy1r, R, 1.5 / 450, 60, rng).all()


@pytest.fixture(scope="module")
def euroc_frames(euroc_micro):
    log = FlightLog.open(euroc_micro)
    pairs = log.stereo_pairs()[:12]
    return log, [(p.t_ns, read_gray(p.left), read_gray(p.right)) for p in pairs]


def test_tracks_ids_stereo_and_bucketing_on_euroc(euroc_frames):
    log, frames = euroc_frames
    rig = vio.open_vio(log).rig
    o = FrontEndOptions()
    tracker = vio.StereoTracker(rig, o)
    prev = None
    for t, left, right in frames:
        fr = tracker.process(t, left, right)
        assert len(fr) <= o.max_features and len(set(fr.ids.tolist())) == len(fr)
        stereo = fr.stereo_mask
        assert stereo.mean() > 0.6, stereo.mean()
        epi = rig.epipolar_distance(fr.xy0[stereo], fr.xy1[stereo]) * rig.cam1.focal_px
        assert epi.max() < o.stereo_epipolar_px
        depth = rig.stereo_depth(fr.xy0[stereo], fr.xy1[stereo])
        assert np.median(depth) > 1.0 and np.median(depth) < 20.0  # a room a few metres deep
        if prev is not None:
            kept = np.intersect1d(prev.ids, fr.ids)
            assert len(kept) > 0.8 * len(prev) and fr.n_tracked == len(kept)
            assert fr.disparity_px < 1.5  # the vehicle stands still
        prev = fr
    # Grid bucketing: the first frame's corners are spread over the grid.
    first = vio.StereoTracker(rig, o).process(*frames[0])
    px = rig.cam0.distort(first.xy0)
    cell = (px[:, 1] * o.grid_rows // rig.cam0.height) * o.grid_cols + px[
        :, 0
    ] * o.grid_cols // rig.cam0.width
    counts = np.bincount(cell.astype(int), minlength=o.grid_rows * o.grid_cols)
    assert counts.max() <= int(np.ceil(o.max_features / (o.grid_rows * o.grid_cols)))
    assert (counts > 0).mean() > 0.7


def test_maximum_track_length(euroc_frames):
    log, frames = euroc_frames
    tracker = vio.StereoTracker(vio.open_vio(log).rig, FrontEndOptions(max_track_length=4))
    first_seen: dict[int, int] = {}
    for k, (t, left, right) in enumerate(frames):
        fr = tracker.process(t, left, right)
        for fid in fr.ids.tolist():
            first_seen.setdefault(fid, k)
            assert k - first_seen[fid] < 4
    assert len(first_seen) > 2 * FrontEndOptions().max_features


def test_gyro_prior_keeps_tracks_through_fast_rotation(euroc_frames):
    """Warp an image by a pure camera rotation of 6 degrees (about 50 px): with the rotation prior
    the tracks land where the homography says."""
    _, frames = euroc_frames
    img = frames[0][1]
    K = np.array([[458.0, 0, 376.0], [0, 458.0, 240.0], [0, 0, 1]])
    cam = PinholeCamera(K, np.zeros(4), 752, 480)
    T_c1_c0 = np.eye(4)
    T_c1_c0[0, 3] = -0.11
    rig = StereoRig(cam, cam, np.eye(4), T_c1_c0)
    R = Rotation.from_rotvec(np.radians([1.0, 6.0, 2.0])).as_matrix()  # cur <- prev, camera frame
    H = K @ R @ np.linalg.inv(K)
    warped = cv2.warpPerspective(img, H, (752, 480), flags=cv2.INTER_LINEAR)
    tracker = vio.StereoTracker(rig, FrontEndOptions())
    a = tracker.process(0, img, img)
    b = tracker.process(50_000_000, warped, warped, R)
    common, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    px_a = cam.distort(a.xy0[ia])
    expected = cv2.perspectiveTransform(px_a.reshape(-1, 1, 2), H).reshape(-1, 2)
    inside = cam.inside(expected, 20)
    err = np.linalg.norm(cam.distort(b.xy0[ib]) - expected, axis=1)
    assert inside.sum() > 0.5 * len(a)
    assert len(common) > 0.8 * inside.sum()
    assert np.median(err) < 0.4 and np.percentile(err, 90) < 1.0
    # Without the prior, KLT loses most of them.
    blind = vio.StereoTracker(rig, FrontEndOptions())
    blind.process(0, img, img)
    assert len(np.intersect1d(a.ids, blind.process(50_000_000, warped, warped).ids)) < 0.5 * len(common)
