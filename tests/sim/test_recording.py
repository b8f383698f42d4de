"""FlightRecorder: what a simulated flight writes, and that its IMU and ground truth agree."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from flightlog import DefectsTruth, FlightLog
from sim.recording import FlightRecorder, RecorderConfig
from sim.sensors.imu import ImuConfig
from sim.sensors.trajectory import ScriptedTrajectory
from sim.world import BridgeWorld


@pytest.fixture(scope="module")
def world() -> BridgeWorld:
    return BridgeWorld()


def integrate_imu(t_ns, gyro, accel, R0: Rotation, p0, v0, gravity):
    """Integrate IMU samples (Simpson on acceleration, second-order rotation update)."""
    g = np.array([0.0, 0.0, -gravity])
    R, p, v = R0, np.array(p0, float), np.array(v0, float)
    for k in range(len(t_ns) - 1):
        dt = (t_ns[k + 1] - t_ns[k]) * 1e-9
        w0, w1, f0, f1 = gyro[k], gyro[k + 1], accel[k], accel[k + 1]
        R1 = R * Rotation.from_rotvec(0.5 * (w0 + w1) * dt + dt * dt / 12 * np.cross(w0, w1))
        Rm = R * Rotation.from_rotvec(0.5 * dt * (0.75 * w0 + 0.25 * w1))
        a0, a1, am = R.apply(f0) + g, R1.apply(f1) + g, Rm.apply(0.5 * (f0 + f1)) + g
        p = p + dt * v + dt * dt / 6 * (a0 + 2 * am)
        v = v + dt / 6 * (a0 + 4 * am + a1)
        R = R1
    return R, p, v


@pytest.mark.parametrize("physics_hz", [200, 300])
def test_noiseless_imu_integrates_to_the_logged_ground_truth(world, tmp_path, physics_hz):
    cfg = RecorderConfig(record_images=False, imu=ImuConfig(noise=False))
    traj = ScriptedTrajectory(
        amplitude_m=(2.0, 1.0, 0.5), yaw_amplitude_rad=0.6, gimbal_pitch_amplitude_rad=0.4
    )
    with FlightRecorder(world, tmp_path / "log", cfg) as rec:
        traj.run(rec, 10.0, step_s=1.0 / physics_hz)
    log = FlightLog.open(tmp_path / "log")
    imu, gt = log.imu, log.groundtruth
    assert len(imu) >= 2000 and np.array_equal(imu.t_ns, gt.trajectory.t_ns)
    assert np.all(np.diff(imu.t_ns) == 5_000_000)
    rot = gt.trajectory.rotations
    R, p, _ = integrate_imu(
        imu.t_ns,
        imu.gyro_rad_s,
        imu.accel_m_s2,
        rot[0],
        gt.trajectory.p_world_body[0],
        gt.v_world[0],
        log.meta["gravity_m_s2"],
    )
    assert np.linalg.norm(p - gt.trajectory.p_world_body[-1]) < 0.01
    assert (R.inv() * rot[-1]).magnitude() < 1e-3
    assert gt.trajectory.path_length_m() > 5.0  # it really moved


def test_recorded_flight_log_reads_back(world, tmp_path):
    f = next(x for x in world.faces if x.name == "pier1/-x")  # its widest face: the pier fills the view
    traj = ScriptedTrajectory.facing(f.to_world(np.array(f.size_u_m / 2), np.array(2.5)), f.normal, 1.8)
    plan = {"fileType": "Plan", "version": 1, "mission": {"items": []}}
    with FlightRecorder(world, tmp_path / "log", RecorderConfig(seed=2), mission_plan=plan) as rec:
        traj.run(rec, 0.5)
    log = FlightLog.open(tmp_path / "log")
    assert log.issues == []
    pairs = log.stereo_pairs()
    assert len(pairs) == 11 and len(log.imu) == 101
    assert log.camera("cam0").T_body_cam[:3, 3] == pytest.approx([0.03, 0.055, 0.01])
    assert log.camera("cam1").intrinsics == pytest.approx((457.587, 456.134, 379.999, 255.238))
    assert log.imu_calibration.gyroscope_noise_density == pytest.approx(1.6968e-04)
    depth = log.read_depth_m("cam0", pairs[3].t_ns)
    labels = log.read_labels("cam1", pairs[3].t_ns)
    assert depth.shape == (480, 752) and labels.dtype == np.uint8
    assert 1.6 < float(np.median(depth[depth > 0])) < 2.3
    img = log.images("cam0").read(3)
    assert 20 < img.mean() < 230 and img.std() > 5
    meta = log.meta
    assert meta["anchor"] == {"lat_deg": 40.8194, "lon_deg": -73.9499, "alt_m": 20.0}
    assert meta["complete"] and meta["frames"] == 11 and meta["software_version"]
    assert meta["seed"] == 0 and meta["world"] == "default-bridge"
    s = yaml.safe_load(log.structure_path.read_text())
    assert {e["kind"] for e in s["elements"]} == {"pier", "pier_cap", "deck", "girder", "abutment"}
    assert isinstance(log.defects_truth(), DefectsTruth) and len(log.defects_truth().defects) > 20
    assert json.loads(log.mission_plan_path.read_text())["fileType"] == "Plan"
    gim, tel = log.table("gimbal0"), log.table("telemetry")
    assert len(gim["timestamp"]) == 26 and np.all(np.abs(gim["roll"]) == 0)
    assert len(tel["timestamp"]) == 6 and set(tel["mode"]) == {"GUIDED"}
    assert np.allclose(tel["lat_deg"], 40.8194, atol=1e-3)  # from the anchor when the autopilot has none
    # The ground truth is the head IMU: cameras at T_BS from it look at the pier.
    T = log.groundtruth.trajectory.matrices()[0] @ log.camera("cam0").T_body_cam
    assert T[:3, 2] @ -f.normal > 0.95


def test_bad_snapshots_are_skipped_and_the_rest_recorded(world, tmp_path, caplog):
    traj = ScriptedTrajectory()
    cfg = RecorderConfig(record_images=False)
    with FlightRecorder(world, tmp_path / "log", cfg) as rec, caplog.at_level(logging.WARNING):
        for k in range(41):
            snap = traj.snapshot(traj.t0_ns + k * 5_000_000)
            if k == 10:
                snap.vehicle.v_world = np.array([np.nan, 0.0, 0.0])
            rec(snap)
            if k == 20:
                rec(snap)  # the same time again
    assert rec.skipped_snapshots == 2
    assert "vehicle.v_world" in caplog.text
    log = FlightLog.open(tmp_path / "log")
    assert len(log.imu) == 41 and np.all(np.isfinite(log.imu.accel_m_s2))
    assert log.meta["skipped_snapshots"] == 2


def test_records_the_sitl_vehicle(world, tmp_path):
    """The recorder as a listener of the real simulation (vehicle on the ground, no MAVLink link)."""
    from sim.clock import ClockConfig, ClockMode
    from sim.config import SimConfig
    from sim.simulation import Simulation

    cfg = SimConfig(clock=ClockConfig(mode=ClockMode.LOCKSTEP), mavlink=None)
    sim = Simulation(cfg, sky_visibility=world.sky_visibility)
    rec = FlightRecorder(
        world, tmp_path / "log", RecorderConfig(record_images=False, imu=ImuConfig(noise=False))
    )
    sim.add_listener(rec)
    try:
        sim.run_for(2.0)
    finally:
        sim.close()
        rec.close()
    log = FlightLog.open(tmp_path / "log")
    assert len(log.imu) == 400
    # Standing on the ground with a level head: the accelerometer reads gravity, the gyro nothing.
    np.testing.assert_allclose(np.median(log.imu.accel_m_s2, axis=0), [0, 0, 9.81], atol=0.05)
    assert np.abs(np.median(log.imu.gyro_rad_s, axis=0)).max() < 1e-3
    tel = log.table("telemetry")
    assert len(tel["timestamp"]) == 20 and np.all(np.isfinite(tel["lat_deg"]))


def test_recorder_config_yaml_round_trip(tmp_path):
    cfg = RecorderConfig(seed=4, imu=ImuConfig(noise=False), telemetry_rate_hz=5.0)
    cfg.to_yaml(tmp_path / "rec.yaml")
    assert RecorderConfig.from_yaml(tmp_path / "rec.yaml") == cfg
    (tmp_path / "bad.yaml").write_text("telemetry_rate_hz: -1\n")
    with pytest.raises(ValueError, match=r"bad\.yaml"):
        RecorderConfig.from_yaml(tmp_path / "bad.yaml")
