"""Bad input: dropped frames, IMU gaps, repeated or out-of-order stamps, missing or corrupt images,
NaN samples, a diverging filter. Test logs are altered copies of EuRoC micro (FlightLogWriter)."""

from __future__ import annotations

import numpy as np
import pytest

import vio
from flightlog import FlightLog, LogError
from vio import synthetic as sy
from vio.estimator import StereoMsckf
from vio.options import VioOptions


def _kinds(result) -> set[str]:
    return {w.kind for w in result.warnings}


@pytest.fixture(scope="module")
def damaged_log(euroc_micro, tmp_path_factory, log_copier):
    """40 frames with three dropped, a bridged IMU gap, repeated/out-of-order/NaN IMU rows, a repeated
    and a stale camera row, a missing right image and a corrupt left image."""
    pairs = FlightLog.open(euroc_micro).stereo_pairs()
    t_gap0 = pairs[28].t_ns + 10_000_000
    t_gap1 = t_gap0 + 120_000_000

    def imu_filter(rows):
        out = [r for r in rows if not (t_gap0 < r[0] < t_gap1)]
        k = len(out) // 3
        t, g, a = out[k]
        out.insert(k + 1, (t, g, a))  # repeated timestamp
        out.insert(k + 5, (out[k + 3][0] - 1_000_000, g, a))  # out of order
        out[k + 20] = (out[k + 20][0], np.array([np.nan, 0.0, 0.0]), a)  # NaN sample
        return out

    def frame_hook(i, t_ns, w):
        if i == 15:
            w._appender("cam0", "#").row([t_ns, f"{t_ns}.png"])  # the same frame listed twice
        if i == 17:
            w._appender("cam0", "#").row([t_ns - 30_000_000, f"{t_ns}.png"])  # a stale, out-of-order row

    root = log_copier(
        euroc_micro,
        tmp_path_factory.mktemp("damaged") / "log",
        n_frames=40,
        skip_frames={20, 21, 22},
        imu_filter=imu_filter,
        frame_hook=frame_hook,
    )
    (root / "mav0" / "cam1" / "data" / f"{pairs[33].t_ns}.png").unlink()
    (root / "mav0" / "cam0" / "data" / f"{pairs[36].t_ns}.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    return root, pairs


def test_damaged_log_is_processed_with_timed_warnings(damaged_log, euroc_micro):
    root, pairs = damaged_log
    result = vio.run(root)
    kinds = _kinds(result)
    expected = {
        "dropped_frames",
        "imu_gap",
        "log_duplicate_timestamp",
        "log_non_monotonic",
        "log_nan_sample",
        "log_missing_image",
        "log_unpaired_frame",
        "unreadable_image",
    }
    assert expected <= kinds, expected - kinds
    assert all(w.t_ns is not None for w in result.warnings if w.kind in expected)
    dropped = [w for w in result.warnings if w.kind == "dropped_frames"]
    assert dropped[0].t_ns == pairs[23].t_ns and "3 frame(s)" in dropped[0].message
    assert [w.t_ns for w in result.warnings if w.kind == "unreadable_image"] == [pairs[36].t_ns]
    assert len([w for w in result.warnings if w.kind == "imu_gap"]) == 1  # once per gap
    assert "filter_reset" not in kinds  # a 0.12 s gap is bridged
    # Every frame after initialisation that has both images gets an estimate, and the result is good.
    t = [e.t_ns for e in result.estimates]
    assert pairs[36].t_ns not in t and pairs[33].t_ns not in t and pairs[37].t_ns in t
    assert len(result) >= 40 - 10 - 3 - 2 - 1
    drift = vio.static_drift(result.trajectory(), FlightLog.open(euroc_micro).groundtruth.trajectory)
    assert drift.position_m < 0.02 and drift.yaw_deg < 0.5, drift


def test_long_imu_gap_resets_the_filter(euroc_micro, tmp_path, log_copier):
    pairs = FlightLog.open(euroc_micro).stereo_pairs()
    t0, t1 = pairs[20].t_ns, pairs[20].t_ns + 1_000_000_000

    root = log_copier(
        euroc_micro,
        tmp_path / "log",
        n_frames=45,
        imu_filter=lambda rows: [r for r in rows if not t0 < r[0] < t1],
    )
    result = vio.run(root)
    resets = [w for w in result.warnings if w.kind == "filter_reset"]
    assert len(resets) == 1 and "IMU gap" in resets[0].message
    in_gap = [w.t_ns for w in result.warnings if w.kind == "frame_in_imu_gap"]
    assert in_gap and all(t0 < t < t1 for t in in_gap)
    after = [e for e in result.estimates if e.t_ns > t0]
    assert after and after[0].reset and after[0].cov_rel is None
    assert all(np.isfinite(e.p_imu_in_world).all() for e in result.estimates)
    assert np.linalg.norm(result.estimates[-1].p_imu_in_world - result.estimates[0].p_imu_in_world) < 0.1


def test_imu_ending_before_the_frames(euroc_micro, tmp_path, log_copier):
    pairs = FlightLog.open(euroc_micro).stereo_pairs()
    t_end = pairs[25].t_ns
    root = log_copier(
        euroc_micro, tmp_path / "log", n_frames=30, imu_filter=lambda rows: [r for r in rows if r[0] <= t_end]
    )
    result = vio.run(root)
    skipped = [w for w in result.warnings if w.kind == "no_imu_for_frame"]
    assert [w.t_ns for w in skipped] == [p.t_ns for p in pairs[27:30]]
    assert max(e.t_ns for e in result.estimates) <= pairs[26].t_ns


def test_unusable_logs_raise_errors_naming_the_file(euroc_micro, tmp_path, log_copier):
    root = log_copier(euroc_micro, tmp_path / "log", n_frames=3)
    for p in (root / "mav0" / "cam1" / "data").iterdir():
        p.unlink()
    with pytest.raises(LogError, match="no stereo frames"):
        vio.run(root)
    with pytest.raises(LogError, match="cam2"):
        vio.run(root, VioOptions(right_camera="cam2"))
    with pytest.raises(LogError, match="not found"):
        vio.run(tmp_path / "nowhere")


def test_live_api_rejects_bad_frames(euroc_micro):
    log = FlightLog.open(euroc_micro)
    live = vio.open_vio(log)
    img = np.zeros((480, 752), np.uint8)
    assert live.feed_stereo(1000, img, img) is None  # no IMU yet: waits to initialise
    assert live.feed_stereo(1000, img, img) is None
    assert live.feed_stereo(500, img, img) is None
    assert live.feed_stereo(2000, img[:100], img) is None
    assert not live.feed_imu(10, np.array([np.nan, 0, 0]), np.zeros(3))
    kinds = [w.kind for w in live.warnings]
    assert kinds == ["duplicate_frame", "frame_out_of_order", "image_size", "imu_nan"]
    assert [w.t_ns for w in live.warnings] == [1000, 500, 2000, 10]


def test_divergence_is_detected_and_the_filter_recovers():
    """A 1 s accelerometer fault (+60 m/s^2) makes the estimate run away; the filter resets and goes on."""
    run = sy.generate(sy.SyntheticConfig(duration_s=8.0, seed=7, max_features=60))
    t = (run.imu.t_ns - run.imu.t_ns[0]) * 1e-9
    fault = (t > 3.0) & (t < 4.0)
    run.imu.accel_m_s2[fault] += np.array([60.0, 0.0, 0.0])
    o = VioOptions()
    o.msckf.pixel_sigma_px = run.config.pixel_sigma_px
    o.imu.noise_inflation = 1.0
    f = StereoMsckf(run.rig, run.config.noise, o)
    imu0, P0 = sy.truth_start(run)
    f.initialize(imu0, P0)
    out = list(sy.feed(f, run, run.frames[1:]))
    resets = [w for w in f.warnings if w.kind == "filter_reset"]
    assert resets and "diverged" in resets[0].message
    assert all(np.isfinite(e.p_imu_in_world).all() and np.isfinite(e.cov_pose).all() for e, _ in out)
    assert out[-1][0].t_ns == run.frames[-1].t_ns  # it kept producing estimates to the end
    # After the fault, the motion is tracked again: the last second's relative motion is right.
    tail = [(e, i) for e, i in out if t[0] + 7.0 <= (run.truth_frames.t_ns[i] - run.imu.t_ns[0]) * 1e-9]
    (ea, ia), (eb, ib) = tail[0], tail[-1]
    d_est = eb.p_imu_in_world - ea.p_imu_in_world
    d_true = run.truth_frames.p_imu_in_world[ib] - run.truth_frames.p_imu_in_world[ia]
    assert np.linalg.norm(d_est - d_true) < 0.1 * max(np.linalg.norm(d_true), 0.5)
