"""The VIO on the real EuRoC micro sequence (standing still for 4.7 s)."""

from __future__ import annotations

import numpy as np
import pytest

import vio
from flightlog import FlightLog, read_tum


@pytest.fixture(scope="module")
def micro_result(euroc_micro):
    log = FlightLog.open(euroc_micro)
    return log, vio.run(log)


def test_static_drift_within_targets(micro_result):
    log, result = micro_result
    assert len(result) > 0.8 * result.frames_in
    drift = vio.static_drift(result.trajectory(), log.groundtruth.trajectory)
    assert drift.duration_s > 4.0
    assert drift.position_m <= 0.02, drift
    assert drift.yaw_deg <= 0.5, drift
    # The four cam1 images the log lists but lacks are reported with their times.
    missing = [w for w in result.warnings if w.kind == "log_missing_image"]
    assert len(missing) == 4 and all(w.t_ns for w in missing)


def test_zero_velocity_updates_while_standing(micro_result):
    _, result = micro_result
    still = np.mean([e.still for e in result.estimates])
    assert still > 0.8, still
    assert np.linalg.norm(result.estimates[-1].v_imu_in_world) < 0.03


def test_covariance_outputs(micro_result, tmp_path):
    _, result = micro_result
    for e in result.estimates:
        for cov in (e.cov_pose, e.cov_pose_world):
            assert cov.shape == (6, 6)
            assert np.allclose(cov, cov.T)
            assert np.linalg.eigvalsh(cov).min() > 0
    rel = [e for e in result.estimates if e.cov_rel is not None]
    assert len(rel) == len(result) - 1  # every estimate after the first has its relative motion
    for prev, cur in zip(result.estimates[:-1], result.estimates[1:], strict=True):
        # T_prev_cur uses the previous pose as re-estimated at this frame: close to the reported one.
        T = np.linalg.inv(prev.T_world_imu) @ cur.T_world_imu
        assert np.allclose(T, cur.T_prev_cur, atol=1e-2)
        assert np.linalg.eigvalsh(cur.cov_rel).min() > 0
    paths = result.write(tmp_path / "traj.tum")
    traj = read_tum(paths["trajectory"])
    assert len(traj) == len(result)
    states = vio.load_states(paths["trajectory"])
    assert states["cov_pose"].shape == (len(result), 6, 6)
    assert np.isnan(states["cov_rel"][0]).all() and np.isfinite(states["cov_rel"][1:]).all()
    names = list(states["timing_names"])
    for k in ("frontend_ms", "propagation_ms", "update_ms", "total_ms"):
        assert k in names and np.all(states["timings_ms"][:, names.index(k)] >= 0)


def test_run_iter_streams_the_same_estimates(euroc_short):
    batch = vio.run(euroc_short)
    stream = list(vio.run_iter(euroc_short))
    assert [e.t_ns for e in stream] == [e.t_ns for e in batch.estimates]
    assert np.allclose(stream[-1].p_imu_in_world, batch.estimates[-1].p_imu_in_world)


def test_pose_nees_removes_the_gauge_and_measures_consistency():
    from scipy.spatial.transform import Rotation

    from flightlog import Trajectory
    from vio.estimate import VioEstimate, world_to_body_covariance

    rng = np.random.default_rng(0)
    n = 3000
    t = np.arange(n, dtype=np.int64) * 50_000_000
    R_true = Rotation.from_rotvec(rng.normal(0, 0.5, (n, 3)))
    p_true = rng.normal(0, 3, (n, 3))
    gt = Trajectory.from_rotations(t, p_true, R_true)
    # Estimates in a world yawed by 0.7 rad and shifted (the gauge), with errors drawn from their covariance.
    cov = np.diag([1e-4, 2e-4, 3e-4, 1e-4, 4e-4, 9e-4])
    Rg = Rotation.from_euler("z", 0.7)
    est = []
    for k in range(n):
        d = np.zeros(6) if k == 0 else rng.multivariate_normal(np.zeros(6), cov)
        R = Rotation.from_rotvec(-d[:3]) * Rg.inv() * R_true[k]
        p = Rg.inv().apply(p_true[k] - [1.0, 2.0, 3.0]) - d[3:]
        est.append(
            VioEstimate(
                int(t[k]),
                int(t[k]),
                R.as_matrix(),
                p,
                np.zeros(3),
                np.zeros(3),
                np.zeros(3),
                world_to_body_covariance(R.as_matrix(), cov),
                cov,
            )
        )
    c = vio.pose_nees(est, gt)
    assert 5.0 < c.median < 6.0 and 0.9 < c.in_band < 0.99  # chi2(6): median 5.35, 95 % in band
    for e in est:
        e.cov_pose_world = e.cov_pose_world / 4  # an overconfident filter
    assert vio.pose_nees(est, gt).median > 4 * 5.0
