"""World-frame alignment (registration/align.py): T_world_vio from the autopilot's telemetry on
synthetic flights (no images): a VIO trajectory in a yawed, shifted frame, GPS with noise, a constant
bias, gross outliers and samples without a fix, the lever arm of the gimbal pivot."""

import numpy as np
import pymap3d
import pytest
from scipy.spatial.transform import Rotation

from flightlog import FlightLog, FlightLogWriter, ImuCalibration, LogError, TelemetryRecord, Trajectory
from registration.align import estimate_alignment
from registration.config import AlignConfig
from registration.georef import anchor_of

ANCHOR = {"lat_deg": 40.8194, "lon_deg": -73.9499, "alt_m": 20.0}
PIVOT = (0.12, 0.0, -0.08)


def _flight(
    root,
    seed: int,
    extent_m: float = 20.0,
    telemetry: bool = True,
    gps_sigma_m: float = 0.4,
    bias_m=(0.3, -0.2, 0.1),
    outliers: int = 5,
    bad_fix: int = 10,
):
    """A flight of `extent_m` across (figure-eight, changing height and heading) at 50 Hz telemetry;
    returns (log folder, VIO trajectory of the head IMU, true T_world_vio)."""
    rng = np.random.default_rng(seed)
    n = 1500
    t_ns = 1_000_000_000 + np.arange(n, dtype=np.int64) * 20_000_000
    s = np.linspace(0.0, 2 * np.pi, n)
    p_vehicle = np.stack(
        [0.5 * extent_m * np.sin(s), 0.25 * extent_m * np.sin(2 * s), 3.0 + np.sin(3 * s)], axis=1
    )
    yaw_v = 0.8 * np.sin(s) + 0.3
    roll, pitch = 0.05 * np.sin(5 * s), 0.04 * np.cos(4 * s)
    R_world_vehicle = Rotation.from_euler("ZYX", np.stack([yaw_v, -pitch, roll], axis=1))
    gimbal_yaw = 0.4 * np.sin(2 * s)
    gimbal_pitch = -0.2 + 0.1 * np.sin(s)
    p_head = p_vehicle + R_world_vehicle.apply(np.asarray(PIVOT))
    R_world_head = Rotation.from_euler("ZY", np.stack([yaw_v + gimbal_yaw, -gimbal_pitch], axis=1))
    T_world_head = np.tile(np.eye(4), (n, 1, 1))
    T_world_head[:, :3, :3], T_world_head[:, :3, 3] = R_world_head.as_matrix(), p_head
    T_vio_world = np.eye(4)
    T_vio_world[:3, :3] = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix()
    T_vio_world[:3, 3] = rng.uniform(-10, 10, 3)
    vio = Trajectory.from_matrices(t_ns[::5], T_vio_world @ T_world_head[::5])
    meta = {"anchor": ANCHOR, "head": {"pivot_in_body_m": list(PIVOT)}}
    with FlightLogWriter(root, {}, ImuCalibration(), meta) as w:
        w.write_imu(int(t_ns[0]), np.zeros(3), np.array([0.0, 0.0, 9.81]))
        if telemetry:
            p_gps = p_vehicle + np.asarray(bias_m) + rng.normal(0.0, gps_sigma_m, (n, 3))
            pick = rng.choice(n, outliers + bad_fix, replace=False)
            p_gps[pick[:outliers]] += rng.normal(0.0, 15.0, (outliers, 3))
            fix = np.full(n, 3)
            fix[pick[outliers:]] = 1
            p_gps[pick[outliers:]] += 30.0  # what a lost fix reports: must not be used
            lat, lon, alt = pymap3d.enu2geodetic(
                *p_gps.T, ANCHOR["lat_deg"], ANCHOR["lon_deg"], ANCHOR["alt_m"]
            )
            for k in range(n):
                w.write_telemetry(
                    TelemetryRecord(
                        timestamp=int(t_ns[k]),
                        lat_deg=float(lat[k]),
                        lon_deg=float(lon[k]),
                        alt_amsl_m=float(alt[k]),
                        roll_rad=float(roll[k]),
                        pitch_rad=float(pitch[k]),
                        yaw_enu_rad=float(yaw_v[k] + rng.normal(0.0, 0.01)),
                        gps_fix_type=int(fix[k]),
                        satellites=12,
                    )
                )
                w.write_gimbal(int(t_ns[k]), 0.0, float(gimbal_pitch[k]), float(gimbal_yaw[k]))
    cams = root / "mav0" / "cam0"
    cams.mkdir(parents=True, exist_ok=True)
    (cams / "data.csv").write_text("#timestamp [ns],filename\n")  # no images: not needed here
    return root, vio, np.linalg.inv(T_vio_world)


