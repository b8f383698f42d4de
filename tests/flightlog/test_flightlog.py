"""The lead's flight-log format: round trip, crash safety, real EuRoC data, bad folders, evo."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from flightlog import (
    CameraCalibration,
    DefectsTruth,
    DefectTruth,
    FlightLog,
    FlightLogWriter,
    ImuCalibration,
    LogError,
    TelemetryRecord,
    Trajectory,
    read_tum,
    write_tum,
)

T0 = 1_700_000_000_000_000_000


def _cams() -> dict[str, CameraCalibration]:
    T1 = np.eye(4)
    T1[:3, 3] = [0.0, -0.11, 0.0]
    return {
        "cam0": CameraCalibration(np.eye(4), (64, 48), (50.0, 51.0, 32.0, 24.0), (-0.2, 0.05, 1e-4, -2e-4)),
        "cam1": CameraCalibration(T1, (64, 48), (50.5, 50.0, 31.0, 23.0), (-0.21, 0.04, 0.0, 0.0)),
    }


def _write_log(root: Path, n_frames: int = 5, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    data = {"imu": [], "gt": [], "frames": [], "tel": [], "gim": []}
    with FlightLogWriter(root, _cams(), ImuCalibration(), {"seed": seed, "anchor": {"lat_deg": 1.0}}) as w:
        for k in range(n_frames * 10):
            t = T0 + k * 5_000_000
            g, a = rng.normal(size=3), rng.normal(size=3)
            w.write_imu(t, g, a)
            q = rng.normal(size=4)
            q /= np.linalg.norm(q)
            gt = (
                t,
                rng.normal(size=3),
                q,
                rng.normal(size=3),
                rng.normal(size=3) * 1e-3,
                rng.normal(size=3) * 1e-2,
            )
            w.write_groundtruth(*gt)
            data["imu"].append((t, g, a))
            data["gt"].append(gt)
            if k % 10 == 0:
                imgs = {c: rng.integers(0, 256, (48, 64), dtype=np.uint8) for c in ("cam0", "cam1")}
                depth = {"cam0": rng.uniform(0.5, 10.0, (48, 64)).astype(np.float32)}
                labels = {"cam0": rng.integers(0, 3, (48, 64), dtype=np.uint8)}
                w.write_frame(t, imgs, depth, labels)
                w.write_gimbal(t, 0.0, 0.1 * k, -0.05 * k)
                rec = TelemetryRecord(
                    t,
                    40.0,
                    -73.0,
                    21.0,
                    *rng.normal(size=6),
                    0.01,
                    0.02,
                    1.5,
                    15.9,
                    88.0,
                    "AUTO",
                    1,
                    3,
                    12,
                    k // 10,
                )
                w.write_telemetry(rec)
                data["frames"].append((t, imgs, depth, labels))
                data["tel"].append(rec)
        w.write_defects(
            DefectsTruth(
                [
                    DefectTruth(
                        "crack01",
                        "crack",
                        "pier1",
                        [1.0, 2.0, 3.0],
                        [0.0, -1.0, 0.0],
                        1e-4,
                        0.5,
                        polylines_world=[[[1, 2, 3], [1.1, 2, 3]]],
                        widths_m=[[0.001, 0.002]],
                        length_m=0.1,
                    )
                ]
            )
        )
        w.write_file("mission.plan", '{"fileType": "Plan"}')
    return data


def test_written_log_reads_back_identical(tmp_path):
    data = _write_log(tmp_path / "log")
    log = FlightLog.open(tmp_path / "log")
    assert log.issues == []
    t = np.array([d[0] for d in data["imu"]])
    np.testing.assert_array_equal(log.imu.t_ns, t)
    np.testing.assert_array_equal(log.imu.gyro_rad_s, [d[1] for d in data["imu"]])
    np.testing.assert_array_equal(log.imu.accel_m_s2, [d[2] for d in data["imu"]])
    gt = log.groundtruth
    np.testing.assert_array_equal(gt.trajectory.p_world_body, [d[1] for d in data["gt"]])
    np.testing.assert_array_equal(gt.trajectory.q_world_body, [d[2] for d in data["gt"]])
    np.testing.assert_array_equal(gt.accel_bias, [d[5] for d in data["gt"]])
    for name, cal in _cams().items():
        back = log.camera(name)
        np.testing.assert_array_equal(back.T_body_cam, cal.T_body_cam)
        assert (
            back.intrinsics == cal.intrinsics and back.distortion_coefficients == cal.distortion_coefficients
        )
        assert back.resolution == cal.resolution
    pairs = log.stereo_pairs()
    assert [p.t_ns for p in pairs] == [f[0] for f in data["frames"]]
    for p, (t, imgs, depth, labels) in zip(pairs, data["frames"], strict=True):
        np.testing.assert_array_equal(cv2.imread(str(p.left), cv2.IMREAD_GRAYSCALE), imgs["cam0"])
        np.testing.assert_array_equal(cv2.imread(str(p.right), cv2.IMREAD_GRAYSCALE), imgs["cam1"])
        np.testing.assert_allclose(log.read_depth_m("cam0", t), depth["cam0"], atol=0.5 / 5000 + 1e-6)
        np.testing.assert_array_equal(log.read_labels("cam0", t), labels["cam0"])
    assert log.read_depth_m("cam1", pairs[0].t_ns) is None
    tel = log.table("telemetry")
    assert list(tel["mode"]) == ["AUTO"] * len(data["tel"])
    np.testing.assert_array_equal(tel["x_enu_m"], [r.x_enu_m for r in data["tel"]])
    np.testing.assert_array_equal(log.table("gimbal0")["pitch"], [0.1 * 10 * k for k in range(5)])
    assert log.meta["seed"] == 0 and log.defects_truth().defects[0].widths_m == [[0.001, 0.002]]
    assert log.mission_plan_path.read_text() == '{"fileType": "Plan"}'
    with pytest.raises(FileExistsError):
        FlightLogWriter(tmp_path / "log", _cams(), ImuCalibration())


_KILLED_WRITER = textwrap.dedent("""
    import sys, numpy as np
    from flightlog import CameraCalibration, FlightLogWriter, ImuCalibration
    cal = CameraCalibration(np.eye(4), (320, 240), (200.0, 200.0, 160.0, 120.0))
    cams = {"cam0": cal, "cam1": cal}
    w = FlightLogWriter(sys.argv[1], cams, ImuCalibration())
    rng = np.random.default_rng(0)
    k = 0
    while True:
        t = 1_700_000_000_000_000_000 + k * 5_000_000
        w.write_imu(t, rng.normal(size=3), rng.normal(size=3))
        if k % 10 == 0:
            img = rng.integers(0, 256, (240, 320), dtype=np.uint8)
            w.write_frame(t, {"cam0": img, "cam1": img}, {"cam0": np.full((240, 320), 2.0)})
        if k == 200:
            print("ready", flush=True)
        k += 1
