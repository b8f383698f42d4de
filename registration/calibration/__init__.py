"""Stereo camera calibration from chessboard views, written as EuRoC sensor.yaml files.

pairs, unpaired = pair_images(expand_glob("left*.jpg"), expand_glob("right*.jpg"))
result = calibrate_stereo(pairs, Chessboard.parse("9x6", 0.025))
write_sensor_yamls(result, "out")        # out/cam0/sensor.yaml, out/cam1/sensor.yaml
"""

from registration.calibration.board import Chessboard
from registration.calibration.config import CalibrationConfig, DetectionConfig
from registration.calibration.detect import BoardDetection, DetectionError, detect_board, detect_board_in_file
from registration.calibration.opencv_sample import SampleResult, opencv_sample_calibration
from registration.calibration.pairs import ImagePair, expand_glob, pair_images
from registration.calibration.quality import epipolar_error_px, rectified_row_error_px
from registration.calibration.stereo_calib import (
    CalibrationError,
    StereoCalibrationResult,
    StereoCalibrator,
    ViewRecord,
    calibrate_stereo,
    write_sensor_yamls,
)

__all__ = [
    "BoardDetection",
    "CalibrationConfig",
    "CalibrationError",
    "Chessboard",
    "DetectionConfig",
    "DetectionError",
    "ImagePair",
    "SampleResult",
    "StereoCalibrationResult",
    "StereoCalibrator",
    "ViewRecord",
    "calibrate_stereo",
    "detect_board",
    "detect_board_in_file",
    "epipolar_error_px",
    "expand_glob",
    "opencv_sample_calibration",
    "pair_images",
    "rectified_row_error_px",
    "write_sensor_yamls",
]
