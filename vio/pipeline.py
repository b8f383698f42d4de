"""The live VIO: stereo front end plus MSCKF, fed with IMU samples and stereo images."""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from flightlog import CameraCalibration, ImuCalibration
from vio.camera import StereoRig
from vio.estimate import VioEstimate
from vio.estimator import StereoMsckf
from vio.frontend import StereoTracker
from vio.options import VioOptions
from vio.propagator import ImuNoise
from vio.warnings import VioWarnings


def imu_noise_from(calibration: ImuCalibration, options: VioOptions) -> ImuNoise:
    """Noise densities from sensor.yaml, overridden by the options where they are set."""
    o = options.imu
    return ImuNoise(
        o.gyroscope_noise_density or calibration.gyroscope_noise_density,
        o.gyroscope_random_walk or calibration.gyroscope_random_walk,
        o.accelerometer_noise_density or calibration.accelerometer_noise_density,
        o.accelerometer_random_walk or calibration.accelerometer_random_walk,
    )


class StereoVio:
    """Feed `feed_imu` and `feed_stereo` in time order; `feed_stereo` returns the frame's estimate."""

    def __init__(self, rig: StereoRig, noise: ImuNoise, options: VioOptions | None = None):
        self.options = options or VioOptions()
        self.warnings = VioWarnings()
        self.rig = rig
        self.tracker = StereoTracker(rig, self.options.frontend)
        self.filter = StereoMsckf(rig, noise, self.options, self.warnings)
        self._last_frame_t: int | None = None

    @classmethod
    def from_calibration(
        cls,
        left: CameraCalibration,
        right: CameraCalibration,
        imu: ImuCalibration,
        options: VioOptions | None = None,
    ) -> StereoVio:
        options = options or VioOptions()
        return cls(StereoRig.from_calibration(left, right, imu), imu_noise_from(imu, options), options)

    def feed_imu(self, t_ns: int, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray) -> bool:
        return self.filter.feed_imu(t_ns, gyro_rad_s, accel_m_s2)

    def feed_stereo(self, t_ns: int, left: np.ndarray, right: np.ndarray) -> VioEstimate | None:
        """Track features in the new stereo frame and update the filter."""
        t_ns = int(t_ns)
        if self._last_frame_t is not None and t_ns <= self._last_frame_t:
            kind = "duplicate_frame" if t_ns == self._last_frame_t else "frame_out_of_order"
            self.warnings.add(
                kind, t_ns, f"frame time does not increase (previous {self._last_frame_t}); skipped"
            )
            return None
        if left.shape[:2] != (self.rig.cam0.height, self.rig.cam0.width) or right.shape[:2] != (
            self.rig.cam1.height,
            self.rig.cam1.width,
        ):
            self.warnings.add(
                "image_size",
                t_ns,
                f"image sizes {left.shape[:2]}/{right.shape[:2]} do not match the calibration; frame skipped",
            )
            return None
        t0 = time.perf_counter()
        R_prior = self._rotation_prior(t_ns)
        frame = self.tracker.process(t_ns, left, right, R_prior)
        frontend_ms = (time.perf_counter() - t0) * 1e3
        self._last_frame_t = t_ns
        est = self.filter.feed_frame(frame)
        if est is not None:
            est.timings_ms = {"frontend_ms": frontend_ms, **self.tracker.timings_ms, **est.timings_ms}
        return est

    def _rotation_prior(self, t_ns: int) -> np.ndarray | None:
        """Rotation of cam0 from the last frame to this one, integrated from the gyro."""
        if self._last_frame_t is None:
            return None
        buf = self.filter.imu_buffer
        samples = buf.samples_covering(self._last_frame_t, t_ns)
        if len(samples) < 2:
            return None
        bias = self.filter.state.imu.gyro_bias_rad_s if self.filter.state is not None else np.zeros(3)
        t = np.clip(samples.t_ns, self._last_frame_t, t_ns)
        dt = np.diff(t).astype(np.float64) * 1e-9
        w = 0.5 * (samples.gyro_rad_s[1:] + samples.gyro_rad_s[:-1]) - bias
        R_prev_cur = np.eye(3)
        for dR in Rotation.from_rotvec(w * dt[:, None]).as_matrix():
            R_prev_cur = R_prev_cur @ dR
        R_ic = self.filter.state.R_imu_cam0 if self.filter.state is not None else self.rig.T_imu_cam0[:3, :3]
        return R_ic.T @ R_prev_cur.T @ R_ic
