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
