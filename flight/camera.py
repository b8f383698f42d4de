"""The inspection camera as the planner sees it: pinhole intrinsics, resolution, gimbal limits.

The camera sits on the sensor head, which the 2-axis gimbal holds at roll 0: its optical
axis points along the head's forward axis, pitched by the gimbal (positive up) and yawed with
the vehicle. `R_world_cam(yaw, pitch)` gives the OpenCV camera frame (x right, y down,
z forward) in the world ENU frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

from flightlog import CameraCalibration

# Head frame FLU (x forward, y left, z up) -> camera frame (x right, y down, z forward).
R_HEAD_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class PlanningCamera(BaseModel):
    """Intrinsics in pixels (distortion is ignored for planning), image size, gimbal limits."""

    model_config = ConfigDict(extra="forbid")

    name: str = "camera"
    width_px: int = Field(gt=0)
    height_px: int = Field(gt=0)
    fx_px: float = Field(gt=0)
    fy_px: float = Field(gt=0)
    cx_px: float | None = None  # default: image centre
    cy_px: float | None = None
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
        """(width, height) in m covered on a fronto-parallel surface at `distance_m`."""
        return self.width_px * distance_m / self.fx_px, self.height_px * distance_m / self.fy_px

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
        return cls(
            name=name,
            width_px=cal.width,
            height_px=cal.height,
            fx_px=fu,
            fy_px=fv,
            cx_px=cu,
            cy_px=cv,
            **limits,
        )

    @classmethod
    def from_sensor_yaml(cls, path: Path | str, **limits: float) -> PlanningCamera:
        """An EuRoC/ASL camera sensor.yaml (e.g. a flight log's mav0/cam0/sensor.yaml)."""
        return cls.from_calibration(CameraCalibration.from_yaml(path), name=Path(path).parent.name, **limits)


def sim_stereo_camera() -> PlanningCamera:
    """The simulator's EuRoC-like stereo camera (cam0 of EuRoC MAV: 752x480, f about 458 px)."""
    return PlanningCamera(
        name="sim-stereo-752x480",
        width_px=752,
        height_px=480,
        fx_px=458.654,
        fy_px=457.296,
        cx_px=367.215,
        cy_px=248.375,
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
