"""Loop closing end to end on seeded simulated inspection flights (sim/ renders the pier).

The flight sweeps back and forth along a pier face in a slow vertical weave, so it passes the
same concrete again and again: the revisits of a layered scan. VIO-like drift is added to the
ground truth (a random walk per travelled metre, as slam.synthetic does) so the test isolates
loop closing from the VIO; `bench/slam.py` runs the real VIO as well. Rendering is kept cheap
(half resolution, 5 Hz, no depth or label images).
"""

from __future__ import annotations

import numpy as np
import pytest

from flightlog import FlightLog
from slam import SlamConfig, ate_rmse_m, run_log, write_outputs
from slam.poses import poses_from_trajectory, trajectory_from_poses
from slam.synthetic import SyntheticFlightConfig, add_vio_drift

pytestmark = pytest.mark.slow

HALF = 0.5


def record_sweep(out, seed: int, duration_s: float = 60.0, revisit: bool = True, rate_hz: float = 3.0):
    from sim.recording import FlightRecorder, RecorderConfig
    from sim.sensors.camera import PinholeRadtan, StereoConfig
    from sim.sensors.trajectory import ScriptedTrajectory
    from sim.world import BridgeWorld

    world = BridgeWorld()
    if revisit:  # back and forth along a pier face: every place is seen again a few seconds later
        face = next(f for f in world.faces if f.name == "pier1/+x")
        n = face.normal / np.linalg.norm(face.normal)
        centre = face.origin + 0.5 * face.size_u_m * face.e_u + 0.45 * face.size_v_m * face.e_v + 2.5 * n
        amp = 1.5 * np.abs(face.e_u) + 0.1 * np.abs(n) + np.array([0.0, 0.0, 0.8])
        period, phase = (6.0, 9.0, 11.0), (0.0, 0.5, 1.0)
    else:  # one pass along the abutment at ~1.2 m/s: nothing is seen again after 4 s
        face = next(f for f in world.faces if f.name == "abutment_west/+x")
        n = face.normal / np.linalg.norm(face.normal)
        centre = face.origin + 0.3 * face.e_u + 0.4 * face.size_v_m * face.e_v + 2.5 * n
        amp = 10.0 * np.abs(face.e_u) + np.array([0.0, 0.0, 0.0])
        period, phase = (52.0, 52.0, 52.0), (0.0, 0.0, 0.0)
        if np.any(face.e_u < -0.5):
            phase = (np.pi, np.pi, 0.0)  # sin runs negative: start at the other end moving along -e_u
    traj = ScriptedTrajectory(
        centre_m=tuple(centre),
        amplitude_m=tuple(amp),
        period_s=period,
        phase_rad=phase,
        yaw_rad=float(np.arctan2(-n[1], -n[0])),
        yaw_amplitude_rad=0.1,
        yaw_period_s=17.0 + seed,
    )
    d = StereoConfig()
    stereo = StereoConfig(
        resolution=(376, 240),
        rate_hz=rate_hz,
        cam0=PinholeRadtan(
            intrinsics=tuple(v * HALF for v in d.cam0.intrinsics), distortion=d.cam0.distortion
        ),
        cam1=PinholeRadtan(
            intrinsics=tuple(v * HALF for v in d.cam1.intrinsics), distortion=d.cam1.distortion
        ),
    )
    cfg = RecorderConfig(seed=seed, stereo=stereo, truth_cameras=(), render_threads=1)
    with FlightRecorder(world, out, cfg) as rec:
        traj.run(rec, duration_s, step_s=0.01)
    return FlightLog.open(out)


def drifting_vio(log: FlightLog, seed: int):
    t = np.array([p.t_ns for p in log.stereo_pairs()], dtype=np.int64)
    gt = log.groundtruth.trajectory.interpolate(t)
    cfg = SyntheticFlightConfig(drift_yaw_per_sqrt_m=0.006, drift_translation_per_sqrt_m=0.05)
    vio = trajectory_from_poses(t, add_vio_drift(poses_from_trajectory(gt), cfg, np.random.default_rng(seed)))
    return gt, vio


def slam_config() -> SlamConfig:
    """The defaults, adapted to the half-resolution camera and the short revisit period."""
    cfg = SlamConfig()
    cfg.features.fast_threshold = 5  # fewer, weaker corners at half resolution
    cfg.features.n_levels = 4
    cfg.recognition.min_separation_s = 4.0  # the sweep comes back every ~6 s
    cfg.recognition.min_separation_keyframes = 5
    return cfg


@pytest.fixture(scope="module", params=[11])
def revisit_flight(request, tmp_path_factory):
    log = record_sweep(tmp_path_factory.mktemp("sim") / "log", request.param)
    gt, vio = drifting_vio(log, request.param)
    result, slam = run_log(log, vio, cfg=slam_config())
    return log, gt, vio, result, slam


