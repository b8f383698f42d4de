"""Drift correction: T_error = P*_last P_last^-1 live, interpolated corrections in batch."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from flightlog import Trajectory
from slam.correction import LiveCorrector, correct_trajectory, keyframe_corrections
from slam.drift import OdometryChain
from slam.poses import compose_cov, poses_from_trajectory


def _traj(n=101):
    t = 1_000_000_000 + np.arange(n, dtype=np.int64) * 50_000_000
    p = np.stack([np.linspace(0, 10, n), np.sin(np.linspace(0, 3, n)), np.zeros(n)], axis=1)
    from scipy.spatial.transform import Rotation

    return Trajectory.from_rotations(t, p, Rotation.from_euler("z", np.linspace(0, 1.5, n)[:, None]))


def test_batch_correction_is_exact_at_key_frames_and_smooth_between():
    vio = _traj()
    kf = np.array([0, 50, 100])
    P = poses_from_trajectory(vio)
    opt = [
        P[0],
        gtsam.Pose3(gtsam.Rot3.Yaw(0.05), np.array([0.2, -0.1, 0.0])).compose(P[50]),
        gtsam.Pose3(gtsam.Rot3.Yaw(0.1), np.array([0.5, -0.3, 0.1])).compose(P[100]),
    ]
    C = keyframe_corrections([P[k] for k in kf], opt)
    out = correct_trajectory(vio, vio.t_ns[kf], C)
    M = out.matrices()
    for k, o in zip(kf, opt, strict=True):
        assert np.allclose(M[k], o.matrix(), atol=1e-9)
    step = np.linalg.norm(np.diff(out.p_world_body, axis=0), axis=1)
    assert step.max() < 2.5 * np.median(step)  # no jumps
    # halfway between key frames 0 and 1 the correction is about half
    mid = gtsam.Pose3(M[25]).compose(P[25].inverse())
    assert np.linalg.norm(mid.translation()) == pytest.approx(
        0.5 * np.linalg.norm(C[1].translation()), rel=0.1
    )


def test_identity_corrections_leave_the_trajectory_unchanged():
    vio = _traj()
    out = correct_trajectory(vio, vio.t_ns[[0, 40, 100]], [gtsam.Pose3()] * 3)
    assert np.allclose(out.matrices(), vio.matrices(), atol=1e-12)


def test_live_correction_applies_the_last_keyframe_error():
    P_last = gtsam.Pose3(gtsam.Rot3.Yaw(0.3), np.array([5.0, 1.0, 2.0]))
    P_opt = gtsam.Pose3(gtsam.Rot3.Yaw(0.25), np.array([4.8, 1.1, 2.0]))
    live = LiveCorrector()
    live.update(P_last, P_opt)
    assert np.allclose(live.correct(P_last).matrix(), P_opt.matrix())
    later = P_last.compose(gtsam.Pose3(gtsam.Rot3(), np.array([1.0, 0, 0])))
    assert np.allclose(
        live.correct(later).matrix(), P_opt.compose(gtsam.Pose3(gtsam.Rot3(), np.array([1.0, 0, 0]))).matrix()
    )


def test_mismatched_inputs_are_errors():
    vio = _traj()
    with pytest.raises(ValueError):
        correct_trajectory(vio, vio.t_ns[[0, 10]], [gtsam.Pose3()])
    with pytest.raises(ValueError):
        keyframe_corrections([gtsam.Pose3()], [])


def test_chain_covariance_between_any_two_keyframes_equals_explicit_compounding():
    rng = np.random.default_rng(0)
    chain = OdometryChain()
    poses, steps, covs = [gtsam.Pose3()], [], []
    chain.append(0, poses[0])
    for k in range(1, 30):
        step = gtsam.Pose3.Expmap(rng.normal(0, [0.05, 0.05, 0.2, 0.5, 0.3, 0.1]))
        A = rng.normal(size=(6, 6)) * 0.01
        cov = A @ A.T + np.eye(6) * 1e-4
        poses.append(poses[-1].compose(step))
        steps.append(step)
        covs.append(chain.append(k * 10**8, poses[-1], cov))
    j, i = 7, 23
    T, S = gtsam.Pose3(), np.zeros((6, 6))
    for k in range(j, i):
        S = compose_cov(T, S, steps[k], covs[k])
        T = T.compose(steps[k])
    D, cov = chain.relative(j, i)
    assert np.allclose(D.matrix(), T.matrix(), atol=1e-9)
    assert np.allclose(cov, S, rtol=1e-4, atol=1e-5)
