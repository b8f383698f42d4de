"""Simulated inspection scans for registration tests and benchmarks: the sensor head flies a
lawn-mower pattern in front of one vertical face of the simulated bridge (sim/), facing it, and
the stereo pair, ground-truth depth and labels, poses and defects are written as a flight log."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from flightlog import FlightLogWriter, ImuCalibration, Trajectory, write_tum


@dataclass
class FaceScan:
    """A rectangle on a vertical face: centre (world), outward normal, width along the face, height."""

    centre_world: tuple[float, float, float]
    normal_world: tuple[float, float, float]
    width_m: float
    height_m: float
    standoff_m: float = 1.5
    step_m: float = 0.25  # between frames along a row
    row_step_m: float = 0.7
    rate_hz: float = 20.0


@dataclass
class ScanTelemetry:
    """The autopilot's view of the scan (mav0/telemetry): GPS/EKF positions of the vehicle centre,
    `pivot_in_body_m` behind the head (meta.yaml `head`), with a constant bias and white noise,
    attitude with a heading error; `rate_per_frame` samples per camera frame."""

    rate_per_frame: int = 4
    sigma_m: float = 0.3
    bias_m: tuple[float, float, float] = (0.4, -0.3, 0.2)
    yaw_sigma_rad: float = 0.01
    pivot_in_body_m: tuple[float, float, float] = (0.12, 0.0, -0.08)
    outliers: int = 2  # gross GPS outliers (10 m)
    bad_fix: int = 3  # samples without a 3D fix


def _in_scope(d, min_spall_extent_m: float, min_crack_width_m: float) -> bool:
    if d.kind == "spalling":
        return d.extent_m >= min_spall_extent_m
    return (d.max_width_m or 0.0) >= min_crack_width_m


def _defect_points(d) -> np.ndarray:
    if d.kind == "spalling":
        return np.asarray(d.outline_world, float).reshape(-1, 3)
    return np.concatenate([np.asarray(p, float).reshape(-1, 3) for p in d.polylines_world])


def best_face_scan(
    truth,
    kind: str,
    width_m: float = 1.4,
    height_m: float = 1.4,
    min_spall_extent_m: float = 0.05,
    min_crack_width_m: float = 0.001,
    **scan_args,
) -> tuple[FaceScan, list[str]]:
    """The scan window on a vertical face that holds the most measurable defects of `kind` (spalls
    whole, cracks more than half): (scan, ids of the defects inside). Found from the world's
    defects_gt, so it follows the world's layout and seed."""
    steps = np.linspace(-0.5, 0.5, 5)
    best: tuple[tuple, FaceScan, list[str]] | None = None
    todo = [d for d in truth.defects if _in_scope(d, min_spall_extent_m, min_crack_width_m)]
    for c in todo:
        n = np.asarray(c.normal_world, float)
        if c.kind != kind or abs(n[2]) > 0.3:
            continue
        n = n / np.linalg.norm(n)
        along = np.cross([0.0, 0.0, 1.0], n)
        along /= np.linalg.norm(along)
        for du in steps * width_m:
            for dz in steps * height_m:
                centre = np.asarray(c.centroid_world, float) + du * along + [0.0, 0.0, dz]
                inside, area = [], 0.0
                for d in todo:
                    if d.kind != kind or d.element != c.element or np.dot(d.normal_world, n) < 0.9:
                        continue
                    q = _defect_points(d) - centre
                    ok = (np.abs(q @ along) <= width_m / 2) & (np.abs(q[:, 2]) <= height_m / 2)
                    if ok.all() if kind == "spalling" else ok.mean() > 0.5:
                        inside.append(d.id)
                        area += d.area_m2
                score = (len(inside), area, -abs(du) - abs(dz))
                if best is None or score > best[0]:
                    c3, n3 = tuple(map(float, centre)), tuple(map(float, n))
                    scan = FaceScan(c3, n3, width_m, height_m, **scan_args)
                    best = (score, scan, inside)
    if best is None:
        raise ValueError(f"no measurable {kind} on a vertical face of this world")
    return best[1], best[2]


def scan_poses(scan: FaceScan) -> np.ndarray:
    """(N, 4, 4) T_world_head of the lawn-mower pattern (head FLU: x towards the face, z up)."""
    n = np.asarray(scan.normal_world, float)
    n /= np.linalg.norm(n)
    along = np.cross([0.0, 0.0, 1.0], n)
    along /= np.linalg.norm(along)
    R = Rotation.from_euler("z", np.arctan2(-n[1], -n[0])).as_matrix()
    rows = np.arange(-scan.height_m / 2, scan.height_m / 2 + 1e-9, scan.row_step_m)
    cols = np.arange(-scan.width_m / 2, scan.width_m / 2 + 1e-9, scan.step_m)
    out = []
    for k, z in enumerate(rows):
        for s in cols if k % 2 == 0 else cols[::-1]:
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = np.asarray(scan.centre_world) + scan.standoff_m * n + s * along + [0.0, 0.0, z]
            out.append(T)
    return np.asarray(out)


DEFAULT_TELEMETRY = ScanTelemetry()


