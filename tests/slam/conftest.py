"""Helpers of the slam tests: run the back end over a synthetic inspection flight."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from slam.backend import PoseGraph
from slam.config import BackendConfig
from slam.synthetic import SyntheticFlight, SyntheticFlightConfig, make_flight, wrong_loops


def run_backend(flight: SyntheticFlight, loops, cfg: BackendConfig) -> PoseGraph:
    """Key frames with the flight's VIO poses, loops added when their query key frame arrives."""
    graph = PoseGraph(cfg)
    vio_kf = flight.vio.matrices()[flight.keyframe_index]
    by_query: dict[int, list] = {}
    for loop in loops:
        by_query.setdefault(loop.query_id, []).append(loop)
    for k, T in enumerate(vio_kf):
        graph.add_keyframe(int(flight.keyframe_t_ns[k]), gtsam.Pose3(T))
        if k in by_query:
            graph.add_loops(by_query[k])
    graph.flush()
    return graph


def keyframe_truth(flight: SyntheticFlight):
    from flightlog import Trajectory

    idx = flight.keyframe_index
    return Trajectory(
        flight.groundtruth.t_ns[idx],
        flight.groundtruth.p_world_body[idx],
        flight.groundtruth.q_world_body[idx],
    )


@pytest.fixture(scope="session", params=[0, 1], ids=["seed0", "seed1"])
def flight(request) -> SyntheticFlight:
    return make_flight(SyntheticFlightConfig(seed=request.param, keyframe_spacing_m=0.7))


@pytest.fixture(scope="session")
def wrong(flight) -> list:
    return wrong_loops(flight, 0.3, seed=100 + flight.cfg.seed)


def is_true(loop, flight: SyntheticFlight) -> bool:
    return (loop.old_id, loop.query_id) in {(m.old_id, m.query_id) for m in flight.true_loops}


__all__ = ["is_true", "keyframe_truth", "np", "run_backend"]
