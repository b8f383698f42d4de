"""Running the VIO over a flight log: a stream of estimates (`run_iter`) or a whole result (`run`).

IMU samples and stereo frames are fed in time order exactly as a live system would see
them (no look-ahead beyond the IMU sample that follows each frame). Problems the log
reader found (missing images, NaN or repeated samples, cut lines) are copied into the
warnings; frames whose image cannot be read are warned about and skipped.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from flightlog import FlightLog, LogError, read_gray
from vio.estimate import VioEstimate
from vio.options import VioOptions
from vio.pipeline import StereoVio
from vio.result import VioResult
from vio.warnings import VioWarning, VioWarnings


def open_vio(log: FlightLog, options: VioOptions | None = None) -> StereoVio:
    """A StereoVio configured from the log's sensor.yaml files."""
    options = options or VioOptions()
    for name in (options.left_camera, options.right_camera):
        if name not in log.camera_names:
            raise LogError(log.mav0 / name, f"camera '{name}' not in this log (has {log.camera_names})")
    return StereoVio.from_calibration(
        log.camera(options.left_camera), log.camera(options.right_camera), log.imu_calibration, options
    )


def run_iter(
    log: FlightLog | Path | str,
    options: VioOptions | None = None,
    *,
    vio: StereoVio | None = None,
    on_frame=None,
) -> Iterator[VioEstimate]:
    """Yield one estimate per processed stereo frame of `log` (a live-style stream).

    `on_frame(i, n)` is called before each frame (for progress display). Pass `vio` to keep
    access to its warnings and internals.
    """
    log = log if isinstance(log, FlightLog) else FlightLog.open(log)
    options = options or VioOptions()
    vio = vio or open_vio(log, options)
    imu = log.imu
    pairs = log.stereo_pairs(options.left_camera, options.right_camera, options.stereo_tolerance_ns)
    _copy_log_issues(log, vio.warnings)
    if not pairs:
        raise LogError(log.mav0 / options.left_camera, "no stereo frames with both images present")
    lead_ns = int(abs(options.calibration.time_offset_s) * 1e9) + int(options.propagation.max_imu_gap_s * 1e9)
    k = 0
    n_imu = len(imu)
    for i, pair in enumerate(pairs):
        if on_frame is not None:
            on_frame(i, len(pairs))
        t_start, cpu_start = time.perf_counter(), time.process_time()
        t_feed = pair.t_ns + lead_ns
        while k < n_imu and imu.t_ns[k] <= t_feed:
            vio.feed_imu(int(imu.t_ns[k]), imu.gyro_rad_s[k], imu.accel_m_s2[k])
            k += 1
        if k < n_imu:  # one sample past the frame, so propagation can interpolate up to it
            vio.feed_imu(int(imu.t_ns[k]), imu.gyro_rad_s[k], imu.accel_m_s2[k])
            k += 1
        t0 = time.perf_counter()
        try:
            left, right = read_gray(pair.left), read_gray(pair.right)
        except LogError as exc:
            vio.warnings.add("unreadable_image", pair.t_ns, f"{exc}; frame skipped")
            continue
        io_ms = (time.perf_counter() - t0) * 1e3
        est = vio.feed_stereo(pair.t_ns, left, right)
        if est is None:
            continue
        est.timings_ms["io_ms"] = io_ms
        est.timings_ms["total_ms"] = (time.perf_counter() - t_start) * 1e3  # IMU feed, read, track, filter
        est.timings_ms["cpu_ms"] = (time.process_time() - cpu_start) * 1e3  # the same in CPU time
        yield est


def run(
    log: FlightLog | Path | str, options: VioOptions | None = None, *, progress: bool = False
) -> VioResult:
    """Run over the whole log; `progress` shows a rich progress bar."""
    log = log if isinstance(log, FlightLog) else FlightLog.open(log)
    options = options or VioOptions()
    vio = open_vio(log, options)
    pairs_t = np.array(
        [
            p.t_ns
            for p in log.stereo_pairs(options.left_camera, options.right_camera, options.stereo_tolerance_ns)
        ],
        dtype=np.int64,
    )
    estimates: list[VioEstimate] = []
    if progress:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(
            TextColumn("[bold]vio[/] {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
            transient=True,
        ) as bar:
            task = bar.add_task(log.root.name, total=len(pairs_t))
            for est in run_iter(log, options, vio=vio, on_frame=lambda i, n: bar.update(task, completed=i)):
                estimates.append(est)
    else:
        estimates = list(run_iter(log, options, vio=vio))
    duration = float(pairs_t[-1] - pairs_t[0]) * 1e-9 if len(pairs_t) > 1 else 0.0
    vio.filter.record_window()
    return VioResult(
        estimates,
        vio.warnings,
        frames_in=len(pairs_t),
        duration_s=duration,
        smoothed=dict(vio.filter.smoothed),
    )


def _copy_log_issues(log: FlightLog, warnings: VioWarnings) -> None:
    """The reader's issues (already logged by flightlog) become VIO warnings too."""
    for issue in log.issues:
        warnings.append(VioWarning(f"log_{issue.kind}", issue.t_ns, str(issue)))


def run_dead_reckoning(log: FlightLog | Path | str, options: VioOptions | None = None) -> VioResult:
    """IMU-only dead reckoning with the VIO's own initialisation and propagation (a baseline).

    The filter gets featureless frames at the stereo timestamps: same static initialisation,
    same RK4 propagation and covariance, no visual or zero-velocity update."""
    from vio.features import FrameFeatures

    log = log if isinstance(log, FlightLog) else FlightLog.open(log)
    options = (options or VioOptions()).model_copy(deep=True)
    options.zupt.enabled = False
    vio = open_vio(log, options)
    imu = log.imu
    t_frames = np.array(
        [
            p.t_ns
            for p in log.stereo_pairs(options.left_camera, options.right_camera, options.stereo_tolerance_ns)
        ],
        dtype=np.int64,
    )
    _copy_log_issues(log, vio.warnings)
    estimates: list[VioEstimate] = []
    k, n_imu = 0, len(imu)
    empty = np.zeros((0, 2))
    for t_frame in t_frames.tolist():
        t0, c0 = time.perf_counter(), time.process_time()
        while k < n_imu and imu.t_ns[k] <= t_frame + int(options.propagation.max_imu_gap_s * 1e9):
            vio.feed_imu(int(imu.t_ns[k]), imu.gyro_rad_s[k], imu.accel_m_s2[k])
            k += 1
        est = vio.filter.feed_frame(FrameFeatures(t_frame, np.zeros(0, np.int64), empty, empty))
        if est is not None:
            est.timings_ms["total_ms"] = (time.perf_counter() - t0) * 1e3
            est.timings_ms["cpu_ms"] = (time.process_time() - c0) * 1e3
            estimates.append(est)
    duration = float(t_frames[-1] - t_frames[0]) * 1e-9 if len(t_frames) > 1 else 0.0
    return VioResult(estimates, vio.warnings, frames_in=len(t_frames), duration_s=duration)
