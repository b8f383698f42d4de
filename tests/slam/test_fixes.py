"""Telemetry position fixes in the pose graph (slam/fixes.py) on synthetic inspection flights."""

from __future__ import annotations

import numpy as np
import pytest

from flightlog import FlightLog
from slam.backend import PoseGraph
from slam.config import BackendConfig, FixConfig
from slam.fixes import correlation_inflation, fix_sigmas_m, fuse_fixes, nearest_fixes, solve_with_fixes
from slam.metrics import ate_rmse_m
from slam.poses import trajectory_from_poses
from slam.synthetic import SyntheticFlightConfig, make_flight
from tests.slam.conftest import keyframe_truth, run_backend


def _gauss_markov(t_s: np.ndarray, sigma_m: float, tau_s: float, rng) -> np.ndarray:
    """(N, 3) first-order Gauss-Markov error: a receiver's slowly wandering position error."""
    out = np.zeros((len(t_s), 3))
    out[0] = rng.normal(0.0, sigma_m, 3)
    for k in range(1, len(t_s)):
        phi = np.exp(-(t_s[k] - t_s[k - 1]) / tau_s)
        out[k] = phi * out[k - 1] + np.sqrt(1 - phi * phi) * rng.normal(0.0, sigma_m, 3)
    return out


def _fixes(flight, sigma_m: float, tau_s: float, seed: int, rate_hz: float = 10.0):
    """Fixes of the true body position at rate_hz with a Gauss-Markov error (world = the VIO's
    start frame in the synthetic flights: T_world_vio is the identity)."""
    gt = flight.groundtruth
    t_ns = np.arange(gt.t_ns[0], gt.t_ns[-1], int(1e9 / rate_hz), dtype=np.int64)
    err = _gauss_markov((t_ns - t_ns[0]) * 1e-9, sigma_m, tau_s, np.random.default_rng(seed))
    return t_ns, gt.interpolate(t_ns).p_world_body + err, err


def _ate(graph: PoseGraph, flight) -> float:
    est = trajectory_from_poses(flight.keyframe_t_ns, graph.optimized_poses())
    return ate_rmse_m(est, keyframe_truth(flight))


def _identity(_traj):
    return np.eye(4)


@pytest.fixture(scope="module")
def no_revisit():
    return make_flight(SyntheticFlightConfig(seed=5, keyframe_spacing_m=0.7), revisit=False)


def test_rtk_grade_fixes_bound_the_drift_that_no_loop_corrects(no_revisit):
    flight = no_revisit
    graph = run_backend(flight, [], BackendConfig())
    vio_ate = _ate(graph, flight)
    assert vio_ate > 0.1  # the drift is real and nothing closes it
    t_ns, p, err = _fixes(flight, 0.03, 60.0, seed=1)
    rtk = fix_sigmas_m(np.full(len(t_ns), 6.0), FixConfig())
    report = solve_with_fixes(graph, flight.keyframe_t_ns, t_ns, p, rtk, _identity, FixConfig())
    assert report is not None and report.n_fixes >= 0.9 * len(flight.keyframe_t_ns)
    fused = _ate(graph, flight)
    assert fused <= 0.25 * vio_ate
    assert fused <= 2.0 * float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def test_a_wandering_plain_fix_weighed_as_rtk_would_spoil_the_map_so_only_rtk_is_used(flight):
    """Why a plain 3D fix is not used: its 0.4 m wandering error, weighed at RTK sigmas, drags a
    loop-closed map to it."""
    t_ns, p, _ = _fixes(flight, 0.4, 30.0, seed=2)
    loops_only = _ate(run_backend(flight, flight.true_loops, BackendConfig()), flight)
    graph = run_backend(flight, flight.true_loops, BackendConfig())
    keys, idx = nearest_fixes(flight.keyframe_t_ns, t_ns, 60_000_000)
    graph.optimise_with_fixes(keys, p[idx], np.array([0.03, 0.03, 0.05]), 1.345)
    assert _ate(graph, flight) > 2.0 * loops_only
    types = np.array([0, 1, 2, 3, 4, 5, 6, np.nan])
    sigma = fix_sigmas_m(types, FixConfig())
    assert np.isnan(sigma[:5]).all() and np.isnan(sigma[7]).all()
    assert sigma[5].tolist() == [0.3, 0.3, 0.5] and sigma[6].tolist() == [0.03, 0.03, 0.05]


def test_nan_fixes_are_dropped_and_too_few_change_nothing(no_revisit):
    flight = no_revisit
    graph = run_backend(flight, [], BackendConfig())
    before = np.stack([q.matrix() for q in graph.optimized_poses()])
    t_ns, p, _ = _fixes(flight, 0.03, 60.0, seed=3)
    p[:] = np.nan
    p[:50:10] = 0.0  # five finite fixes
    rtk = fix_sigmas_m(np.full(len(t_ns), 6.0), FixConfig())
    assert solve_with_fixes(graph, flight.keyframe_t_ns, t_ns, p, rtk, _identity, FixConfig()) is None
    after = np.stack([q.matrix() for q in graph.optimized_poses()])
    assert np.array_equal(before, after)


def test_a_key_frame_takes_the_nearest_fix_within_the_tolerance():
    kf = np.array([100, 250, 400, 1000], dtype=np.int64)
    fix = np.array([90, 240, 265, 700], dtype=np.int64)
    keys, idx = nearest_fixes(kf, fix, 20)
    assert keys.tolist() == [0, 1] and idx.tolist() == [0, 1]
    keys, idx = nearest_fixes(kf, fix, 300)
    assert keys.tolist() == [0, 1, 2, 3] and idx.tolist() == [0, 1, 2, 3]


def test_a_log_without_telemetry_is_left_to_the_loops(no_revisit, euroc_micro):
    """The real EuRoC log has no autopilot telemetry: no fix, the graph as it was."""
    graph = run_backend(no_revisit, [], BackendConfig())
    before = np.stack([q.matrix() for q in graph.optimized_poses()])
    assert fuse_fixes(graph, no_revisit.keyframe_t_ns, FlightLog.open(euroc_micro), FixConfig()) is None
    assert np.array_equal(before, np.stack([q.matrix() for q in graph.optimized_poses()]))


def test_fixes_within_a_correlation_time_count_as_one():
    t_4hz = np.arange(400) * 250_000_000  # 100 s of fixes at 4 Hz
    assert correlation_inflation(t_4hz, 4.0) == pytest.approx(4.0, rel=0.01)  # 16 fixes in 4 s
    assert correlation_inflation(t_4hz, 0.0) == 1.0  # independent
    assert correlation_inflation(np.arange(10) * 10_000_000_000, 4.0) == 1.0  # one per 10 s
    assert correlation_inflation(t_4hz[:1], 4.0) == 1.0
