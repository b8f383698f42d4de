"""A learned model of the stereo depth error (after the sidewalk RealSense system): features
of each stereo pixel (distance, disparity and its sub-pixel phase, incidence angle, image
position, texture, intensity, confidence, temperature where logged), Gaussian process
regression (rational quadratic, squared exponential, Matern 5/2) against linear, linear
with interactions and quadratic baselines, 70/30 holdout and k-fold CV by frame, a
permutation feature-importance and selection step, and the chosen model applied to correct
depth before measurement.

    ds = build_dataset(flat_target_frames(FlatTargetSweep()))   # or frames_from_log(log)
    result = run_study(ds)                                       # Table 1
    model = DepthErrorModel.fit(ds, "gpr_matern52", ds.feature_names, DepthErrorConfig())
    corrected = model.correct(stereo_depth.on_left_image(), left, cam0, {"temperature_c": 21.0})
"""

from registration.depth_error.config import (
    ALL_MODELS,
    PIXEL_FEATURES,
    DepthErrorConfig,
    FeatureConfig,
    ModelConfig,
    SamplingConfig,
    StudyConfig,
)
from registration.depth_error.correction import DepthErrorModel
from registration.depth_error.dataset import (
    DepthErrorDataset,
    build_dataset,
    correct_depth,
    disparity_error_px,
)
from registration.depth_error.features import feature_maps
from registration.depth_error.frames import DepthFrame, frames_from_log
from registration.depth_error.measurement import RecessMeasurement, RecessTrial, measure_recess, recess_trials
from registration.depth_error.study import ModelScore, StudyResult, run_study
from registration.depth_error.targets import (
    FlatTargetSweep,
    RigConfig,
    RigError,
    TargetPose,
    flat_target_frames,
    nominal_rig,
    recess_frame,
    true_rig,
)

__all__ = [
    "ALL_MODELS",
    "PIXEL_FEATURES",
    "DepthErrorConfig",
    "DepthErrorDataset",
    "DepthErrorModel",
    "DepthFrame",
    "FeatureConfig",
    "FlatTargetSweep",
    "ModelConfig",
    "ModelScore",
    "RecessMeasurement",
    "RecessTrial",
    "RigConfig",
    "RigError",
    "SamplingConfig",
    "StudyConfig",
    "StudyResult",
    "TargetPose",
    "build_dataset",
    "correct_depth",
    "disparity_error_px",
    "feature_maps",
    "flat_target_frames",
    "frames_from_log",
    "measure_recess",
    "nominal_rig",
    "recess_frame",
    "recess_trials",
    "run_study",
    "true_rig",
]
