"""The flight log format: EuRoC/ASL folders (with bridgescan's additions), sensor.yaml
calibration, TUM trajectories and ground-truth defects. Imports nothing of ours."""

from flightlog.calibration import CameraCalibration, ImuCalibration, read_sensor_yaml
from flightlog.defects import CLASS_ID, DEFECT_CLASSES, DefectsTruth, DefectTruth, DistractorTruth
from flightlog.deps import import_open3d
from flightlog.errors import LogError, LogIssue
from flightlog.reader import FlightLog, GroundTruth, ImageStream, ImuData, StereoPair, read_gray
from flightlog.trajectory import Trajectory, read_tum, write_tum
from flightlog.writer import FlightLogWriter, TelemetryRecord

__all__ = [
    "CLASS_ID",
    "DEFECT_CLASSES",
    "CameraCalibration",
    "DefectTruth",
    "DefectsTruth",
    "DistractorTruth",
    "FlightLog",
    "FlightLogWriter",
    "GroundTruth",
    "ImageStream",
    "ImuCalibration",
    "ImuData",
    "LogError",
    "LogIssue",
    "StereoPair",
    "TelemetryRecord",
    "Trajectory",
    "import_open3d",
    "read_gray",
    "read_sensor_yaml",
    "read_tum",
    "write_tum",
]
