"""Reading flight logs in the EuRoC/ASL layout (ours and real datasets).

    LOG/mav0/cam0, cam1        png images, data.csv, sensor.yaml
    LOG/mav0/imu0              data.csv, sensor.yaml
    LOG/mav0/state_groundtruth_estimate0/data.csv   (simulated logs; optional)
    LOG/mav0/depth0, depth1    ground-truth depth, uint16 png (sensor.yaml: depth_scale_per_m)
    LOG/mav0/label0, label1    ground-truth defect class per pixel, uint8 png (flightlog.DEFECT_CLASSES)
    LOG/mav0/gimbal0/data.csv  sensor-head angles relative to the vehicle
    LOG/mav0/telemetry/data.csv  MAVLink telemetry
    LOG/meta.yaml, LOG/mission.plan, LOG/structure.yaml, LOG/defects_gt.json

Recoverable problems (missing image, NaN sample, repeated timestamp, cut last
line) are collected in `FlightLog.issues` and logged; unusable input raises
`LogError` naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml

from flightlog.calibration import CameraCalibration, ImuCalibration, read_sensor_yaml
from flightlog.defects import DefectsTruth
from flightlog.errors import IssueList, LogError
from flightlog.tables import parse_numeric, read_named_table, read_rows
from flightlog.trajectory import Trajectory, read_tum

DEFAULT_DEPTH_SCALE_PER_M = 5000.0  # TUM RGB-D convention: 0.2 mm per count, 13.1 m range


def read_gray(path: Path | str) -> np.ndarray:
    """An 8-bit grayscale image; LogError naming the file if it is missing or unreadable."""
    import cv2

    path = Path(path)
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        reason = "missing" if not path.exists() else "unreadable or corrupt"
        raise LogError(path, f"image {reason}")
    return img


@dataclass
class ImageStream:
    """Timestamped image files of one folder (cam0, depth0, label0, ...)."""

    name: str
    folder: Path  # LOG/mav0/<name>
    t_ns: np.ndarray  # (N,) int64, strictly increasing
    filenames: list[str]

    def __len__(self) -> int:
        return len(self.t_ns)

    def path(self, i: int) -> Path:
        return self.folder / "data" / self.filenames[i]

    def index_of(self, t_ns: int, tolerance_ns: int = 0) -> int | None:
        """Index of the image at `t_ns` (within the tolerance), or None."""
        i = int(np.searchsorted(self.t_ns, t_ns))
        near = [j for j in (i - 1, i) if 0 <= j < len(self.t_ns)]
        if not near:
            return None
        best = min(near, key=lambda j: abs(int(self.t_ns[j]) - t_ns))
        return best if abs(int(self.t_ns[best]) - t_ns) <= tolerance_ns else None

    def read(self, i: int) -> np.ndarray:
        return read_gray(self.path(i))


@dataclass
class ImuData:
    t_ns: np.ndarray  # (N,) int64
    gyro_rad_s: np.ndarray  # (N, 3) angular velocity of the IMU in its own frame
    accel_m_s2: np.ndarray  # (N, 3) specific force in the IMU frame

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass
class GroundTruth:
    """EuRoC state_groundtruth_estimate0: body (IMU) pose, velocity and biases."""

    trajectory: Trajectory
    v_world: np.ndarray | None = None  # (N, 3) m/s
    gyro_bias: np.ndarray | None = None  # (N, 3) rad/s
    accel_bias: np.ndarray | None = None  # (N, 3) m/s^2


@dataclass
class StereoPair:
    t_ns: int
    left: Path
    right: Path


class FlightLog:
    """A flight log folder. Open with `FlightLog.open(path)` (the folder holding mav0, or mav0 itself)."""

    def __init__(self, root: Path):
        self.root = root
        self.mav0 = root / "mav0"
        self.issues = IssueList()

    @classmethod
    def open(cls, path: Path | str) -> FlightLog:
        path = Path(path)
        if path.name == "mav0" and path.is_dir():
            path = path.parent
        if not path.is_dir():
            raise LogError(path, "flight log folder not found")
        if not (path / "mav0").is_dir():
            raise LogError(path, "not an EuRoC/ASL log: no 'mav0' folder inside")
        log = cls(path)
        if not (log.mav0 / "imu0" / "data.csv").is_file():
            raise LogError(log.mav0 / "imu0" / "data.csv", "IMU data file not found")
        if not (log.mav0 / "cam0" / "data.csv").is_file():
            raise LogError(log.mav0 / "cam0" / "data.csv", "camera data file not found")
        return log

    # ---------------------------------------------------------------- sensors
    @property
    def camera_names(self) -> list[str]:
        return sorted(p.name for p in self.mav0.glob("cam[0-9]*") if (p / "data.csv").is_file())

    def camera(self, name: str = "cam0") -> CameraCalibration:
        return self._camera_calibrations[name]

    @cached_property
    def _camera_calibrations(self) -> dict[str, CameraCalibration]:
        out = {}
        for name in self.camera_names:
            yaml_path = self.mav0 / name / "sensor.yaml"
            if not yaml_path.is_file():
                raise LogError(yaml_path, "camera calibration file not found")
            out[name] = CameraCalibration.from_yaml(yaml_path)
        return out

    @cached_property
    def imu_calibration(self) -> ImuCalibration:
        path = self.mav0 / "imu0" / "sensor.yaml"
        if not path.is_file():
            raise LogError(path, "IMU calibration file not found")
        return ImuCalibration.from_yaml(path)

    @cached_property
    def imu(self) -> ImuData:
        path = self.mav0 / "imu0" / "data.csv"
        rows = read_rows(path, 7, self.issues)
        t, vals = parse_numeric(path, rows, self.issues, what="IMU sample")
        return ImuData(t, vals[:, 0:3], vals[:, 3:6])

    def images(self, name: str = "cam0") -> ImageStream:
        """The image stream of `name`; listed files that do not exist are reported and left out."""
        if name not in self._streams:
            self._streams[name] = self._read_stream(name)
        return self._streams[name]

    @cached_property
    def _streams(self) -> dict[str, ImageStream]:
        return {}

    def _read_stream(self, name: str) -> ImageStream:
        folder = self.mav0 / name
        path = folder / "data.csv"
        if not path.is_file():
            raise LogError(path, "image list not found")
        rows = read_rows(path, 2, self.issues)
        t_list, files = [], []
        last = None
        present = set(p.name for p in (folder / "data").iterdir()) if (folder / "data").is_dir() else set()
        for t_str, fname in rows:
            try:
                t = int(t_str)
            except ValueError:
                self.issues.add("malformed_line", path, f"timestamp {t_str!r} is not an integer; skipped")
                continue
            if last is not None and t <= last:
                kind = "duplicate_timestamp" if t == last else "non_monotonic"
                self.issues.add(kind, path, f"{name} frame time does not increase; skipped", t)
                continue
            if fname not in present:
                self.issues.add(
                    "missing_image", folder / "data" / fname, f"{name} image listed but missing", t
                )
                continue
            t_list.append(t)
            files.append(fname)
            last = t
        return ImageStream(name, folder, np.asarray(t_list, dtype=np.int64), files)

    def stereo_pairs(
        self, left: str = "cam0", right: str = "cam1", tolerance_ns: int = 1_000_000
    ) -> list[StereoPair]:
        """Frames present in both cameras (EuRoC cameras share timestamps)."""
        ls, rs = self.images(left), self.images(right)
        pairs = []
        for i, t in enumerate(ls.t_ns):
            j = rs.index_of(int(t), tolerance_ns)
            if j is None:
                self.issues.add(
                    "unpaired_frame", ls.path(i), f"no {right} image for this {left} frame", int(t)
                )
                continue
            pairs.append(StereoPair(int(t), ls.path(i), rs.path(j)))
        return pairs

    # ----------------------------------------------------------- ground truth
    @property
    def has_groundtruth(self) -> bool:
        return (self.mav0 / "state_groundtruth_estimate0" / "data.csv").is_file() or any(
            self.root.glob("groundtruth*.tum")
        )

    @cached_property
    def groundtruth(self) -> GroundTruth:
        """Ground truth from state_groundtruth_estimate0/data.csv, else the best-covering groundtruth*.tum."""
        path = self.mav0 / "state_groundtruth_estimate0" / "data.csv"
        if path.is_file():
            rows = read_rows(path, 17, self.issues, min_cols=8)
            full = [r for r in rows if len(r) == 17]
            if full and len(full) == len(rows):
                t, v = parse_numeric(path, full, self.issues, what="ground-truth pose")
                traj = Trajectory(t, v[:, 0:3], v[:, 3:7])
                return GroundTruth(traj, v[:, 7:10], v[:, 10:13], v[:, 13:16])
            t, v = parse_numeric(path, [r[:8] for r in rows], self.issues, what="ground-truth pose")
            return GroundTruth(Trajectory(t, v[:, 0:3], v[:, 3:7]))
        candidates = sorted(self.root.glob("groundtruth*.tum"))
        if not candidates:
            raise LogError(self.mav0 / "state_groundtruth_estimate0", "this log has no ground truth")
        t_img = self.images("cam0").t_ns

        def coverage(p: Path) -> float:
            tr = read_tum(p)
            return float(np.mean((t_img >= tr.t_ns[0]) & (t_img <= tr.t_ns[-1]))) if len(t_img) else 0.0

        best = max(candidates, key=coverage)
        return GroundTruth(read_tum(best))

    # ----------------------------------------------------------------- extras
    def depth_stream(self, cam: str = "cam0") -> ImageStream | None:
        name = "depth" + cam.removeprefix("cam")
        return self.images(name) if (self.mav0 / name / "data.csv").is_file() else None

    def label_stream(self, cam: str = "cam0") -> ImageStream | None:
        name = "label" + cam.removeprefix("cam")
        return self.images(name) if (self.mav0 / name / "data.csv").is_file() else None

    def depth_scale_per_m(self, cam: str = "cam0") -> float:
        path = self.mav0 / ("depth" + cam.removeprefix("cam")) / "sensor.yaml"
        if not path.is_file():
            return DEFAULT_DEPTH_SCALE_PER_M
        return float(read_sensor_yaml(path).get("depth_scale_per_m", DEFAULT_DEPTH_SCALE_PER_M))

    def read_depth_m(self, cam: str, t_ns: int) -> np.ndarray | None:
        """Ground-truth z-depth (float32 m, 0 where nothing was hit) of the frame at t_ns, or None."""
        import cv2

        stream = self.depth_stream(cam)
        i = stream.index_of(t_ns) if stream is not None else None
        if i is None:
            return None
        raw = cv2.imread(str(stream.path(i)), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.dtype != np.uint16:
            raise LogError(stream.path(i), "depth image unreadable or not 16-bit")
        return raw.astype(np.float32) / np.float32(self.depth_scale_per_m(cam))

    def read_labels(self, cam: str, t_ns: int) -> np.ndarray | None:
        """Ground-truth defect class ids (uint8) of the frame at t_ns, or None."""
        import cv2

        stream = self.label_stream(cam)
        i = stream.index_of(t_ns) if stream is not None else None
        if i is None:
            return None
        raw = cv2.imread(str(stream.path(i)), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise LogError(stream.path(i), "label image unreadable")
        return raw

    def table(self, name: str) -> dict[str, np.ndarray] | None:
        """A headed CSV of mav0/<name>/data.csv (telemetry, gimbal0) as columns, or None if absent."""
        path = self.mav0 / name / "data.csv"
        return read_named_table(path, self.issues) if path.is_file() else None

    @cached_property
    def meta(self) -> dict:
        path = self.root / "meta.yaml"
        if not path.is_file():
            return {}
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            raise LogError(path, f"not valid YAML: {exc}") from exc
        return data or {}

    @property
    def mission_plan_path(self) -> Path | None:
        p = self.root / "mission.plan"
        return p if p.is_file() else None

    @property
    def structure_path(self) -> Path | None:
        p = self.root / "structure.yaml"
        return p if p.is_file() else None

    def defects_truth(self) -> DefectsTruth | None:
        p = self.root / "defects_gt.json"
        return DefectsTruth.from_json(p) if p.is_file() else None

    def duration_s(self) -> float:
        t = self.images("cam0").t_ns
        return float(t[-1] - t[0]) * 1e-9 if len(t) > 1 else 0.0