def write_telemetry(w, t_ns: np.ndarray, poses: np.ndarray, anchor, tel: ScanTelemetry, seed: int) -> None:
    """Telemetry and gimbal rows of the scan (head poses `poses` at `t_ns`); the head's heading is the
    vehicle's (gimbal yaw 0), roll and pitch 0 (hover)."""
    import pymap3d

    from flightlog import TelemetryRecord

    rng = np.random.default_rng(seed + 7)
    n = (len(t_ns) - 1) * tel.rate_per_frame + 1
    t = np.linspace(t_ns[0], t_ns[-1], n).astype(np.int64)
    p_head = np.stack([np.interp(t, t_ns, poses[:, i, 3]) for i in range(3)], axis=1)
    yaw = np.interp(t, t_ns, np.unwrap(Rotation.from_matrix(poses[:, :3, :3]).as_euler("ZYX")[:, 0]))
    p_vehicle = p_head - Rotation.from_euler("z", yaw[:, None]).apply(np.asarray(tel.pivot_in_body_m))
    p_gps = p_vehicle + np.asarray(tel.bias_m) + rng.normal(0.0, tel.sigma_m, (n, 3))
    fix = np.full(n, 3)
    bad = rng.choice(n, tel.outliers + tel.bad_fix, replace=False)
    p_gps[bad[: tel.outliers]] += rng.normal(0.0, 10.0, (tel.outliers, 3))
    fix[bad[tel.outliers :]] = 1
    lat, lon, alt = pymap3d.enu2geodetic(*p_gps.T, anchor.lat_deg, anchor.lon_deg, anchor.alt_m)
    yaw_meas = yaw + rng.normal(0.0, tel.yaw_sigma_rad, n)
    for k in range(n):
        w.write_telemetry(
            TelemetryRecord(
                timestamp=int(t[k]),
                lat_deg=float(lat[k]),
                lon_deg=float(lon[k]),
                alt_amsl_m=float(alt[k]),
                x_enu_m=float(p_vehicle[k, 0]),
                y_enu_m=float(p_vehicle[k, 1]),
                z_enu_m=float(p_vehicle[k, 2]),
                roll_rad=0.0,
                pitch_rad=0.0,
                yaw_enu_rad=float(yaw_meas[k]),
                battery_voltage_v=16.0 - 0.1 * k / n,
                battery_remaining_pct=90.0 - k / n,
                mode="AUTO",
                armed=1,
                gps_fix_type=int(fix[k]),
                satellites=12,
            )
        )
    for k in range(len(t_ns)):
        w.write_gimbal(int(t_ns[k]), 0.0, 0.0, 0.0)


def write_scan_log(
    world,
    scan: FaceScan,
    out: Path,
    seed: int = 0,
    progress=None,
    telemetry: ScanTelemetry | None = DEFAULT_TELEMETRY,
) -> tuple[Path, Path]:
    """Render the scan into the flight log `out` (with the autopilot's telemetry unless `telemetry` is
    None); returns (log folder, TUM ground-truth trajectory)."""
    from sim.sensors.renderer import StereoRenderer

    out = Path(out)
    renderer = StereoRenderer(world, seed=seed, threads=2)
    anchor = world.config.anchor
    meta = {
        "simulator": "bench/registration_scans",
        "seed": seed,
        "world": world.config.name,
        "anchor": {"lat_deg": anchor.lat_deg, "lon_deg": anchor.lon_deg, "alt_m": anchor.alt_m},
    }
    if telemetry is not None:
        meta["head"] = {"pivot_in_body_m": list(telemetry.pivot_in_body_m)}
    poses = scan_poses(scan)
    t0 = 1_700_000_000_000_000_000
    dt = round(1e9 / scan.rate_hz)
    t_ns = t0 + dt * np.arange(len(poses), dtype=np.int64)
    try:
        with FlightLogWriter(out, renderer.calibrations, ImuCalibration(), meta) as w:
            for t, T in zip(t_ns, poses, strict=True):
                views = renderer.render(T)
                w.write_frame(
                    int(t),
                    {c: v.image for c, v in views.items()},
                    {c: v.depth_m for c, v in views.items()},
                    {c: v.labels for c, v in views.items()},
                )
                q = Rotation.from_matrix(T[:3, :3]).as_quat(scalar_first=True)
                w.write_groundtruth(int(t), T[:3, 3], q, np.zeros(3), np.zeros(3), np.zeros(3))
                w.write_imu(int(t), np.zeros(3), np.array([0.0, 0.0, 9.81]))
                if progress is not None:
                    progress()
            w.write_defects(world.defects_truth())
            if telemetry is not None:
                write_telemetry(w, t_ns, poses, anchor, telemetry, seed)
    finally:
        renderer.close()
    traj = Trajectory.from_matrices(t_ns, poses)
    tum = out / "groundtruth.tum"
    write_tum(tum, traj)
    return out, tum


def small_outputs(out: Path, seed: int = 0) -> Path:
    """A registration output folder of a three-frame scan of a spall (ground-truth depth, oracle
    evidence) in `out`/outputs, its log in `out`/log: input for the review and report tests."""
    from registration import RegistrationConfig, register, write_outputs
    from sim.world import BridgeWorld, WorldConfig

    world = BridgeWorld(WorldConfig.for_seed(seed))
    scan, _ = best_face_scan(world.defects_truth(), "spalling", 0.5, 0.3)
    log_dir, tum = write_scan_log(world, scan, Path(out) / "log", seed=seed)
    cfg = RegistrationConfig()
    cfg.depth.source = "groundtruth"
    cfg.align.mode = "trajectory"  # too short for the telemetry; the ground truth is in the world
    result = register(log_dir, tum, "oracle", cfg)
    write_outputs(Path(out) / "outputs", result, {"trajectory": str(tum)})
    return Path(out) / "outputs"
