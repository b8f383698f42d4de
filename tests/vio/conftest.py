"""Fixtures of the VIO tests: synthetic scenarios and short copies of EuRoC micro."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from flightlog import FlightLog, FlightLogWriter


@pytest.fixture(autouse=True)
def _one_blas_thread():
    """The filter's small matrices run fastest on one BLAS thread (and the CI machine is shared)."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def copy_log(
    src: Path,
    dst: Path,
    *,
    n_frames: int | None = None,
    skip_frames: set[int] = frozenset(),
    imu_filter=None,
    frame_hook=None,
) -> Path:
    """Copy an EuRoC log with FlightLogWriter: the first n_frames stereo frames (less skip_frames),
    the IMU over their span (through `imu_filter(t, gyro, accel) -> rows` to alter it).
    `frame_hook(i, t_ns, writer)` may write extra rows after frame i."""
    log = FlightLog.open(src)
    pairs = log.stereo_pairs()
    pairs = pairs[:n_frames] if n_frames else pairs
    cams = {"cam0": log.camera("cam0"), "cam1": log.camera("cam1")}
    imu = log.imu
    t0, t1 = pairs[0].t_ns, pairs[-1].t_ns + 20_000_000
    keep = (imu.t_ns >= t0 - 10_000_000) & (imu.t_ns <= t1)
    rows = list(zip(imu.t_ns[keep].tolist(), imu.gyro_rad_s[keep], imu.accel_m_s2[keep], strict=True))
    if imu_filter is not None:
        rows = imu_filter(rows)
    import cv2

    with FlightLogWriter(dst, cams, log.imu_calibration) as w:
        for t, g, a in rows:
            w.write_imu(t, g, a)
        for i, p in enumerate(pairs):
            if i in skip_frames:
                continue
            w.write_frame(p.t_ns, {"cam0": cv2.imread(str(p.left), 0), "cam1": cv2.imread(str(p.right), 0)})
            if frame_hook is not None:
                frame_hook(i, p.t_ns, w)
    for name in ("groundtruth_20hz.tum",):
        if (log.root / name).is_file():
            (dst / name).write_text((log.root / name).read_text())
    return dst


@pytest.fixture(scope="session")
def log_copier():
    """`copy_log` (above) for the tests: altered copies of a log written with FlightLogWriter."""
    return copy_log


@pytest.fixture(scope="session")
def euroc_short(euroc_micro: Path, tmp_path_factory) -> Path:
    """The first 40 stereo frames (2 s) of EuRoC micro, written with FlightLogWriter."""
    return copy_log(euroc_micro, tmp_path_factory.mktemp("euroc_short") / "log", n_frames=40)


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


class StillStart:
    """Wraps sim's ScriptedTrajectory: still for `still_s`, then eases into the motion over `ramp_s`
    by an exact time warp t -> tau(t) (so the IMU the recorder derives stays consistent)."""

    def __init__(self, traj, still_s: float, ramp_s: float):
        self.traj, self.still_s, self.ramp_s = traj, still_s, ramp_s

    def _tau(self, t: float) -> tuple[float, float, float]:
        x = (t - self.still_s) / self.ramp_s
        if x <= 0:
            return 0.0, 0.0, 0.0
        if x >= 1:
            return self.ramp_s * 0.5 + (t - self.still_s - self.ramp_s), 1.0, 0.0
        return (
            self.ramp_s * (x**6 - 3 * x**5 + 2.5 * x**4),
            6 * x**5 - 15 * x**4 + 10 * x**3,
            (30 * x**4 - 60 * x**3 + 30 * x**2) / self.ramp_s,
        )

    def snapshot(self, t_ns: int):
        from dataclasses import replace

        t0 = self.traj.t0_ns
        tau, d1, d2 = self._tau((t_ns - t0) * 1e-9)
        s = self.traj.snapshot(t0 + round(tau * 1e9))
        v, g = s.vehicle, s.gimbal
        veh = replace(
            v,
            v_world=v.v_world * d1,
            a_world=v.a_world * d1**2 + v.v_world * d2,
            omega_body=v.omega_body * d1,
            alpha_body=v.alpha_body * d1**2 + v.omega_body * d2,
        )
        gim = replace(g, pitch_rate_rad_s=g.pitch_rate_rad_s * d1, yaw_rate_rad_s=g.yaw_rate_rad_s * d1)
        return replace(s, t_ns=int(t_ns), vehicle=veh, gimbal=gim)

    def run(self, listener, duration_s: float, step_s: float = 0.0025) -> None:
        step_ns = round(step_s * 1e9)
        for k in range(round(duration_s / step_s) + 1):
            listener(self.snapshot(self.traj.t0_ns + k * step_ns))


@pytest.fixture(scope="session")
def sim_flight(tmp_path_factory) -> Path:
    """A short simulated flight rendered by sim/ at half resolution (376x240): 1.5 s still, then
    a 1.5 s ramp into a sweep in front of a pier face, 7 s in all."""
    import re

    from sim.recording import FlightRecorder, RecorderConfig
    from sim.sensors.camera import PinholeRadtan, StereoConfig
    from sim.sensors.trajectory import ScriptedTrajectory
    from sim.world import BridgeWorld

    world = BridgeWorld()
    face = next(f for f in world.faces if re.fullmatch(r"pier\d+/-x", f.name))
    traj = ScriptedTrajectory.facing(
        face.to_world(np.array(face.size_u_m / 2), np.array(2.5)), face.normal, 2.0, 1.0
    )
    full = StereoConfig()

    def half(c: PinholeRadtan) -> PinholeRadtan:
        fu, fv, cu, cv = c.intrinsics
        return PinholeRadtan(
            intrinsics=(fu / 2, fv / 2, (cu + 0.5) / 2 - 0.5, (cv + 0.5) / 2 - 0.5), distortion=c.distortion
        )

    stereo = full.model_copy(
        update={"resolution": (376, 240), "cam0": half(full.cam0), "cam1": half(full.cam1)}
    )
    root = tmp_path_factory.mktemp("sim_flight") / "log"
    with FlightRecorder(world, root, RecorderConfig(seed=3, stereo=stereo, truth_cameras=())) as rec:
        StillStart(traj, 1.5, 1.5).run(rec, 7.0)
    return root