""")


def test_log_of_a_killed_writer_reads_up_to_the_last_complete_frame(tmp_path):
    root = tmp_path / "log"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED_WRITER, str(root)], stdout=subprocess.PIPE, env=env
    )
    try:
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.3)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    log = FlightLog.open(root)
    assert len(log.imu) > 200
    pairs = log.stereo_pairs()
    assert len(pairs) > 20
    for p in pairs:  # every listed frame is complete on disk
        assert cv2.imread(str(p.left)).shape[:2] == (240, 320) and p.right.is_file()
        assert log.read_depth_m("cam0", p.t_ns) is not None
    assert {i.kind for i in log.issues} <= {"truncated_line"}


def test_log_cut_mid_line_keeps_every_complete_row(tmp_path):
    _write_log(tmp_path / "log")
    imu_csv = tmp_path / "log" / "mav0" / "imu0" / "data.csv"
    text = imu_csv.read_text()
    imu_csv.write_text(text[: len(text) - 20])  # cut inside the last row
    cam_csv = tmp_path / "log" / "mav0" / "cam0" / "data.csv"
    cam_text = cam_csv.read_text()
    cam_csv.write_text(cam_text[: len(cam_text) - 5])
    log = FlightLog.open(tmp_path / "log")
    assert len(log.imu) == 49
    assert len(log.images("cam0")) == 4
    kinds = [i.kind for i in log.issues]
    assert kinds.count("truncated_line") == 2
    assert any("imu0/data.csv" in str(i.path) for i in log.issues)


def test_reads_real_euroc(euroc_micro):
    log = FlightLog.open(euroc_micro)
    cam0 = log.camera("cam0")
    assert cam0.resolution == (752, 480) and cam0.intrinsics == pytest.approx(
        (458.654, 457.296, 367.215, 248.375)
    )
    assert cam0.distortion_coefficients[0] == pytest.approx(-0.28340811)
    assert cam0.T_body_cam[0, 3] == pytest.approx(-0.0216401454975)
    imu_cal = log.imu_calibration
    assert imu_cal.rate_hz == 200 and imu_cal.accelerometer_random_walk == pytest.approx(3.0e-3)
    imu = log.imu
    assert len(imu) > 20_000 and np.all(np.diff(imu.t_ns) > 0)
    assert np.linalg.norm(imu.accel_m_s2[:100].mean(0)) == pytest.approx(9.81, abs=0.3)
    pairs = log.stereo_pairs()
    assert 80 <= len(pairs) <= 100
    img = log.images("cam0").read(0)
    assert img.shape == (480, 752) and img.dtype == np.uint8
    gt = log.groundtruth.trajectory
    assert len(gt) > 1000 and gt.t_ns[0] <= pairs[0].t_ns


def _copy_micro(src: Path, dst: Path) -> Path:
    shutil.copytree(src / "mav0" / "cam0", dst / "mav0" / "cam0")
    shutil.copytree(src / "mav0" / "cam1", dst / "mav0" / "cam1")
    (dst / "mav0" / "imu0").mkdir(parents=True)
    shutil.copy(src / "mav0" / "imu0" / "sensor.yaml", dst / "mav0" / "imu0")
    lines = (src / "mav0" / "imu0" / "data.csv").read_text().splitlines()[:500]
    (dst / "mav0" / "imu0" / "data.csv").write_text("\n".join(lines) + "\n")
    return dst


def test_bad_folders_are_reported_by_name(euroc_micro, tmp_path):
    with pytest.raises(LogError, match="no 'mav0'"):
        FlightLog.open(tmp_path)
    root = _copy_micro(euroc_micro, tmp_path / "bad")
    # A missing image, a corrupt image and a timestamp going back.
    listing = root / "mav0" / "cam0" / "data.csv"
    rows = listing.read_text().splitlines()
    first = rows[1].split(",")[1]
    (root / "mav0" / "cam0" / "data" / rows[2].split(",")[1]).unlink()
    (root / "mav0" / "cam0" / "data" / first).write_bytes(b"not a png")
    rows.insert(4, rows[3])
    rows.insert(7, f"{int(rows[1].split(',')[0]) - 1},{rows[6].split(',')[1]}")
    listing.write_text("\n".join(rows) + "\n")
    imu_csv = root / "mav0" / "imu0" / "data.csv"
    imu_rows = imu_csv.read_text().splitlines()
    imu_rows.insert(10, imu_rows[9])
    bad_vals = imu_rows[20].split(",")
    bad_vals[3] = "nan"
    imu_rows[20] = ",".join(bad_vals)
    imu_csv.write_text("\n".join(imu_rows) + "\n")
    log = FlightLog.open(root)
    stream = log.images("cam0")
    kinds = {i.kind for i in log.issues}
    assert {"missing_image", "non_monotonic", "duplicate_timestamp"} <= kinds
    assert any(rows[2].split(",")[1] in str(i.path) for i in log.issues if i.kind == "missing_image")
    assert len(log.imu) == 498
    assert {"nan_sample", "duplicate_timestamp"} <= {i.kind for i in log.issues}
    with pytest.raises(LogError, match=first):
        stream.read(0)
    (root / "mav0" / "imu0" / "sensor.yaml").write_text("gyroscope_noise_density: [1, 2\n")
    with pytest.raises(LogError, match=r"imu0/sensor\.yaml"):
        _ = log.imu_calibration
    (root / "mav0" / "imu0" / "data.csv").unlink()
    with pytest.raises(LogError, match=r"imu0/data\.csv"):
        FlightLog.open(root)


def test_evo_reads_the_ground_truth(euroc_micro, tmp_path):
    from evo.core import metrics, sync
    from evo.tools import file_interface

    gt = FlightLog.open(euroc_micro).groundtruth.trajectory
    path = tmp_path / "gt.tum"
    write_tum(path, gt)
    evo_traj = file_interface.read_tum_trajectory_file(str(path))
    np.testing.assert_allclose(evo_traj.positions_xyz, gt.p_world_body, atol=1e-9)
    np.testing.assert_allclose(evo_traj.timestamps, gt.t_s, atol=1e-9)
    back = read_tum(path)
    np.testing.assert_array_equal(back.t_ns, gt.t_ns)
    ref, est = sync.associate_trajectories(gt.to_evo(), evo_traj)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    assert ape.get_statistic(metrics.StatisticsType.rmse) < 1e-6
    # A simulated log's ground truth, through the same path.
    sim_gt = Trajectory(
        np.arange(5) * 50_000_000 + T0,
        np.random.default_rng(1).normal(size=(5, 3)),
        np.tile([1.0, 0, 0, 0], (5, 1)),
    )
    write_tum(tmp_path / "sim.tum", sim_gt)
    assert file_interface.read_tum_trajectory_file(str(tmp_path / "sim.tum")).num_poses == 5
