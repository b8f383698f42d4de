"""LoopClosingSlam bookkeeping: VIO covariances chained between key frames, bad VIO input."""

from __future__ import annotations

import gtsam
import numpy as np

from flightlog import FlightLog, read_gray
from slam import LoopClosingSlam, SlamConfig, Vocabulary, stereo_rig
from slam.poses import compose_cov


def test_vio_relative_covariances_are_chained_between_key_frames(euroc_micro):
    log = FlightLog.open(euroc_micro)
    pairs = log.stereo_pairs()[:12]
    cfg = SlamConfig()
    cfg.drift.add_model_to_vio_covariance = False
    slam = LoopClosingSlam(stereo_rig(log), Vocabulary.default(), cfg)
    step = gtsam.Pose3(gtsam.Rot3.Yaw(0.01), np.array([0.2, 0.0, 0.0]))  # 0.2 m a frame
    cov_rel = np.diag([1e-6, 1e-6, 4e-6, 1e-4, 1e-4, 2e-4])
    P = gtsam.Pose3()
    expected_T, expected_cov = gtsam.Pose3(), np.zeros((6, 6))
    covs_at_keyframes = []
    for k, pair in enumerate(pairs):
        if k > 0:
            P = P.compose(step)
            expected_cov = compose_cov(expected_T, expected_cov, step, cov_rel)
            expected_T = expected_T.compose(step)
        n_before = len(slam.keyframes)
        slam.process(
            pair.t_ns,
            read_gray(pair.left),
            read_gray(pair.right),
            P.matrix(),
            step.matrix() if k else None,
            cov_rel if k else None,
        )
        if len(slam.keyframes) > n_before:
            covs_at_keyframes.append(expected_cov.copy())
            expected_T, expected_cov = gtsam.Pose3(), np.zeros((6, 6))
    assert len(slam.keyframes) >= 3  # 0.5 m apart: every third frame
    chain = slam.graph.chain
    for k in range(1, len(slam.keyframes)):
        _, cov = chain.relative(k - 1, k)
        assert np.allclose(cov, covs_at_keyframes[k], rtol=0.01, atol=1e-6)


def test_frames_without_vio_covariance_fall_back_to_the_drift_model(euroc_micro):
    log = FlightLog.open(euroc_micro)
    pairs = log.stereo_pairs()[:8]
    slam = LoopClosingSlam(stereo_rig(log), Vocabulary.default())
    P = gtsam.Pose3()
    nan = np.full((6, 6), np.nan)
    for pair in pairs:
        P = P.compose(gtsam.Pose3(gtsam.Rot3(), np.array([0.3, 0.0, 0.0])))
        out = slam.process(pair.t_ns, read_gray(pair.left), read_gray(pair.right), P, np.eye(4), nan)
        assert np.allclose(out.matrix(), P.matrix())  # no loop: the VIO pose comes back
    _, cov = slam.graph.chain.relative(0, 1)
    assert np.all(np.isfinite(cov)) and cov[3, 3] > 1e-4


def test_a_vio_reset_loosens_the_odometry_across_it(euroc_micro):
    log = FlightLog.open(euroc_micro)
    pairs = log.stereo_pairs()[:10]
    slam = LoopClosingSlam(stereo_rig(log), Vocabulary.default())
    P = gtsam.Pose3()
    for k, pair in enumerate(pairs):
        P = P.compose(gtsam.Pose3(gtsam.Rot3(), np.array([0.1, 0.0, 0.0])))
        if k == 5:
            P = P.compose(
                gtsam.Pose3(gtsam.Rot3.Yaw(0.05), np.array([0.2, -0.1, 0.0]))
            )  # a jump at the reset
        slam.process(pair.t_ns, read_gray(pair.left), read_gray(pair.right), P, reset=(k == 5))
    reasons = [kf.reason for kf in slam.keyframes]
    assert "reset" in reasons
    k = reasons.index("reset")
    _, cov = slam.graph.chain.relative(k - 1, k)
    assert cov[3, 3] >= 0.25 and cov[0, 0] >= 0.04
    _, cov_next = slam.graph.chain.relative(0, k - 1)
    assert cov_next[3, 3] < 0.1