def test_loop_closure_halves_the_ate_of_a_revisiting_flight(revisit_flight, tmp_path):
    _log, gt, vio, result, slam = revisit_flight
    assert len(result.accepted) >= 3
    vio_ate = ate_rmse_m(vio, gt)
    assert vio_ate > 0.05
    assert ate_rmse_m(result.corrected, gt) <= 0.5 * vio_ate
    paths = write_outputs(result, slam, tmp_path / "traj_slam.tum")
    assert all(p.is_file() for p in paths.values())


def test_accepted_loops_join_places_that_are_really_close(revisit_flight):
    _, gt, _, result, _ = revisit_flight
    T = gt.interpolate(result.keyframe_t_ns).matrices()
    err = []
    for m in result.accepted:
        true_rel = np.linalg.inv(T[m.old_id]) @ T[m.query_id]
        err.append(np.linalg.norm(true_rel[:3, 3] - m.T_old_query.translation()))
    err = np.asarray(err)
    assert np.median(err) < 0.05
    assert np.mean(err < 0.1) >= 0.9  # a few loops a few decimetres off still pass PCM (see the report)


def test_wrong_loops_injected_as_verified_do_not_survive(revisit_flight):
    from slam.backend import PoseGraph
    from slam.synthetic import _plausible

    _, gt, _vio, result, slam = revisit_flight
    rng = np.random.default_rng(5)
    n_kf = len(result.keyframe_t_ns)
    good = list(result.confirmed)
    n_wrong = int(np.ceil(0.3 * len(good) / 0.7))
    wrong = []
    for _ in range(n_wrong):
        i = int(rng.integers(10, n_kf))
        j = int(rng.integers(0, i - 5))
        m0 = good[int(rng.integers(len(good)))]
        wrong.append(type(m0)(j, i, _plausible(rng), m0.covariance, m0.n_inliers, m0.inlier_ratio, 1.0))
    loops = sorted(good + wrong, key=lambda m: m.query_id)

    def run(loop_list):
        g = PoseGraph(slam.cfg.backend, slam.cfg.drift)
        by_q = {}
        for m in loop_list:
            by_q.setdefault(m.query_id, []).append(m)
        for k, P in enumerate(slam.graph.vio_poses):
            g.add_keyframe(int(result.keyframe_t_ns[k]), P)
            if k in by_q:
                g.add_loops(by_q[k])
        return g

    clean, dirty = run(good), run(loops)
    wrong_ids = {id(m) for m in wrong}
    assert not [m for m in dirty.accepted_loops if id(m) in wrong_ids]
    ref = gt.interpolate(result.keyframe_t_ns)
    ate_clean = ate_rmse_m(trajectory_from_poses(result.keyframe_t_ns, clean.optimized_poses()), ref)
    ate_dirty = ate_rmse_m(trajectory_from_poses(result.keyframe_t_ns, dirty.optimized_poses()), ref)
    assert ate_dirty <= 1.1 * ate_clean


def test_a_flight_without_revisit_is_left_unchanged(tmp_path):
    log = record_sweep(tmp_path / "log", seed=12, duration_s=6.0, revisit=False)
    _, vio = drifting_vio(log, 12)
    result, _ = run_log(log, vio, cfg=slam_config())
    assert len(result.keyframe_t_ns) >= 5
    assert result.accepted == []
    assert np.array_equal(result.corrected.p_world_body, vio.p_world_body)
    assert np.array_equal(result.corrected.q_world_body, vio.q_world_body)


def test_live_mode_corrects_the_vio_as_frames_arrive(revisit_flight):
    from types import SimpleNamespace

    from slam import live_iter

    log, gt, vio, result, _ = revisit_flight
    T = vio.matrices()
    estimates = [
        SimpleNamespace(t_ns=int(t), T_world_imu=T[k], T_prev_cur=None, cov_rel=None)
        for k, t in enumerate(vio.t_ns)
    ]
    out = list(live_iter(log, estimates, cfg=slam_config()))
    assert [t for t, _ in out] == vio.t_ns.tolist()
    live = np.stack([M for _, M in out])
    from flightlog import Trajectory

    live_traj = Trajectory.from_matrices(vio.t_ns, live)
    first_loop_t = min(result.keyframe_t_ns[m.query_id] for m in result.accepted)
    before = vio.t_ns < first_loop_t
    assert np.allclose(live[before], T[before], atol=1e-9)  # nothing to correct before the first loop
    assert ate_rmse_m(live_traj, gt) < ate_rmse_m(vio, gt)
