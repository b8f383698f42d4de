"""Sensor calibration as EuRoC/ASL `sensor.yaml` files (cameras and IMU).

`T_BS` is the sensor pose in the body (IMU) frame: p_body = T_BS @ p_sensor,
so for a camera it is `T_body_cam`. Intrinsics follow EuRoC: [fu, fv, cu, cv],
radial-tangential distortion [k1, k2, p1, p2] (OpenCV's order).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from flightlog.errors import LogError

_YAML_DIRECTIVE = re.compile(r"^%YAML[: ]?[0-9.]*\s*$", re.MULTILINE)


def read_sensor_yaml(path: Path | str) -> dict:
    """Parse an ASL sensor.yaml (OpenCV's `%YAML:1.0` header is accepted)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise LogError(path, f"cannot read sensor file ({exc.strerror})") from exc
    try:
        data = yaml.safe_load(_YAML_DIRECTIVE.sub("", text))
    except yaml.YAMLError as exc:
        raise LogError(path, f"not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise LogError(path, "expected a mapping of sensor fields")
    return data


def _matrix(path: Path, data: dict, key: str) -> np.ndarray:
    node = data.get(key)
    if node is None:
        raise LogError(path, f"missing field '{key}'")
    try:
        rows, cols = int(node["rows"]), int(node["cols"])
        mat = np.asarray(node["data"], dtype=np.float64).reshape(rows, cols)
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(path, f"field '{key}' is not a rows/cols/data matrix: {exc}") from exc
    if not np.all(np.isfinite(mat)):
        raise LogError(path, f"field '{key}' has non-finite values")
    return mat


def _floats(path: Path, data: dict, key: str, n: int | None = None) -> tuple[float, ...]:
    if key not in data:
        raise LogError(path, f"missing field '{key}'")
    try:
        vals = tuple(float(v) for v in data[key])
    except (TypeError, ValueError) as exc:
        raise LogError(path, f"field '{key}' must be a list of numbers") from exc
    if n is not None and len(vals) != n:
        raise LogError(path, f"field '{key}' must have {n} values, has {len(vals)}")
    if not all(np.isfinite(vals)):
        raise LogError(path, f"field '{key}' has non-finite values")
    return vals


def _number(path: Path, data: dict, key: str) -> float:
    try:
        val = float(data[key])
    except KeyError as exc:
        raise LogError(path, f"missing field '{key}'") from exc
    except (TypeError, ValueError) as exc:
        raise LogError(path, f"field '{key}' must be a number") from exc
    if not np.isfinite(val):
        raise LogError(path, f"field '{key}' is not finite")
    return val


def _matrix_node(mat: np.ndarray) -> dict:
    return {"cols": int(mat.shape[1]), "rows": int(mat.shape[0]), "data": [float(v) for v in mat.ravel()]}


def _write_yaml(path: Path | str, data: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    body = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    path.write_text("%YAML:1.0\n" + body)


@dataclass
class CameraCalibration:
    """A pinhole camera with radial-tangential distortion, as in EuRoC's cam sensor.yaml."""

    T_body_cam: np.ndarray
    resolution: tuple[int, int]  # (width, height) in pixels
    intrinsics: tuple[float, float, float, float]  # fu, fv, cu, cv in pixels
    distortion_coefficients: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)  # k1, k2, p1, p2
    distortion_model: str = "radial-tangential"
    camera_model: str = "pinhole"
    rate_hz: float = 20.0
    comment: str = ""

    @property
    def width(self) -> int:
        return int(self.resolution[0])

    @property
    def height(self) -> int:
        return int(self.resolution[1])

    @property
    def K(self) -> np.ndarray:
        fu, fv, cu, cv = self.intrinsics
        return np.array([[fu, 0.0, cu], [0.0, fv, cv], [0.0, 0.0, 1.0]])

    @property
    def dist(self) -> np.ndarray:
        """OpenCV distortion vector (k1, k2, p1, p2)."""
        return np.asarray(self.distortion_coefficients, dtype=np.float64)

    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Distorted pixel coordinates (N, 2) of points (N, 3) in the camera frame (z > 0)."""
        import cv2

        p_cam = np.ascontiguousarray(np.asarray(p_cam, dtype=np.float64).reshape(-1, 3))
        if len(p_cam) == 0:
            return np.zeros((0, 2))
        px, _ = cv2.projectPoints(p_cam, np.zeros(3), np.zeros(3), self.K, self.dist)
        return px.reshape(-1, 2)

    def undistort_normalized(self, px: np.ndarray) -> np.ndarray:
        """Normalised image coordinates (x/z, y/z) (N, 2) of distorted pixels (N, 2)."""
        import cv2

        px = np.ascontiguousarray(np.asarray(px, dtype=np.float64).reshape(-1, 1, 2))
        if len(px) == 0:
            return np.zeros((0, 2))
        return cv2.undistortPoints(px, self.K, self.dist).reshape(-1, 2)

    @classmethod
    def from_yaml(cls, path: Path | str) -> CameraCalibration:
        path = Path(path)
        data = read_sensor_yaml(path)
        model = str(data.get("camera_model", "pinhole"))
        if model != "pinhole":
            raise LogError(path, f"camera_model '{model}' is not supported (only pinhole)")
        dist_model = str(data.get("distortion_model", "radial-tangential"))
        if dist_model not in ("radial-tangential", "radtan", "none"):
            raise LogError(path, f"distortion_model '{dist_model}' is not supported (radial-tangential)")
        T = _matrix(path, data, "T_BS")
        if T.shape != (4, 4):
            raise LogError(path, "field 'T_BS' must be 4x4")
        res = _floats(path, data, "resolution", 2)
        if res[0] <= 0 or res[1] <= 0:
            raise LogError(path, "field 'resolution' must be positive")
        dist = _floats(path, data, "distortion_coefficients") if dist_model != "none" else (0.0,) * 4
        return cls(
            T_body_cam=T,
            resolution=(int(res[0]), int(res[1])),
            intrinsics=_floats(path, data, "intrinsics", 4),  # type: ignore[arg-type]
            distortion_coefficients=dist,
            distortion_model="radial-tangential",
            rate_hz=_number(path, data, "rate_hz") if "rate_hz" in data else 20.0,
            comment=str(data.get("comment", "")),
        )

    def to_yaml(self, path: Path | str) -> None:
        _write_yaml(
            path,
            {
                "sensor_type": "camera",
                "comment": self.comment,
                "T_BS": _matrix_node(np.asarray(self.T_body_cam)),
                "rate_hz": float(self.rate_hz),
                "resolution": [int(self.resolution[0]), int(self.resolution[1])],
                "camera_model": self.camera_model,
                "intrinsics": [float(v) for v in self.intrinsics],
                "distortion_model": self.distortion_model,
                "distortion_coefficients": [float(v) for v in self.distortion_coefficients],
            },
        )


@dataclass
class ImuCalibration:
    """IMU noise figures (continuous-time densities) as in EuRoC's imu0/sensor.yaml."""

    gyroscope_noise_density: float = 1.6968e-04  # rad / s / sqrt(Hz)
    gyroscope_random_walk: float = 1.9393e-05  # rad / s^2 / sqrt(Hz)
    accelerometer_noise_density: float = 2.0e-3  # m / s^2 / sqrt(Hz)
    accelerometer_random_walk: float = 3.0e-3  # m / s^3 / sqrt(Hz)
    rate_hz: float = 200.0
    T_body_imu: np.ndarray = field(default_factory=lambda: np.eye(4))
    comment: str = ""

    @classmethod
    def from_yaml(cls, path: Path | str) -> ImuCalibration:
        path = Path(path)
        data = read_sensor_yaml(path)
        T = _matrix(path, data, "T_BS") if "T_BS" in data else np.eye(4)
        return cls(
            gyroscope_noise_density=_number(path, data, "gyroscope_noise_density"),
            gyroscope_random_walk=_number(path, data, "gyroscope_random_walk"),
            accelerometer_noise_density=_number(path, data, "accelerometer_noise_density"),
            accelerometer_random_walk=_number(path, data, "accelerometer_random_walk"),
            rate_hz=_number(path, data, "rate_hz"),
            T_body_imu=T,
            comment=str(data.get("comment", "")),
        )

    def to_yaml(self, path: Path | str) -> None:
        _write_yaml(
            path,
            {
                "sensor_type": "imu",
                "comment": self.comment,
                "T_BS": _matrix_node(np.asarray(self.T_body_imu)),
                "rate_hz": float(self.rate_hz),
                "gyroscope_noise_density": float(self.gyroscope_noise_density),
                "gyroscope_random_walk": float(self.gyroscope_random_walk),
                "accelerometer_noise_density": float(self.accelerometer_noise_density),
                "accelerometer_random_walk": float(self.accelerometer_random_walk),
            },
        )
