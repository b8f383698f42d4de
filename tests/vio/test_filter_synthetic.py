"""The filter on synthetic scenarios with exact ground truth: accuracy, NEES consistency,
yaw unobservability (FEJ), zero-velocity updates with static initialisation, online calibration."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from vio import synthetic as sy
from vio.estimator import StereoMsckf
from vio.features import FrameFeatures
from vio.options import VioOptions
from vio.state import exp_so3


def _options(run: sy.SyntheticRun, **changes) -> VioOptions:
    o = VioOptions()
    o.msckf.pixel_sigma_px = run.config.pixel_sigma_px  # the filter knows the true noise
    o.imu.noise_inflation = 1.0
    for path, value in changes.items():
        section, key = path.split("__")
        setattr(getattr(o, section), key, value)
    return o


def _run_from_truth(run, options, rng=None, sigmas=sy.TRUTH_START_SIGMAS, rig=None):
    f = StereoMsckf(rig or run.rig, run.config.noise, options)
    imu0, P0 = sy.truth_start(run, rng, sigmas)
    f.initialize(imu0, P0)
    out = list(sy.feed(f, run, run.frames[1:]))
    return f, out


def test_filter_is_accurate_and_consistent():
    """Monte Carlo NEES of the 6-dof pose over 3 seeded runs stays in the 95% band, ATE < 0.3%."""
    runs = []
    for seed in range(3):
        run = sy.generate(sy.SyntheticConfig(duration_s=12.0, seed=seed, max_features=80))
        _, out = _run_from_truth(run, _options(run), np.random.default_rng(100 + seed))
        err = np.array([sy.pose_error(e, run.truth_frames, i) for e, i in out])
        nees = np.array(
            [x @ np.linalg.solve(e.cov_pose_world, x) for x, (e, _) in zip(err, out, strict=True)]
        )
        dist = np.sum(np.linalg.norm(np.diff(run.truth_frames.p_imu_in_world, axis=0), axis=1))
        ate = np.sqrt(np.mean(np.sum(err[:, 3:] ** 2, axis=1)))
        assert ate < 0.003 * dist, (seed, ate, dist)
        runs.append(nees)
    nees = np.mean(runs, axis=0)
    m = len(runs)
    lo, hi = chi2.ppf(0.025, 6 * m) / m, chi2.ppf(0.975, 6 * m) / m
    inside = np.mean((nees > lo) & (nees < hi))
    assert inside > 0.8, (inside, nees.mean())
    assert 0.5 * 6 < nees.mean() < 1.5 * 6


@pytest.mark.parametrize("fej", [True, False])
def test_yaw_stays_unobservable_with_fej(fej: bool):
    """A 0.5 rad yaw prior: with FEJ the filter keeps it, without FEJ it invents yaw information."""
    run = sy.generate(sy.SyntheticConfig(duration_s=6.0, seed=3, max_features=60))
    sig = list(sy.TRUTH_START_SIGMAS)
    sig[2], sig[3] = 0.5, 1.0
    _, out = _run_from_truth(run, _options(run, propagation__first_estimate_jacobians=fej), None, sig)
    yaw_sigma = np.array([e.sigma_yaw_rad for e, _ in out])
    pos_sigma = np.array([e.sigma_position_m for e, _ in out])
    if fej:
        assert yaw_sigma.min() > 0.8 * 0.5, yaw_sigma.min()
        yaw_err = np.array([sy.pose_error(e, run.truth_frames, i)[2] for e, i in out])
        assert np.all(np.abs(yaw_err) < 3 * yaw_sigma)
    else:
        assert yaw_sigma[-1] < 0.2 * 0.5, yaw_sigma[-1]
    assert pos_sigma.min() > 0.9  # global position stays unobservable either way


def test_static_init_and_zero_velocity_updates():
    """Still start and end: static initialisation, ZUPT only while still, no drift while still."""
    cfg = sy.SyntheticConfig(
        duration_s=12.0, still_start_s=3.0, still_end_s=3.0, seed=5, pixel_sigma_px=0.2, max_features=80
    )
    run = sy.generate(cfg)
    f = StereoMsckf(run.rig, cfg.noise, _options(run))
    out = list(sy.feed(f, run))
    assert out, [str(w) for w in f.warnings]
    tr = run.truth_frames
    first, i0 = out[0]
    assert first.reset and i0 == 10  # initialised once 0.5 s of still IMU was available
    tilt = Rotation.from_matrix(tr.R_world_imu[i0] @ first.R_world_imu.T).as_rotvec()
    assert np.linalg.norm(tilt[:2]) < np.radians(0.5)  # roll/pitch from gravity (biased by b_a)
    assert np.linalg.norm(first.gyro_bias_rad_s - tr.gyro_bias_rad_s[i0]) < 2e-3
    t_s = (tr.t_ns - tr.t_ns[0]) * 1e-9
    still_truth = (t_s < cfg.still_start_s - 0.05) | (t_s > cfg.duration_s - cfg.still_end_s + 0.05)
    moving_truth = (t_s > cfg.still_start_s + 0.3) & (t_s < cfg.duration_s - cfg.still_end_s - 0.3)
    flags = {i: e.still for e, i in out}
    still_hit = np.mean([flags[i] for i in flags if still_truth[i]])
    moving_hit = np.mean([flags[i] for i in flags if moving_truth[i]])
    assert still_hit > 0.9, still_hit
    assert moving_hit < 0.02, moving_hit
    # No drift over the final still period, and the velocity is pinned to zero.
    end = [(e, i) for e, i in out if t_s[i] > cfg.duration_s - cfg.still_end_s + 0.5]
    drift = np.linalg.norm(end[-1][0].p_imu_in_world - end[0][0].p_imu_in_world)
    assert drift < 5e-3, drift  # MSCKF corrections move it within its sigma (~5 mm), no drift
    assert np.linalg.norm(end[-1][0].v_imu_in_world) < 0.01
    # While still, the window keeps one clone per still_keyframe_interval_s (plus the newest).
    still_t = np.array([c.t_ns for c in f.state.clones if c.still])
    interval_ns = f.options.zupt.still_keyframe_interval_s * 1e9
    assert 2 <= len(still_t) <= cfg.still_end_s * 1e9 / interval_ns + 2
    assert np.all(np.diff(still_t)[:-1] >= interval_ns - 1)


def test_online_extrinsic_calibration_converges():
    run = sy.generate(sy.SyntheticConfig(duration_s=10.0, seed=4, max_features=80))
    rig = copy.deepcopy(run.rig)
    dtheta, dp = np.radians([0.8, -0.5, 0.6]), np.array([0.015, -0.01, 0.02])
    rig.T_imu_cam0[:3, :3] = exp_so3(dtheta) @ rig.T_imu_cam0[:3, :3]
    rig.T_imu_cam0[:3, 3] += dp
    o = _options(
        run,
        calibration__estimate_extrinsics=True,
        calibration__extrinsic_rotation_sigma_rad=0.02,
        calibration__extrinsic_translation_sigma_m=0.03,
    )
    f, out = _run_from_truth(run, o, rig=rig)
    T_est, T_true = out[-1][0].T_imu_cam0, run.rig.T_imu_cam0
    rot_err = Rotation.from_matrix(T_true[:3, :3] @ T_est[:3, :3].T).magnitude()
    assert rot_err < 0.2 * np.linalg.norm(dtheta), np.degrees(rot_err)
    pos_err = np.linalg.norm(T_true[:3, 3] - T_est[:3, 3])
    assert pos_err < 0.7 * np.linalg.norm(dp), pos_err
    sig = np.sqrt(np.diag(f.state.P[15:21, 15:21]))
    assert np.all(np.abs(T_true[:3, 3] - T_est[:3, 3]) < 3 * sig[3:] + 1e-3)


def test_online_time_offset_converges():
    run = sy.generate(sy.SyntheticConfig(duration_s=8.0, seed=6, max_features=80))
    td = 0.008  # camera stamps 8 ms early: t_imu = t_cam + td
    shifted = [
        FrameFeatures(fr.t_ns - int(td * 1e9), fr.ids, fr.xy0, fr.xy1, fr.disparity_px, fr.n_tracked)
        for fr in run.frames
    ]
    o = _options(run, calibration__estimate_time_offset=True, calibration__time_offset_sigma_s=0.01)
    f = StereoMsckf(run.rig, run.config.noise, o)
    imu0, P0 = sy.truth_start(run)
    f.initialize(imu0, P0)  # at the true time of frame 0 (= its camera stamp + td)
    imu, k = run.imu, 0
    for fr in shifted[1:]:
        while k < len(imu) and imu.t_ns[k] <= fr.t_ns + 30_000_000:
            f.feed_imu(int(imu.t_ns[k]), imu.gyro_rad_s[k], imu.accel_m_s2[k])
            k += 1
        f.feed_frame(fr)
    assert abs(f.state.time_offset_s - td) < 1e-3, f.state.time_offset_s
