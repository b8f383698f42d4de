"""IMU propagation: RK4 accuracy, noise discretisation against van Loan, FEJ null space, input checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vio import synthetic as sy
from vio.camera import skew
from vio.imu_buffer import ImuBuffer, ImuSamples
from vio.options import PropagationOptions
from vio.propagator import ImuNoise, Propagator
from vio.state import IMU_DIM, POS, TH, VEL, State
from vio.warnings import VioWarnings

G = 9.81


def _state_at(run: sy.SyntheticRun, i: int) -> State:
    imu, P0 = sy.truth_start(run)
    tr = run.truth_imu
    imu.t_ns = int(tr.t_ns[i])
    imu.R_world_imu, imu.p_imu_in_world, imu.v_imu_in_world = (
        tr.R_world_imu[i],
        tr.p_imu_in_world[i],
        tr.v_imu_in_world[i],
    )
    imu.gyro_bias_rad_s, imu.accel_bias_m_s2 = tr.gyro_bias_rad_s[i], tr.accel_bias_m_s2[i]
    return State(imu, P0, np.eye(3), np.zeros(3))


def _noiseless_run(duration_s: float = 3.0) -> sy.SyntheticRun:
    cfg = sy.SyntheticConfig(
        duration_s=duration_s, noise=ImuNoise(1e-12, 1e-12, 1e-12, 1e-12), n_landmarks=10
    )
    return sy.generate(cfg)


def test_rk4_integration_follows_the_true_motion():
    run = _noiseless_run(3.0)
    state = _state_at(run, 0)
    prop = Propagator(run.config.noise, PropagationOptions(), G)
    t_end = int(run.truth_imu.t_ns[-1])
    # Frame-to-frame steps, as the filter does, with the end point between IMU samples.
    for t in np.linspace(state.imu.t_ns, t_end, 61).astype(np.int64)[1:]:
        prop.propagate(state, run.imu, int(t))
    tr = run.truth_imu
    dp = np.linalg.norm(state.imu.p_imu_in_world - tr.p_imu_in_world[-1])
    dtheta = Rotation.from_matrix(tr.R_world_imu[-1] @ state.imu.R_world_imu.T).magnitude()
    assert dp < 2e-3, dp  # 3 s of flight at up to ~3 m/s with 200 Hz samples
    assert dtheta < 1e-4, dtheta
    assert np.linalg.norm(state.imu.v_imu_in_world - tr.v_imu_in_world[-1]) < 2e-3


def test_closed_form_noise_matches_van_loan():
    run = sy.generate(sy.SyntheticConfig(duration_s=1.0, n_landmarks=10))
    out = {}
    for method in ("closed_form", "van_loan"):
        state = _state_at(run, 0)
        state.P[:] = 0.0
        prop = Propagator(run.config.noise, PropagationOptions(discretisation=method), G)
        res = prop.propagate(state, run.imu, int(run.truth_imu.t_ns[0] + 50_000_000))
        out[method] = res.Q
    a, b = out["closed_form"], out["van_loan"]
    for blk in (TH, POS, VEL, slice(9, 12), slice(12, 15)):
        rel = np.linalg.norm(a[blk, blk] - b[blk, blk]) / np.linalg.norm(b[blk, blk])
        assert rel < 0.05, (blk, rel)
    assert np.allclose(a, a.T)
    assert np.all(np.linalg.eigvalsh(a) > -1e-18)


def _nullspace(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The four unobservable directions of the IMU error state: global translation and yaw."""
    g = np.array([0.0, 0.0, 1.0])
    N = np.zeros((IMU_DIM, 4))
    N[POS, 0:3] = np.eye(3)
    N[TH, 3] = g
    N[POS, 3] = -skew(p) @ g
    N[VEL, 3] = -skew(v) @ g
    return N


@pytest.mark.parametrize("fej", [True, False])
def test_fej_transition_maps_the_unobservable_directions(fej: bool):
    run = sy.generate(sy.SyntheticConfig(duration_s=1.0, n_landmarks=10))
    state = _state_at(run, 40)
    # Pretend an update moved the estimate after propagation: the first estimates stay behind.
    state.imu_fej = state.imu.copy()
    state.imu.p_imu_in_world = state.imu.p_imu_in_world + np.array([0.05, -0.03, 0.02])
    state.imu.v_imu_in_world = state.imu.v_imu_in_world + np.array([0.04, 0.02, -0.03])
    N0 = _nullspace(state.imu_fej.p_imu_in_world, state.imu_fej.v_imu_in_world)
    prop = Propagator(run.config.noise, PropagationOptions(first_estimate_jacobians=fej), G)
    res = prop.propagate(state, run.imu, int(state.imu.t_ns + 50_000_000))
    N1 = _nullspace(state.imu.p_imu_in_world, state.imu.v_imu_in_world)
    err = np.linalg.norm(res.Phi @ N0 - N1)
    if fej:
        assert err < 1e-9, err
    else:
        assert err > 1e-3, err  # linearised at the updated estimate: the yaw direction is not preserved


def test_imu_buffer_rejects_bad_samples_with_their_time():
    w = VioWarnings()
    buf = ImuBuffer(PropagationOptions(), w)
    g, a = np.zeros(3), np.array([0.0, 0.0, 9.81])
    assert buf.add(1000, g, a)
    assert not buf.add(1000, g, a)  # duplicate
    assert not buf.add(900, g, a)  # out of order
    assert not buf.add(2000, np.array([np.nan, 0, 0]), a)
    assert not buf.add(3000, g, np.array([0.0, 0.0, 1e4]))  # beyond the sensor range
    assert buf.add(4000, g, a)
    kinds = [x.kind for x in w]
    assert kinds == ["imu_duplicate_timestamp", "imu_out_of_order", "imu_nan", "imu_out_of_range"]
    assert [x.t_ns for x in w] == [1000, 900, 2000, 3000]
    assert len(buf) == 2


def test_imu_buffer_reports_gaps():
    buf = ImuBuffer(PropagationOptions(), VioWarnings())
    for t in [0, 5, 10, 15, 215, 220]:
        buf.add(t * 1_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]))
    gap_s, at = buf.largest_gap_s(2_000_000, 218_000_000)
    assert gap_s == pytest.approx(0.2)
    assert at == 15_000_000
    s = buf.samples_covering(7_000_000, 12_000_000)
    assert isinstance(s, ImuSamples) and list(s.t_ns) == [5_000_000, 10_000_000, 15_000_000]
