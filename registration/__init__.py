"""Stereo depth, map fusion, defects on the map, measurements, georeferencing and exports.

    result = registration.register(log_dir, "traj.tum", "detections.jsonl", RegistrationConfig())
    registration.write_outputs(out_dir, result)     # map.ply, defects.geojson, defects.csv, registration.json

`detections="oracle"` uses a simulated log's ground-truth labels instead of the classifier (tests and
benchmarks). The stereo matcher lives in registration.stereo, calibration in registration.calibration.
"""

from registration.config import (
    DepthConfig,
    FusionConfig,
    GeometricConfig,
    GeorefConfig,
    MeasureConfig,
    RegionConfig,
    RegistrationConfig,
    VoteConfig,
)
from registration.evaluate import Evaluation, EvaluationConfig, evaluate
from registration.evidence import DetectionEvidence, ImageEvidence, OracleEvidence
from registration.exports import write_csv, write_geojson, write_map_ply, write_outputs, write_summary
from registration.fusion import SurfaceMap
from registration.georef import GeoAnchor, anchor_of
from registration.measure import DefectMeasurement
from registration.pipeline import RegistrationResult, register

__all__ = [
    "DefectMeasurement",
    "DepthConfig",
    "DetectionEvidence",
    "Evaluation",
    "EvaluationConfig",
    "FusionConfig",
    "GeoAnchor",
    "GeometricConfig",
    "GeorefConfig",
    "ImageEvidence",
    "MeasureConfig",
    "OracleEvidence",
    "RegionConfig",
    "RegistrationConfig",
    "RegistrationResult",
    "SurfaceMap",
    "VoteConfig",
    "anchor_of",
    "evaluate",
    "register",
    "write_csv",
    "write_geojson",
    "write_map_ply",
    "write_outputs",
    "write_summary",
]
