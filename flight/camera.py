"""The inspection camera as the planner sees it: pinhole intrinsics with radial-tangential lens
distortion, resolution, gimbal limits.

The camera sits on the sensor head, which the 2-axis gimbal holds at roll 0: its optical
axis points along the head's forward axis, pitched by the gimbal (positive up) and yawed with
the vehicle. `R_world_cam(yaw, pitch)` gives the OpenCV camera frame (x right, y down,
z forward) in the world ENU frame.

The lens distortion matters for the ground sample distance: a wide-angle lens with barrel
distortion (the EuRoC VI-Sensor's k1 = -0.28) squeezes a wide field into the image, so its
edge pixels cover up to twice the surface of its central ones. `project` gives pixels and
their Jacobian through the distortion; `sharp_half_extent_m` the part of the image, on a
surface seen square-on, where one pixel is at most the target GSD: the planner spaces its
passes by that part, not by the whole image.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

from flightlog import CameraCalibration

# Head frame FLU (x forward, y left, z up) -> camera frame (x right, y down, z forward).
R_HEAD_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


SHARP_SCAN_SAMPLES = 400  # samples along each image half-axis when finding the sharp part


class PlanningCamera(BaseModel):
    """Intrinsics in pixels, radial-tangential distortion (OpenCV's k1, k2, p1, p2), image size,
    gimbal limits."""

    model_config = ConfigDict(extra="forbid")

    name: str = "camera"
    width_px: int = Field(gt=0)
    height_px: int = Field(gt=0)
    fx_px: float = Field(gt=0)
    fy_px: float = Field(gt=0)
    cx_px: float | None = None  # default: image centre
    cy_px: float | None = None
    distortion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # k1, k2, p1, p2
    gimbal_pitch_min_deg: float = Field(-90.0, ge=-180.0, le=180.0)
    gimbal_pitch_max_deg: float = Field(90.0, ge=-180.0, le=180.0)
    min_trigger_interval_s: float = Field(0.0, ge=0.0)  # fastest the camera can take pictures

    @property
    def f_px(self) -> float:
        """The smaller focal length (the conservative one for GSD)."""
        return min(self.fx_px, self.fy_px)

    @property
    def principal_point(self) -> tuple[float, float]:
        cx = self.cx_px if self.cx_px is not None else self.width_px / 2.0
        cy = self.cy_px if self.cy_px is not None else self.height_px / 2.0
        return cx, cy

    def standoff_for_gsd(self, gsd_m: float) -> float:
        """Distance (m) to a fronto-parallel surface at which one pixel covers `gsd_m`."""
        return gsd_m * self.f_px

    def gsd_at(self, distance_m: float) -> float:
        """Ground sample distance (m/px) on a fronto-parallel surface at `distance_m`."""
        return distance_m / self.f_px

    def footprint_m(self, distance_m: float) -> tuple[float, float]:
        """(width, height) in m covered on a fronto-parallel surface at `distance_m` (pinhole)."""
        return self.width_px * distance_m / self.fx_px, self.height_px * distance_m / self.fy_px

    # ------------------------------------------------------------- projection
    def distort(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distorted normalised coordinates of undistorted ones, and the (K, 2, 2) Jacobian
        d(distorted)/d(undistorted)."""
        k1, k2, p1, p2 = self.distortion
        x, y = np.asarray(xn, dtype=np.float64), np.asarray(yn, dtype=np.float64)
        r2 = x * x + y * y
        radial = 1.0 + k1 * r2 + k2 * r2 * r2
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        dradial = 2.0 * k1 + 4.0 * k2 * r2  # d(radial)/d(r2) x 2
        J = np.empty((*x.shape, 2, 2))
        J[..., 0, 0] = radial + x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
        J[..., 0, 1] = x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        J[..., 1, 0] = x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        J[..., 1, 1] = radial + y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
        return xd, yd, J

    def project(self, p_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates (u, v) of camera-frame points (K, 3) with z > 0, the (K, 2, 3)
        Jacobian d(u, v)/d(p_cam), and whether each point lands inside the image where the
        distortion model is valid (the radial mapping still increasing)."""
        p = np.asarray(p_cam, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2]
        xn, yn = p[:, 0] / z, p[:, 1] / z
        xd, yd, D = self.distort(xn, yn)
        cx, cy = self.principal_point
        u = self.fx_px * xd + cx
        v = self.fy_px * yd + cy
        A = np.zeros((len(z), 2, 3))  # d(xn, yn)/d(p_cam)
        A[:, 0, 0] = 1.0 / z
        A[:, 0, 2] = -xn / z
        A[:, 1, 1] = 1.0 / z
        A[:, 1, 2] = -yn / z
        J = np.array([[self.fx_px, 0.0], [0.0, self.fy_px]]) @ D @ A
        k1, k2, _, _ = self.distortion
        r2 = xn * xn + yn * yn
        monotonic = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2 > 0.05
        inside = (u >= 0) & (u < self.width_px) & (v >= 0) & (v < self.height_px) & monotonic & (z > 0)
        return u, v, J, inside

    def undistort(self, u: np.ndarray, v: np.ndarray, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
        """Undistorted normalised coordinates of pixels (fixed-point iteration)."""
        cx, cy = self.principal_point
        xd = (np.asarray(u, dtype=np.float64) - cx) / self.fx_px
        yd = (np.asarray(v, dtype=np.float64) - cy) / self.fy_px
        x, y = xd.copy(), yd.copy()
        for _ in range(iterations):
            ex, ey, _ = self.distort(x, y)
            x, y = x - (ex - xd), y - (ey - yd)
        return x, y

    def max_ray_factor(self) -> float:
        """Largest (1 + xn^2 + yn^2)^0.5 x distortion scale over the image: a view at range r
        sees nothing finer than r / (f x this)."""
        u, v = np.meshgrid(np.linspace(0, self.width_px, 17), np.linspace(0, self.height_px, 11))
        x, y = self.undistort(u.ravel(), v.ravel())
        _, _, D = self.distort(x, y)
        s_max = np.linalg.svd(D, compute_uv=False)[:, 0]
        return float(np.max(np.sqrt(1.0 + x * x + y * y) * np.maximum(s_max, 1.0)))

    def gsd_on_plane(self, xn: np.ndarray, yn: np.ndarray, distance_m: float) -> np.ndarray:
        """Worst pixel footprint (m) on a fronto-parallel plane at `distance_m`, at undistorted
        normalised image coordinates (xn, yn)."""
        _, _, D = self.distort(xn, yn)
        J = np.array([[self.fx_px, 0.0], [0.0, self.fy_px]]) @ D / distance_m
        s_min = np.linalg.svd(J, compute_uv=False)[..., -1]
        with np.errstate(divide="ignore"):
            return np.where(s_min > 0, 1.0 / s_min, np.inf)

    def sharp_half_extent_m(self, distance_m: float, gsd_m: float) -> tuple[float, float]:
        """Half-width and half-height (m) of the part of the image, on a fronto-parallel surface
        at `distance_m`, seen at or below `gsd_m` per pixel: measured from the principal point
        along the image axes, the shorter side of each. (0, 0) when even the centre is too coarse."""
        out = []
        cx, cy = self.principal_point
        for axis, (f, sides) in enumerate(
            ((self.fx_px, (cx, self.width_px - cx)), (self.fy_px, (cy, self.height_px - cy)))
        ):
            # the undistorted normalised half-extent of the image along this axis, padded: the
            # image edge is found by projecting
            t = np.linspace(0.0, 2.5 * max(sides) / f, SHARP_SCAN_SAMPLES)
            ext = []
            for sign in (1.0, -1.0):
                xn = sign * t if axis == 0 else np.zeros_like(t)
                yn = sign * t if axis == 1 else np.zeros_like(t)
                pts = np.column_stack([xn, yn, np.ones_like(t)])
                _, _, _, inside = self.project(pts)
                ok = inside & (self.gsd_on_plane(xn, yn, distance_m) <= gsd_m * (1 + 1e-9))
                bad = np.flatnonzero(~ok)
                last = (bad[0] - 1) if len(bad) else len(t) - 1
                ext.append(float(t[last]) * distance_m if last >= 0 else 0.0)
            out.append(min(ext))
        return out[0], out[1]

    def sharp_footprint_m(self, distance_m: float, gsd_m: float) -> tuple[float, float]:
        """(width, height) of `sharp_half_extent_m`'s part: what one image covers at the GSD."""
        w, h = self.sharp_half_extent_m(distance_m, gsd_m)
        return 2.0 * w, 2.0 * h

    def half_fov_rad(self) -> tuple[float, float]:
        """Smallest horizontal and vertical half angles of view about the optical axis."""
        cx, cy = self.principal_point
        hx = min(cx, self.width_px - cx) / self.fx_px
        hy = min(cy, self.height_px - cy) / self.fy_px
        return float(np.arctan(hx)), float(np.arctan(hy))

    def clamp_pitch(self, pitch_rad: float) -> float:
        lo, hi = np.radians(self.gimbal_pitch_min_deg), np.radians(self.gimbal_pitch_max_deg)
        return float(np.clip(pitch_rad, lo, hi))

    def pitch_in_limits(self, pitch_rad: float, tol_rad: float = 1e-6) -> bool:
        lo, hi = np.radians(self.gimbal_pitch_min_deg), np.radians(self.gimbal_pitch_max_deg)
        return bool(lo - tol_rad <= pitch_rad <= hi + tol_rad)

    @property
    def K(self) -> np.ndarray:
        cx, cy = self.principal_point
        return np.array([[self.fx_px, 0.0, cx], [0.0, self.fy_px, cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_calibration(
        cls, cal: CameraCalibration, name: str = "camera", **limits: float
    ) -> PlanningCamera:
        fu, fv, cu, cv = cal.intrinsics
        dist = tuple(float(d) for d in cal.distortion_coefficients)
        if len(dist) != 4:
            raise ValueError(f"camera '{name}': expected 4 radial-tangential coefficients, got {len(dist)}")
        return cls(
            name=name,
            width_px=cal.width,
            height_px=cal.height,
            fx_px=fu,
            fy_px=fv,
            cx_px=cu,
            cy_px=cv,
            distortion=dist,
            **limits,
        )

    @classmethod
    def from_sensor_yaml(cls, path: Path | str, **limits: float) -> PlanningCamera:
        """An EuRoC/ASL camera sensor.yaml (e.g. a flight log's mav0/cam0/sensor.yaml)."""
        return cls.from_calibration(CameraCalibration.from_yaml(path), name=Path(path).parent.name, **limits)


def sim_stereo_camera() -> PlanningCamera:
    """The simulator's EuRoC-like stereo camera (cam0 of EuRoC MAV: 752x480, f about 458 px,
    its barrel distortion included)."""
    return PlanningCamera(
        name="sim-stereo-752x480",
        width_px=752,
        height_px=480,
        fx_px=458.654,
        fy_px=457.296,
        cx_px=367.215,
        cy_px=248.375,
        distortion=(-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05),
        min_trigger_interval_s=0.05,
    )


def inspection_20mp_camera() -> PlanningCamera:
    """A typical 20 MP inspection camera: 1-inch sensor (13.2 x 8.8 mm), 8.8 mm lens,
    5472 x 3648 px, so f = 3648 px (e.g. the DJI Phantom 4 Pro / Zenmuse X5S class)."""
    return PlanningCamera(
        name="inspection-20mp",
        width_px=5472,
        height_px=3648,
        fx_px=3648.0,
        fy_px=3648.0,
        min_trigger_interval_s=0.5,
    )


CAMERA_PRESETS = {"sim": sim_stereo_camera, "inspection-20mp": inspection_20mp_camera}


def camera_from_name(spec: str) -> PlanningCamera:
    """A preset name ('sim', 'inspection-20mp'), a sensor.yaml, or a PlanningCamera YAML."""
    if spec in CAMERA_PRESETS:
        return CAMERA_PRESETS[spec]()
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"camera '{spec}': not a preset ({', '.join(CAMERA_PRESETS)}) nor a file")
    import yaml

    from flightlog import read_sensor_yaml

    data = read_sensor_yaml(path)
    if "intrinsics" in data:
        return PlanningCamera.from_sensor_yaml(path)
    try:
        return PlanningCamera.model_validate(yaml.safe_load(path.read_text()))
    except Exception as exc:
        raise ValueError(f"{path}: not a camera description: {exc}") from exc


def R_world_head(yaw_rad: float | np.ndarray, pitch_rad: float | np.ndarray) -> Rotation:
    """Sensor-head FLU frame in the world ENU frame: yaw about z (ENU, counter-clockwise from
    east), then pitch about the head's left axis (positive up), roll 0."""
    yaw = np.atleast_1d(np.asarray(yaw_rad, dtype=np.float64))
    pitch = np.atleast_1d(np.asarray(pitch_rad, dtype=np.float64))
    yaw, pitch = np.broadcast_arrays(yaw, pitch)
    return Rotation.from_euler("ZY", np.stack([yaw, -pitch], axis=1))


def R_world_cam(yaw_rad: float | np.ndarray, pitch_rad: float | np.ndarray) -> np.ndarray:
    """(N, 3, 3) camera (OpenCV) axes in the world frame for head yaw/pitch."""
    return R_world_head(yaw_rad, pitch_rad).as_matrix() @ R_HEAD_CAM


def look_direction(yaw_rad: float | np.ndarray, pitch_rad: float | np.ndarray) -> np.ndarray:
    """(N, 3) unit optical axis in the world frame."""
    yaw = np.atleast_1d(np.asarray(yaw_rad, dtype=np.float64))
    pitch = np.atleast_1d(np.asarray(pitch_rad, dtype=np.float64))
    return np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=-1)


def yaw_pitch_towards(d_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Head yaw and pitch (rad) that point the optical axis along directions (N, 3).
    Straight up or down keeps yaw 0 (any yaw would do)."""
    d = np.asarray(d_world, dtype=np.float64).reshape(-1, 3)
    horiz = np.hypot(d[:, 0], d[:, 1])
    yaw = np.where(horiz > 1e-9, np.arctan2(d[:, 1], d[:, 0]), 0.0)
    pitch = np.arctan2(d[:, 2], horiz)
    return yaw, pitch
