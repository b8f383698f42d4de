"""The whole VIO (front end and filter) on a flight rendered by the simulator."""

from __future__ import annotations

import numpy as np
import pytest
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
    # The written trajectory is fixed-lag smoothed (each clone as it left the window): over 0.5 s
    # it is closer to the truth than the filter's estimates at each frame.
    short = vio.evaluate_trajectory(result.trajectory(), gt, rpe_delta=0.5, rpe_unit="s")
    live = vio.evaluate_trajectory(result.trajectory(smoothed=False), gt, rpe_delta=0.5, rpe_unit="s")
    assert short.rpe_trans_rmse_m < live.rpe_trans_rmse_m, (short, live)
    # Consistency: 6-dof pose NEES against the ground truth (gauge removed at the first pose).
    # Measured: median about 8 (ideal 6) at this half resolution; the bound catches a lost filter.
    nees = vio.pose_nees(result.estimates, gt)
    assert nees.median < chi2.ppf(0.99, 6), nees
    est = result.estimates
    # The still start was seen as still; the motion was not.
    t = (np.array([e.t_ns for e in est]) - gt.t_ns[0]) * 1e-9
    still = np.array([e.still for e in est])
    assert still[t < 1.4].mean() > 0.8 and still[t > 3.2].mean() < 0.05
