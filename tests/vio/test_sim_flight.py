"""The whole VIO (front end and filter) on a flight rendered by the simulator."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

import vio
from flightlog import FlightLog


@pytest.mark.slow
def test_vio_on_a_simulated_flight(sim_flight):
    log = FlightLog.open(sim_flight)
    gt = log.groundtruth.trajectory
    result = vio.run(log)
    assert result.warnings.count_kind("filter_reset") == 0, [str(w) for w in result.warnings]
    assert len(result) > 0.9 * result.frames_in - 10  # initialised after the 0.5 s still window
    err = vio.evaluate_trajectory(result.trajectory(), gt)
    assert err.distance_m > 2.0
    assert err.ape_rmse_pct < 1.0, err
    # Consistency: 6-dof pose NEES against the ground truth, after removing the gauge (yaw and
    # position of the first pose; its tilt error is a real error the covariance must cover).
    est = result.estimates
    T_gt = gt.interpolate(np.array([e.t_ns for e in est])).matrices()
    psi = Rotation.from_matrix(T_gt[0][:3, :3] @ est[0].R_world_imu.T).as_euler("ZYX")[0]
    Rz = Rotation.from_euler("z", psi).as_matrix()
    t0 = T_gt[0][:3, 3] - Rz @ est[0].p_imu_in_world
    nees = []
    for e, T in zip(est, T_gt, strict=True):
        dtheta = Rotation.from_matrix(Rz.T @ T[:3, :3] @ e.R_world_imu.T).as_rotvec()
        dp = Rz.T @ (T[:3, 3] - t0) - e.p_imu_in_world
        x = np.r_[dtheta, dp]
        nees.append(x @ np.linalg.solve(e.cov_pose_world, x))
    # Measured: median about 15 (2.5x the ideal 6: features tracked on rendered texture are not
    # the independent white noise the model assumes); the bound catches a filter that has lost it.
    assert np.median(nees) < chi2.ppf(0.999, 6), np.median(nees)
    # The still start was seen as still; the motion was not.
    t = (np.array([e.t_ns for e in est]) - gt.t_ns[0]) * 1e-9
    still = np.array([e.still for e in est])
    assert still[t < 1.4].mean() > 0.8 and still[t > 3.2].mean() < 0.05
