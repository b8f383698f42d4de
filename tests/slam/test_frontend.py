"""Features, vocabulary, database, verification and key frames on real EuRoC images."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from flightlog import FlightLog, read_gray
from slam.config import FeatureConfig, VocabularyConfig
from slam.database import KeyframeDatabase
from slam.features import OrbExtractor, StereoFeatureExtractor
from slam.keyframes import KeyframeSelector
from slam.runner import stereo_rig, training_images
from slam.verification import PnpVerifier
from slam.vocabulary import Vocabulary, train_vocabulary


@pytest.fixture(scope="module")
def euroc(euroc_micro):
    log = FlightLog.open(euroc_micro)
    return log, stereo_rig(log), log.stereo_pairs()


@pytest.fixture(scope="module")
def stereo_features(euroc):
    _log, rig, pairs = euroc
    ex = StereoFeatureExtractor(rig)
    return {i: ex.extract(read_gray(pairs[i].left), read_gray(pairs[i].right)) for i in (0, 60)}


def test_stereo_points_lie_at_the_scene_depth(stereo_features):
    f = stereo_features[0]
    assert f.has_depth.sum() >= 100
    z = f.p_in_cam0[f.has_depth, 2]
    assert 0.5 < np.median(z) < 6.0  # V1_01 room seen from the start position


def test_pnp_verifies_the_same_place_with_its_true_relative_pose(euroc, stereo_features):
    log, rig, pairs = euroc
    res = PnpVerifier(rig).verify(0, stereo_features[0], 1, stereo_features[60])
    assert res.reason == "ok", res.reason
    m = res.measurement
    assert m.n_inliers >= 50
    gt = log.groundtruth.trajectory.interpolate(np.array([pairs[0].t_ns, pairs[60].t_ns])).matrices()
    D_true = gtsam.Pose3(gt[0]).between(gtsam.Pose3(gt[1]))
    err = gtsam.Pose3.Logmap(D_true.between(m.T_old_query))
    assert np.linalg.norm(err[3:]) < 0.01 and np.linalg.norm(err[:3]) < 0.004  # Vicon itself is ~1 mrad
    sig = np.sqrt(np.diag(m.covariance))
    assert np.all(sig > 0) and np.all(sig[:3] < 0.01) and np.all(sig[3:] < 0.02)
    assert np.all(np.linalg.eigvalsh(m.covariance) > 0)


def test_pnp_rejects_a_different_place(euroc, stereo_features):
    _, rig, _ = euroc
    rng = np.random.default_rng(0)
    other = StereoFeatureExtractor(rig).extract((rng.random((480, 752)) * 255).astype(np.uint8), None)
    res = PnpVerifier(rig).verify(0, stereo_features[0], 1, other)
    assert res.measurement is None


@pytest.fixture(scope="module")
def small_vocab(euroc_micro):
    orb = OrbExtractor(FeatureConfig(n_features=500))
    cfg = VocabularyConfig(n_words=200, max_descriptors=20_000)
    return train_vocabulary(training_images([euroc_micro], frame_step=10), lambda im: orb.detect(im)[1], cfg)


def test_vocabulary_round_trip_and_bad_files(small_vocab, tmp_path):
    assert 150 <= len(small_vocab) <= 200 and small_vocab.n_training_images >= 15
    path = tmp_path / "v.npz"
    small_vocab.save(path)
    back = Vocabulary.load(path)
    assert np.array_equal(back.words, small_vocab.words) and np.allclose(back.idf, small_vocab.idf)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match=r"bad\.npz"):
        Vocabulary.load(bad)
    np.savez(tmp_path / "other.npz", something=np.zeros(3))
    with pytest.raises(ValueError, match="missing field"):
        Vocabulary.load(tmp_path / "other.npz")


def test_default_vocabulary_ships_with_the_package():
    v = Vocabulary.default()
    assert len(v) >= 500 and v.sources


@pytest.mark.parametrize("which", ["small", "default"])
def test_database_ranks_the_same_place_first(euroc, small_vocab, shared_data, which):
    _, _, pairs = euroc
    vocab = small_vocab if which == "small" else Vocabulary.default()
    orb = OrbExtractor()
    db = KeyframeDatabase()
    others = sorted((shared_data / "opencv_stereo_chessboard").glob("left0*.jpg"))[:3]  # other real places
    for k, path in enumerate(others):
        db.add(k, vocab.transform(orb.detect(read_gray(path))[1]))
    db.add(3, vocab.transform(orb.detect(read_gray(pairs[0].left))[1]))
    query = vocab.transform(orb.detect(read_gray(pairs[80].left))[1])
    assert abs(query.weights.sum() - 1.0) < 1e-9
    ranked = db.query(query)
    assert ranked[0][0] == 3 and ranked[0][1] > 2 * ranked[1][1]
    assert db.query(query, exclude_from_id=3)[0][0] != 3
    with pytest.raises(ValueError):
        db.add(3, query)


def test_keyframes_by_distance_rotation_and_not_while_still(euroc):
    _, rig, pairs = euroc
    sel = KeyframeSelector(rig)
    orb = OrbExtractor()
    img = read_gray(pairs[0].left)
    px, desc = orb.detect(img)
    t0 = pairs[0].t_ns
    assert sel.motion_decision(t0, gtsam.Pose3()).reason == "first"
    sel.accept(t0, gtsam.Pose3(), px, desc)
    # still, same image: nothing triggers
    t = t0 + 500_000_000
    assert sel.motion_decision(t, gtsam.Pose3()) is None
    assert not sel.parallax_decision(gtsam.Pose3(), px, desc).is_keyframe
    # a pure rotation of the VIO does not count as parallax in an unchanged image... but as rotation
    R = gtsam.Pose3(gtsam.Rot3.Yaw(0.4), np.zeros(3))
    assert sel.motion_decision(t + 1, R).reason == "rotation"
    sel2 = KeyframeSelector(rig)
    sel2.motion_decision(t0, gtsam.Pose3())
    sel2.accept(t0, gtsam.Pose3(), px, desc)
    assert sel2.motion_decision(t, gtsam.Pose3(gtsam.Rot3(), np.array([0.6, 0, 0]))).reason == "distance"
    # features shifted in the image without VIO rotation: parallax
    shifted = np.roll(img, 40, axis=1)
    px2, desc2 = orb.detect(shifted)
    assert sel2.parallax_decision(gtsam.Pose3(), px2, desc2).is_keyframe