def _yaw(T) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


@pytest.mark.parametrize("seed", [0, 1])
def test_alignment_from_telemetry_recovers_yaw_and_translation(tmp_path, seed):
    root, vio, T_true = _flight(tmp_path / "log", seed)
    flight = FlightLog.open(root)
    a = estimate_alignment(flight, vio, AlignConfig(), anchor_of(flight))
    assert a.source == "telemetry" and a.georeferenced and a.dof == 4
    assert a.yaw_source == "positions"
    assert a.lever_arm_m == PIVOT
    assert a.n_samples <= 1500 - 10  # the samples without a 3D fix are dropped
    assert a.n_samples - 5 - 5 <= a.n_inliers <= a.n_samples - 5  # the gross outliers are not used
    yaw_err = np.angle(np.exp(1j * (_yaw(a.T_world_vio) - _yaw(T_true))))
    assert abs(yaw_err) < 0.01 and abs(yaw_err) < 4 * a.sigma_yaw_rad
    t_err = a.T_world_vio[:3, 3] - T_true[:3, 3]
    # The constant GPS bias (0.3, -0.2, 0.1) is not observable: it is in the error and in the sigma.
    assert np.all(np.abs(t_err - (0.3, -0.2, 0.1)) < 0.1)
    assert np.all(np.abs(t_err) < 4 * np.asarray(a.sigma_xyz_m))
    assert 0.3 < a.rms_m < 1.0  # the GPS noise (0.4 m per axis)
    d = a.to_dict()
    assert d["source"] == "telemetry" and len(d["T_world_vio"]) == 4 and d["sigma_yaw_rad"] > 0
    # Applied: the trajectory lands on the truth up to the bias.
    head = a.apply(vio).p_world_body
    truth = Trajectory.from_matrices(vio.t_ns, T_true @ vio.matrices()).p_world_body
    assert np.median(np.linalg.norm(head - truth, axis=1)) < 0.5


def test_alignment_6dof_and_local_positions(tmp_path):
    root, vio, T_true = _flight(tmp_path / "log", 3, bias_m=(0.0, 0.0, 0.0))
    flight = FlightLog.open(root)
    a = estimate_alignment(flight, vio, AlignConfig(dof=6), anchor_of(flight))
    assert a.dof == 6
    R_err = Rotation.from_matrix(a.T_world_vio[:3, :3] @ T_true[:3, :3].T).magnitude()
    assert R_err < 0.02
    assert np.linalg.norm(a.T_world_vio[:3, 3] - T_true[:3, 3]) < 0.3


def test_little_horizontal_motion_takes_the_yaw_from_the_attitude(tmp_path):
    root, vio, T_true = _flight(tmp_path / "log", 4, extent_m=0.6)
    flight = FlightLog.open(root)
    a = estimate_alignment(flight, vio, AlignConfig(), anchor_of(flight))
    assert a.yaw_source == "attitude"
    assert abs(np.angle(np.exp(1j * (_yaw(a.T_world_vio) - _yaw(T_true))))) < 0.02


def test_no_telemetry_falls_back_to_the_vio_frame(tmp_path):
    root, vio, _ = _flight(tmp_path / "log", 5, telemetry=False)
    flight = FlightLog.open(root)
    a = estimate_alignment(flight, vio, AlignConfig(), anchor_of(flight))
    assert a.source == "vio" and not a.georeferenced
    assert np.array_equal(a.T_world_vio, np.eye(4))
    assert "no telemetry" in a.note and "nothing is georeferenced" in a.note
    assert a.apply(vio) is vio
    with pytest.raises(LogError, match="telemetry"):
        estimate_alignment(flight, vio, AlignConfig(mode="telemetry"), anchor_of(flight))


def test_bad_lever_arm_names_the_file(tmp_path):
    root, vio, _ = _flight(tmp_path / "log", 6)
    meta = (root / "meta.yaml").read_text().replace("- 0.12", "- east")
    (root / "meta.yaml").write_text(meta)
    flight = FlightLog.open(root)
    with pytest.raises(LogError, match=r"meta\.yaml"):
        estimate_alignment(flight, vio, AlignConfig(), anchor_of(flight))
