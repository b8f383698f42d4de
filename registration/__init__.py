"""Stereo depth, map fusion, defects on the map, measurements, georeferencing and exports.

    result = registration.register(log_dir, "traj.tum", "detections.jsonl", RegistrationConfig())
    registration.write_outputs(out_dir, result)     # map.ply, defects.geojson, defects.csv, registration.json

`detections="oracle"` uses a simulated log's ground-truth labels instead of the classifier (tests and
benchmarks). The trajectory (VIO frame) is tied to the world (local ENU at the mission home) through
the log's telemetry (`registration.align`; `result.alignment`, recorded in registration.json); a log
without telemetry keeps the VIO frame and is not georeferenced. The stereo matcher lives in
registration.stereo, calibration in registration.calibration.
"""

# Stereo depth and calibration (registration.stereo, registration.calibration).
from registration.align import WorldAlignment, estimate_alignment
from registration.calibration import (
    CalibrationConfig,
    Chessboard,
    StereoCalibrationResult,
    calibrate_stereo,
    write_sensor_yamls,
)
from registration.config import (
    AlignConfig,
    CrackWidthConfig,
    DepthConfig,
    FusionConfig,
    GeometricConfig,
    GeorefConfig,
    MeasureConfig,
    RegionConfig,
    RegistrationConfig,
    ReliefConfig,
    VoteConfig,
)
from registration.evaluate import Evaluation, EvaluationConfig, evaluate
from registration.evidence import DetectionEvidence, ImageEvidence, OracleEvidence
from registration.exports import write_csv, write_geojson, write_map_ply, write_outputs, write_summary
from registration.fusion import SurfaceMap
from registration.georef import GeoAnchor, anchor_of
from registration.measure import DefectMeasurement
from registration.pipeline import RegistrationResult, register
from registration.stereo import (
    LeftImageDepth,
    StereoConfig,
    StereoDepth,
    StereoDepthEstimator,
    StereoRectifier,
)

# The learned depth-error model (registration.depth_error) pulls in scikit-learn: loaded on first use.
_DEPTH_ERROR = ("DepthErrorConfig", "DepthErrorModel", "build_dataset", "run_study")


def __getattr__(name: str):
    if name in _DEPTH_ERROR:
        import registration.depth_error as depth_error

        return getattr(depth_error, name)
    raise AttributeError(f"module 'registration' has no attribute {name!r}")


__all__ = [
    "AlignConfig",
    "CalibrationConfig",
    "Chessboard",
    "CrackWidthConfig",
    "DefectMeasurement",
    "DepthConfig",
    "DepthErrorConfig",
    "DepthErrorModel",
    "DetectionEvidence",
    "Evaluation",
    "EvaluationConfig",
    "FusionConfig",
    "GeoAnchor",
    "GeometricConfig",
    "GeorefConfig",
    "ImageEvidence",
    "LeftImageDepth",
    "MeasureConfig",
    "OracleEvidence",
    "RegionConfig",
    "RegistrationConfig",
    "RegistrationResult",
    "ReliefConfig",
    "StereoCalibrationResult",
    "StereoConfig",
    "StereoDepth",
    "StereoDepthEstimator",
    "StereoRectifier",
    "SurfaceMap",
    "VoteConfig",
    "WorldAlignment",
    "anchor_of",
    "build_dataset",
    "calibrate_stereo",
    "estimate_alignment",
    "evaluate",
    "register",
    "run_study",
    "write_csv",
    "write_geojson",
    "write_map_ply",
    "write_outputs",
    "write_sensor_yamls",
    "write_summary",
]
