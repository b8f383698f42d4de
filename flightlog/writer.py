"""Writing flight logs in the EuRoC/ASL layout while flying, crash-safe.

Every image is written to a temporary name and renamed into place before its
row is appended to data.csv, and every row is flushed at once: if the process
is killed, the log reads back up to the last complete frame (a cut last line
is skipped by the reader).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import IO

import numpy as np
import yaml

from flightlog.calibration import CameraCalibration, ImuCalibration, _write_yaml
from flightlog.defects import DefectsTruth
from flightlog.reader import DEFAULT_DEPTH_SCALE_PER_M

IMU_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)
GROUNDTRUTH_HEADER = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
    "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
    "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
    "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]"
)
IMAGE_HEADER = "#timestamp [ns],filename"
GIMBAL_HEADER = "#timestamp [ns],roll [rad],pitch [rad],yaw [rad]"


@dataclass
class TelemetryRecord:
    """One telemetry sample as the autopilot reports it (positions in the local ENU world frame)."""

    timestamp: int  # ns
    lat_deg: float = float("nan")
    lon_deg: float = float("nan")
    alt_amsl_m: float = float("nan")
    x_enu_m: float = float("nan")
    y_enu_m: float = float("nan")
    z_enu_m: float = float("nan")
    vx_enu_m_s: float = float("nan")
    vy_enu_m_s: float = float("nan")
    vz_enu_m_s: float = float("nan")
    roll_rad: float = float("nan")
    pitch_rad: float = float("nan")
    yaw_enu_rad: float = float("nan")  # heading as an ENU angle (0 = east, counter-clockwise)
    battery_voltage_v: float = float("nan")
    battery_remaining_pct: float = float("nan")
    mode: str = ""
    armed: int = 0
    gps_fix_type: int = 0
    satellites: int = 0
    mission_seq: int = -1


TELEMETRY_HEADER = "#" + ",".join(f.name for f in fields(TelemetryRecord))


class _CsvAppender:
    """A data.csv opened for appending; each row is flushed when written."""

    def __init__(self, path: Path, header: str):
        path.parent.mkdir(parents=True, exist_ok=True)
        new = not path.exists() or path.stat().st_size == 0
        self._f: IO[str] = path.open("a", buffering=1)
        if new:
            self._f.write(header + "\n")
            self._f.flush()

    def row(self, values: Sequence[object]) -> None:
        self._f.write(",".join(_fmt(v) for v in values) + "\n")
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def _fmt(v: object) -> str:
    if isinstance(v, float | np.floating):
        return repr(float(v))
    return str(v)


def _write_image_atomic(path: Path, image: np.ndarray, params: list[int] | None = None) -> None:
    import cv2

    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    if not cv2.imwrite(str(tmp), image, params or []):
        raise OSError(f"{path}: could not write image")
    os.replace(tmp, path)


class FlightLogWriter:
    """Writes one flight log. Use as a context manager or call `close()`."""

    def __init__(
        self,
        root: Path | str,
        cameras: Mapping[str, CameraCalibration],
        imu: ImuCalibration,
        meta: Mapping[str, object] | None = None,
        *,
        depth_scale_per_m: float = DEFAULT_DEPTH_SCALE_PER_M,
        png_compression: int = 1,
    ):
        self.root = Path(root)
        self.mav0 = self.root / "mav0"
        if (self.mav0 / "imu0" / "data.csv").exists():
            raise FileExistsError(f"{self.root}: a flight log already exists here")
        self.mav0.mkdir(parents=True, exist_ok=True)
        self.cameras = dict(cameras)
        self.depth_scale_per_m = float(depth_scale_per_m)
        self._png = [int(__import__("cv2").IMWRITE_PNG_COMPRESSION), int(png_compression)]
        self._csv: dict[str, _CsvAppender] = {}
        self._meta: dict[str, object] = dict(meta or {})
        for name, cal in self.cameras.items():
            cal.to_yaml(self.mav0 / name / "sensor.yaml")
            (self.mav0 / name / "data").mkdir(parents=True, exist_ok=True)
        imu.to_yaml(self.mav0 / "imu0" / "sensor.yaml")
        self._imu = self._appender("imu0", IMU_HEADER)
        self.write_meta()

    def _appender(self, name: str, header: str) -> _CsvAppender:
        if name not in self._csv:
            self._csv[name] = _CsvAppender(self.mav0 / name / "data.csv", header)
        return self._csv[name]

    # ------------------------------------------------------------------ rows
    def write_imu(self, t_ns: int, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray) -> None:
        self._imu.row([int(t_ns), *map(float, gyro_rad_s), *map(float, accel_m_s2)])

    def write_frame(
        self,
        t_ns: int,
        images: Mapping[str, np.ndarray],
        depth_m: Mapping[str, np.ndarray] | None = None,
        labels: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        """Images (uint8 gray) per camera name; optional ground-truth depth (float m) and class ids."""
        t_ns = int(t_ns)
        fname = f"{t_ns}.png"
        for cam, img in images.items():
            if cam not in self.cameras:
                raise KeyError(f"unknown camera '{cam}' (log has {sorted(self.cameras)})")
            _write_image_atomic(self.mav0 / cam / "data" / fname, np.asarray(img, dtype=np.uint8), self._png)
        for cam, depth in (depth_m or {}).items():
            name = "depth" + cam.removeprefix("cam")
            self._ensure_extra(
                name,
                {
                    "sensor_type": "depth",
                    "camera": cam,
                    "depth_scale_per_m": self.depth_scale_per_m,
                    "comment": "z-depth along the optical axis; 0 = no surface or out of range",
                },
            )
            counts = np.clip(np.round(np.nan_to_num(depth, nan=0.0) * self.depth_scale_per_m), 0, 65535)
            counts[np.asarray(depth) * self.depth_scale_per_m > 65535] = 0
            _write_image_atomic(self.mav0 / name / "data" / fname, counts.astype(np.uint16), self._png)
            self._appender(name, IMAGE_HEADER).row([t_ns, fname])
        for cam, lab in (labels or {}).items():
            name = "label" + cam.removeprefix("cam")
            self._ensure_extra(
                name, {"sensor_type": "labels", "camera": cam, "classes": ["no_defect", "crack", "spalling"]}
            )
            _write_image_atomic(self.mav0 / name / "data" / fname, np.asarray(lab, dtype=np.uint8), self._png)
            self._appender(name, IMAGE_HEADER).row([t_ns, fname])
        # Camera rows last: a frame is listed only once all its files are in place.
        for cam in images:
            self._appender(cam, IMAGE_HEADER).row([t_ns, fname])

    def _ensure_extra(self, name: str, sensor: dict) -> None:
        folder = self.mav0 / name
        if not (folder / "sensor.yaml").exists():
            (folder / "data").mkdir(parents=True, exist_ok=True)
            _write_yaml(folder / "sensor.yaml", sensor)

    def write_groundtruth(
        self,
        t_ns: int,
        p_world_body: np.ndarray,
        q_world_body: np.ndarray,
        v_world: np.ndarray,
        gyro_bias: np.ndarray,
        accel_bias: np.ndarray,
    ) -> None:
        """One EuRoC ground-truth row; q_world_body is (w, x, y, z)."""
        w = self._appender("state_groundtruth_estimate0", GROUNDTRUTH_HEADER)
        w.row(
            [
                int(t_ns),
                *map(float, p_world_body),
                *map(float, q_world_body),
                *map(float, v_world),
                *map(float, gyro_bias),
                *map(float, accel_bias),
            ]
        )

    def write_gimbal(self, t_ns: int, roll_rad: float, pitch_rad: float, yaw_rad: float) -> None:
        """Sensor-head angles relative to the vehicle body (pitch positive up, yaw counter-clockwise)."""
        self._appender("gimbal0", GIMBAL_HEADER).row(
            [int(t_ns), float(roll_rad), float(pitch_rad), float(yaw_rad)]
        )

    def write_telemetry(self, record: TelemetryRecord) -> None:
        self._appender("telemetry", TELEMETRY_HEADER).row(list(asdict(record).values()))

    # ----------------------------------------------------------------- files
    def write_defects(self, truth: DefectsTruth) -> None:
        truth.to_json(self.root / "defects_gt.json")

    def write_file(self, name: str, content: str | bytes) -> Path:
        """A file beside mav0 (mission.plan, structure.yaml, ...), written atomically."""
        path = self.root / name
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(content.encode() if isinstance(content, str) else content)
        os.replace(tmp, path)
        return path

    def update_meta(self, **values: object) -> None:
        self._meta.update(values)
        self.write_meta()

    def write_meta(self) -> None:
        self.write_file("meta.yaml", yaml.safe_dump(_plain(self._meta), sort_keys=False))

    def close(self) -> None:
        for w in self._csv.values():
            w.close()
        self._csv.clear()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _plain(obj: object) -> object:
    """YAML-safe copy (numpy scalars and arrays become Python values)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj
