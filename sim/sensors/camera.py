"""The stereo camera on the sensor head: calibration (EuRoC-like) and per-pixel rays.

Rays are cast through the inverse of the radial-tangential distortion, so the
rendered image is distorted exactly as its sensor.yaml says. The head frame is
the log's body frame (the head IMU, FLU: x along the optical axes); each
camera's `T_BS` = `T_head_cam` is constant.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

from flightlog import CameraCalibration

# Camera axes (OpenCV: x right, y down, z forward) in the head frame (x forward, y left, z up).
R_HEAD_CAM_NOMINAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PinholeRadtan(_Model):
    intrinsics: tuple[float, float, float, float]  # fu, fv, cu, cv (px)
    distortion: tuple[float, float, float, float]  # k1, k2, p1, p2


class ExposureConfig(_Model):
    """Auto-exposure and sensor noise (a global-shutter CMOS like the MT9V034 of the VI-Sensor)."""

    auto: bool = True
    target_dn: float = Field(105.0, gt=0, lt=255)
    exposure_s: tuple[float, float] = (2e-5, 0.008)  # limits of the exposure time
    gain: tuple[float, float] = (1.0, 4.0)
    fixed_exposure_s: float = 0.003  # when auto is off
    dn_per_radiance_s: float = (
        60000.0  # DN at gain 1 per (radiance x second); radiance of sunlit concrete ~0.5
    )
    adapt_rate: float = Field(0.5, gt=0.0, le=1.0)  # fraction of the log-exposure error corrected per frame
    metering_centre: float = Field(0.5, gt=0.0, le=1.0)  # side of the centre window, share of the image
    metering_centre_weight: float = Field(3.0, ge=0.0)  # centre window weight against the whole image
    max_saturated_fraction: float = Field(0.03, ge=0.0, le=1.0)
    full_well_e: float = Field(6000.0, gt=0)  # electrons at 255 DN, gain 1
    read_noise_e: float = Field(5.0, ge=0)
    vignetting: float = Field(0.25, ge=0.0, le=1.0)  # light lost in the corners (cos^4-like falloff, scaled)
    noise: bool = True


class StereoConfig(_Model):
    """Default: the EuRoC VI-Sensor's intrinsics, 0.11 m baseline, 752x480 at 20 Hz, global shutter."""

    resolution: tuple[int, int] = (752, 480)
    rate_hz: float = Field(20.0, gt=0)
    cam0: PinholeRadtan = PinholeRadtan(
        intrinsics=(458.654, 457.296, 367.215, 248.375),
        distortion=(-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05),
    )
    cam1: PinholeRadtan = PinholeRadtan(
        intrinsics=(457.587, 456.134, 379.999, 255.238),
        distortion=(-0.28368365, 0.07451284, -0.00010473, -3.55590700e-05),
    )
    baseline_m: float = Field(0.11, gt=0)
    cam_forward_m: float = 0.03  # optical centres ahead of the head IMU
    cam_up_m: float = 0.01
    # Small mounting errors (rotation vectors, rad), known exactly through T_BS as in a calibrated rig.
    cam0_misalignment_rad: tuple[float, float, float] = (0.002, -0.003, 0.001)
    cam1_misalignment_rad: tuple[float, float, float] = (-0.001, 0.0025, 0.003)
    motion_blur: bool = False
    max_blur_samples: int = Field(5, ge=1)
    # Rays are cast through the corners of blocks this many pixels wide and interpolated exactly inside
    # blocks that see one plane unobstructed (sim.sensors.raycast); 1: cast every pixel.
    cast_block_px: int = Field(6, ge=1, le=64)
    exposure: ExposureConfig = Field(default_factory=ExposureConfig)

    def scaled(self, factor: float) -> StereoConfig:
        """The same cameras at `factor` times the resolution (same field of view and distortion): a
        cheaper render for quick runs (0.5: a quarter of the rays)."""
        w, h = round(self.resolution[0] * factor), round(self.resolution[1] * factor)
        sx, sy = w / self.resolution[0], h / self.resolution[1]

        def scale(c: PinholeRadtan) -> PinholeRadtan:
            fu, fv, cu, cv = c.intrinsics  # pixel centres: (c + 0.5) scales
            return PinholeRadtan(
                intrinsics=(fu * sx, fv * sy, (cu + 0.5) * sx - 0.5, (cv + 0.5) * sy - 0.5),
                distortion=c.distortion,
            )

        return self.model_copy(
            update={"resolution": (w, h), "cam0": scale(self.cam0), "cam1": scale(self.cam1)}
        )

    def calibrations(self) -> dict[str, CameraCalibration]:
        """cam0 (left) and cam1 (right) with T_BS = T_head_cam."""
        out = {}
        for name, cam, side, mis in (
            ("cam0", self.cam0, 1.0, self.cam0_misalignment_rad),
            ("cam1", self.cam1, -1.0, self.cam1_misalignment_rad),
        ):
            T = np.eye(4)
            T[:3, :3] = R_HEAD_CAM_NOMINAL @ Rotation.from_rotvec(mis).as_matrix()
            T[:3, 3] = [self.cam_forward_m, side * self.baseline_m / 2, self.cam_up_m]
            out[name] = CameraCalibration(
                T_body_cam=T,
                resolution=tuple(self.resolution),
                intrinsics=cam.intrinsics,
                distortion_coefficients=cam.distortion,
                rate_hz=self.rate_hz,
                comment=f"bridgescan simulated {'left' if side > 0 else 'right'} camera, global shutter",
            )
        return out


class CameraRays:
    """Unit ray directions (camera frame) of every pixel centre, row-major, and their angular size."""

    def __init__(self, calib: CameraCalibration, iterations: int = 40):
        import cv2

        self.calib = calib
        w, h = calib.width, calib.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        px = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, iterations, 1e-12)
        xy = cv2.undistortPoints(px, calib.K, calib.dist, R=None, P=None, criteria=crit).reshape(-1, 2)
        d = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        self.dirs_cam = d  # (H*W, 3) float64
        self.dirs_cam32 = np.ascontiguousarray(d, dtype=np.float32).reshape(-1, 1, 3)  # for cv2.transform
        # Angular size of a pixel: the angle to the neighbouring pixel's ray.
        grid = d.reshape(h, w, 3)
        dx = np.linalg.norm(np.diff(grid, axis=1), axis=2)
        dy = np.linalg.norm(np.diff(grid, axis=0), axis=2)
        ax = np.concatenate([dx, dx[:, -1:]], axis=1)
        ay = np.concatenate([dy, dy[-1:, :]], axis=0)
        self.pixel_angle_rad = np.sqrt(ax * ay).ravel().astype(np.float32)
        self.z = d[:, 2].astype(np.float32)  # depth along the optical axis per unit ray length

    def vignetting(self, strength: float) -> np.ndarray:
        """Relative illumination per pixel (1 on the axis), cos^4 of the ray angle blended by strength."""
        c4 = self.z.astype(np.float64) ** 4
        c4 /= c4.max()
        return (1.0 - strength * (1.0 - c4) / max(1.0 - c4.min(), 1e-9)).astype(np.float32)
