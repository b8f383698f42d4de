"""The pose graph on seeded synthetic inspection flights: drift removal, wrong loops, no revisit."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from slam.backend import PoseGraph
from slam.config import BackendConfig
from slam.metrics import ate_rmse_m
from slam.poses import trajectory_from_poses
from slam.synthetic import SyntheticFlightConfig, make_flight
from tests.slam.conftest import is_true, keyframe_truth, run_backend


def _ate(graph: PoseGraph, flight) -> float:
    est = trajectory_from_poses(flight.keyframe_t_ns, graph.optimized_poses())
    return ate_rmse_m(est, keyframe_truth(flight))


def _vio_ate(flight) -> float:
    from flightlog import Trajectory

    idx = flight.keyframe_index
    vio = Trajectory(flight.vio.t_ns[idx], flight.vio.p_world_body[idx], flight.vio.q_world_body[idx])
    return ate_rmse_m(vio, keyframe_truth(flight))


@pytest.fixture(scope="session")
def clean_pcm(flight):
    return run_backend(flight, flight.true_loops, BackendConfig(outlier_rejection="pcm"))


def test_loop_closure_halves_the_ate(flight, clean_pcm):
    vio_ate = _vio_ate(flight)
    assert vio_ate > 0.2  # the drift is real
    assert _ate(clean_pcm, flight) <= 0.5 * vio_ate
    assert len(clean_pcm.accepted_loops) >= 0.8 * len(flight.true_loops)


def test_wrong_loops_do_not_survive_pcm(flight, wrong, clean_pcm):
    loops = flight.true_loops + wrong
    assert len(wrong) >= 0.29 * len(loops)
    graph = run_backend(flight, loops, BackendConfig(outlier_rejection="pcm"))
    assert not [m for m in graph.accepted_loops if not is_true(m, flight)]
    assert _ate(graph, flight) <= 1.1 * _ate(clean_pcm, flight)


def test_the_wrong_loops_would_bend_a_plain_least_squares_map(flight, wrong, clean_pcm):
    """The injected loops matter: without any outlier handling they spoil the map."""
    cfg = BackendConfig(outlier_rejection="none", robust_kernel="none")
    graph = run_backend(flight, flight.true_loops + wrong, cfg)
    assert _ate(graph, flight) > 1.1 * _ate(clean_pcm, flight)


@pytest.mark.slow
def test_gnc_rejects_wrong_loops(flight, wrong):
    clean = run_backend(flight, flight.true_loops, BackendConfig(outlier_rejection="gnc"))
    graph = run_backend(flight, flight.true_loops + wrong, BackendConfig(outlier_rejection="gnc"))
    assert not [m for m in graph.accepted_loops if not is_true(m, flight)]
    assert _ate(graph, flight) <= 1.1 * _ate(clean, flight)
    assert _ate(clean, flight) <= 0.5 * _vio_ate(flight)


def test_no_revisit_leaves_the_vio_unchanged():
    flight = make_flight(SyntheticFlightConfig(seed=3), revisit=False)
    assert flight.true_loops == []
    graph = run_backend(flight, [], BackendConfig())
    vio = flight.vio.matrices()[flight.keyframe_index]
    opt = np.stack([p.matrix() for p in graph.optimized_poses()])
    assert np.abs(opt - vio).max() < 1e-6


def test_loop_to_unknown_keyframe_is_an_error(flight):
    graph = PoseGraph()
    graph.add_keyframe(0, gtsam.Pose3())
    loop = flight.true_loops[0]
    with pytest.raises(ValueError, match="key frame"):
        graph.add_loops([loop])


def test_g2o_export_reads_back(flight, clean_pcm, tmp_path):
    path = tmp_path / "graph.g2o"
    clean_pcm.write_g2o(path)
    graph, values = gtsam.readG2o(str(path), True)
    n_kf = len(flight.keyframe_index)
    assert values.size() == n_kf
    assert graph.size() == n_kf - 1 + len(clean_pcm.accepted_loops)
    p = values.atPose3(n_kf - 1).translation()
    assert np.allclose(p, clean_pcm.optimized_poses()[-1].translation(), atol=1e-6)
