"""MSCKF measurement model: triangulation, Jacobians, null space, update forms."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vio import synthetic as sy
from vio.ekf import compress, ekf_update, information_update
from vio.features import FeatureTrack
from vio.options import MsckfOptions
from vio.state import IMU_DIM, State, exp_so3
from vio.triangulation import Views, triangulate
from vio.updater_msckf import MsckfUpdater, _left_nullspace_project


def _window(n_clones: int = 6, seed: int = 0):
    """A state whose clones are the true poses of the first frames of a synthetic run."""
    run = sy.generate(sy.SyntheticConfig(duration_s=3.0, seed=seed, n_landmarks=2000))
    imu, P0 = sy.truth_start(run)
    T = run.rig.T_imu_cam0
    state = State(imu, P0, T[:3, :3], T[:3, 3], estimate_extrinsics=True, P_extrinsics=np.eye(6) * 1e-4)
    tr = run.truth_frames
    step = 4
    for k in range(n_clones):
        i = k * step
        state.imu.R_world_imu, state.imu.p_imu_in_world = tr.R_world_imu[i], tr.p_imu_in_world[i]
        state.imu_fej = state.imu.copy()  # as after a propagation
        state.augment_clone(int(tr.t_ns[i]), np.zeros(3))
    # Tracks of the landmarks seen in all those frames (noise-free measurements).
    frames = [run.frames[k * step] for k in range(n_clones)]
    common = set(frames[0].ids.tolist())
    for f in frames[1:]:
        common &= set(f.ids.tolist())
    tracks = []
    for fid in sorted(common)[:30]:
        tr_ = FeatureTrack(fid)
        for f in frames:
            j = int(np.where(f.ids == fid)[0][0])
            tr_.t_ns.append(f.t_ns)
            tr_.xy0.append(f.xy0[j])
            tr_.xy1.append(f.xy1[j])
        tracks.append(tr_)
    return run, state, tracks


def test_triangulation_recovers_points():
    rng = np.random.default_rng(1)
    F, V = 50, 6
    p_true = rng.uniform([-2, -2, 3], [2, 2, 12], (F, 3))
    R = Rotation.from_rotvec(rng.normal(0, 0.1, (F, V, 3)).reshape(-1, 3)).as_matrix().reshape(F, V, 3, 3)
    p_cam = rng.normal(0, 0.3, (F, V, 3))
    pc = np.einsum("fvji,fvj->fvi", R, p_true[:, None, :] - p_cam)
    xy = pc[..., :2] / pc[..., 2:3]
    mask = np.ones((F, V), bool)
    mask[:10, 4:] = False  # some features seen in fewer views
    res = triangulate(Views(R, p_cam, xy + rng.normal(0, 1e-9, xy.shape), mask, np.full((F, V), 1e-3)))
    assert res.valid.all()
    assert np.max(np.linalg.norm(res.p_feat_in_world - p_true, axis=1)) < 1e-5
    # A point behind the cameras is rejected.
    xy_bad = xy.copy()
    xy_bad[0] = -xy[0]
    res = triangulate(Views(R, p_cam, xy_bad, mask, np.full((F, V), 1e-3)))
    assert not res.valid[0]


def test_measurement_jacobians_match_finite_differences():
    run, state, tracks = _window(4)
    up = MsckfUpdater(MsckfOptions(), run.rig)
    obs, _ = up._collect(state, tracks[:5])
    p_feat, valid, _ = up._triangulate(state, obs)
    assert valid.all()
    r0, J_pose, J_f, J_ext = up.measurement_jacobians(state, obs, p_feat)
    eps = 1e-6
    for j in range(len(state.clones)):
        c = state.clones[j]
        sel = obs.clone == j
        for k in range(6):
            R0, p0 = c.R_world_imu.copy(), c.p_imu_in_world.copy()
            d = np.zeros(6)
            d[k] = eps
            c.R_world_imu, c.p_imu_in_world = exp_so3(d[:3]) @ R0, p0 + d[3:]
            r1 = up.measurement_jacobians(state, obs, p_feat)[0]
            c.R_world_imu, c.p_imu_in_world = R0, p0
            numeric = (r0 - r1)[sel] / eps
            assert np.allclose(numeric, J_pose[sel, :, k], rtol=1e-4, atol=1e-3)
    for k in range(6):
        R0, p0 = state.R_imu_cam0.copy(), state.p_cam0_in_imu.copy()
        d = np.zeros(6)
        d[k] = eps
        state.R_imu_cam0, state.p_cam0_in_imu = exp_so3(d[:3]) @ R0, p0 + d[3:]
        r1 = up.measurement_jacobians(state, obs, p_feat)[0]
        state.R_imu_cam0, state.p_cam0_in_imu = R0, p0
        assert np.allclose((r0 - r1) / eps, J_ext[:, :, k], rtol=1e-4, atol=1e-3)
    for k in range(3):
        pf = p_feat.copy()
        pf[:, k] += eps
        r1 = up.measurement_jacobians(state, obs, pf)[0]
        assert np.allclose((r0 - r1) / eps, J_f[:, :, k], rtol=1e-4, atol=1e-3)


def test_fej_jacobians_annihilate_yaw_and_translation():
    run, state, tracks = _window(5)
    # Updates moved the clones after they were taken; the first estimates stay.
    rng = np.random.default_rng(3)
    for c in state.clones:
        c.R_world_imu = exp_so3(rng.normal(0, 0.01, 3)) @ c.R_world_imu
        c.p_imu_in_world = c.p_imu_in_world + rng.normal(0, 0.03, 3)
    up = MsckfUpdater(MsckfOptions(), run.rig)
    obs, _ = up._collect(state, tracks)
    p_feat, _, _ = up._triangulate(state, obs)  # the null space holds at any feature position
    _, J_pose, J_f, _ = up.measurement_jacobians(state, obs, p_feat)
    g = np.array([0.0, 0.0, 1.0])
    p_fej = np.stack([c.p_imu_in_world_fej for c in state.clones])[obs.clone]
    pf = p_feat[obs.feat]
    yaw = np.einsum("vij,vj->vi", J_pose, np.hstack([np.tile(g, (len(pf), 1)), -np.cross(p_fej, g)]))
    yaw += np.einsum("vij,vj->vi", J_f, -np.cross(pf, g))
    scale = np.abs(J_pose).max()
    assert np.abs(yaw).max() < 1e-9 * scale
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        trans = J_pose[:, :, 3 + k] + J_f @ e
        assert np.abs(trans).max() < 1e-9 * scale


def test_left_nullspace_projection_matches_qr():
    rng = np.random.default_rng(2)
    G, n, D = 4, 12, 20
    Hf = rng.normal(size=(G, n, 3))
    A = rng.normal(size=(G, n, D))
    out = _left_nullspace_project(Hf.copy(), A.copy())
    for g in range(G):
        Q, _ = np.linalg.qr(Hf[g], mode="complete")
        ref = Q[:, 3:].T @ A[g]
        # Equal Gram matrices: the same rows up to an orthogonal change of basis of the null space.
        assert np.allclose(out[g].T @ out[g], ref.T @ ref)


def test_information_update_equals_qr_compressed_update():
    rng = np.random.default_rng(4)
    D, N = 30, 200
    A = rng.normal(size=(D, D))
    P = A @ A.T / D + np.eye(D) * 1e-3
    H = rng.normal(size=(N, D))
    r = rng.normal(size=N)
    imu = sy.truth_start(sy.generate(sy.SyntheticConfig(duration_s=0.5, n_landmarks=10)))[0]

    def fresh():
        s = State(imu.copy(), np.eye(IMU_DIM), np.eye(3), np.zeros(3))
        s.P = P.copy()
        s.clones = []
        return s

    s1, s2 = fresh(), fresh()
    Hc, rc = compress(H, r)
    dx1 = ekf_update(s1, Hc, rc, 1.0)
    dx2 = information_update(s2, H.T @ H, H.T @ r)
    assert np.allclose(dx1, dx2, rtol=1e-6, atol=1e-9)
    assert np.allclose(s1.P, s2.P, rtol=1e-5, atol=1e-9)


def test_zupt_measurement_leaves_yaw_unobservable():
    """The still measurement (gyro, accel and v = 0 in the IMU frame) has the yaw direction in its
    null space even when the estimate is creeping (v != 0), so a ZUPT never invents heading."""
    from vio.imu_buffer import ImuSamples
    from vio.propagator import ImuNoise
    from vio.updater_zupt import still_measurement

    rng = np.random.default_rng(5)
    run = sy.generate(sy.SyntheticConfig(duration_s=0.5, n_landmarks=10))
    imu, P0 = sy.truth_start(run)
    imu.R_world_imu = exp_so3(rng.normal(0, 1, 3)) @ imu.R_world_imu
    imu.v_imu_in_world = np.array([0.04, -0.03, 0.01])
    state = State(imu, P0, np.eye(3), np.zeros(3))
    samples = ImuSamples(np.arange(10) * 5_000_000, rng.normal(0, 0.01, (10, 3)), rng.normal(0, 0.1, (10, 3)))
    m = still_measurement(
        state,
        samples,
        ImuNoise(1e-4, 1e-5, 1e-3, 1e-3),
        9.81,
        imu_noise_inflation=1.0,
        velocity_sigma_m_s=0.01,
    )
    g = np.array([0.0, 0.0, 1.0])
    N = np.zeros(IMU_DIM)
    N[0:3] = g
    N[3:6] = -np.cross(state.imu_fej.p_imu_in_world, g)
    N[6:9] = -np.cross(state.imu_fej.v_imu_in_world, g)
    assert np.abs(m.H @ N).max() < 1e-12
    assert np.abs(m.H[6:9, 6:9] @ state.imu.v_imu_in_world).max() > 0.01  # it does see the velocity
