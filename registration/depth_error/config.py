"""Settings of the depth-error study and model (pydantic, loadable from YAML)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field

from registration.stereo import StereoConfig

# Per-pixel features, all computable from the stereo measurement and the image alone.
PIXEL_FEATURES = (
    "depth_m",  # measured z in the left camera frame
    "disparity_px",  # rectified disparity
    "disparity_phase_sin",  # sin(2 pi d): where d falls between integers (sub-pixel locking)
    "disparity_phase_cos",
    "incidence_rad",  # angle between the viewing ray and the surface normal estimated from the points
    "disparity_slope_u",  # d disparity / du: the foreshortening between the two views (slant bias)
    "disparity_slope_v",  # d disparity / dv
    "u_norm",  # image position relative to the principal point, / width
    "v_norm",  # / height
    "radius_norm",  # sqrt(u_norm^2 + v_norm^2)
    "texture",  # mean gradient magnitude around the pixel (gray levels / px)
    "intensity",  # local mean gray level / 255 (exposure)
    "confidence",  # the stereo matcher's confidence
)
ModelName = Literal["linear", "linear_interactions", "quadratic", "gpr_rq", "gpr_se", "gpr_matern52"]
ALL_MODELS: tuple[str, ...] = (
    "linear",
    "linear_interactions",
    "quadratic",
    "gpr_rq",
    "gpr_se",
    "gpr_matern52",
)


class FeatureConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    pixel_features: tuple[str, ...] = PIXEL_FEATURES
    # Per-frame scalars used as features when every frame has them (e.g. a logged temperature).
    frame_scalars: tuple[str, ...] = ("temperature_c",)
    # The model learns the systematic error: depth, disparity and confidence features, and the
    # training target, are local means over this window (px). Per-pixel noise is not
    # predictable from per-pixel features; measurements that average many pixels see the
    # systematic part. 1 = per pixel.
    window_px: int = 15
    normal_window_px: int = 9  # window of the point-map smoothing for the surface normal
    texture_window_px: int = 7
    intensity_window_px: int = 15


class SamplingConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    points_per_frame: int = 400  # pixels drawn from each frame into the data set
    min_confidence: float = 0.05
    # Gross mismatches (|measured - true disparity| above this) are not depth error but wrong
    # matches: they are counted and reported, and left out of training and of the MAE.
    outlier_disparity_px: float = 1.0
    border_px: int = 8  # pixels this close to the image border are not drawn
    max_depth_m: float = 8.0  # farther pixels (measured or true) are not drawn: beyond inspection range
    seed: int = 0


class ModelConfig(BaseModel):
    """The models compared (MATLAB Regression Learner's names in the sidewalk paper's Table 1)."""

    model_config = ConfigDict(extra="forbid")

    models: tuple[ModelName, ...] = ALL_MODELS  # type: ignore[assignment]
    # What the models predict: the disparity error (px; nearly homoscedastic, since stereo
    # errors are errors of the match) or the depth error (m) directly. Either way the
    # correction and the reported MAE are in depth.
    target: Literal["disparity", "depth"] = "disparity"
    # GPR is O(n^3): hyperparameters are fitted on `gpr_hyper_points` points of the training
    # frames, then the GP is conditioned on `gpr_train_points` points with them fixed.
    gpr_hyper_points: int = 600
    gpr_train_points: int = 3000
    gpr_restarts: int = 0
    gpr_basis: Literal["constant", "linear"] = "linear"  # the GP's mean function
    # One length scale per feature (automatic relevance determination) for SE and Matern;
    # sklearn's rational quadratic kernel has a single length scale.
    gpr_ard: bool = True
    predict_batch: int = 20000
    # BLAS threads inside the GPR (None: the library default). One thread is far faster on a
    # loaded or small machine (OpenBLAS threads spin against each other).
    blas_threads: int | None = 1


class StudyConfig(BaseModel):
    """The model comparison: 70/30 holdout and k-fold CV, both by frame."""

    model_config = ConfigDict(extra="forbid")

    holdout_test_fraction: float = 0.3
    cv_folds: int = 10
    refit_gpr_hyperparameters_in_cv: bool = True  # else the holdout's kernel is reused
    feature_selection: bool = True  # the permutation-importance step and the refit on selected features
    importance_repeats: int = 5
    importance_points: int = 3000
    # Feature selection: keep features whose permutation importance (MAE increase) is at
    # least this fraction of the largest one.
    select_min_fraction: float = 0.05
    seed: int = 0


class DepthErrorConfig(BaseModel):
    """Everything needed to build the data set, compare models and correct depth. The stereo
    settings are part of it: a model only fits the matcher it was trained on."""

    model_config = ConfigDict(extra="forbid")

    stereo: StereoConfig = Field(default_factory=StereoConfig)
    min_depth_m: float = 1.0  # the disparity range is set to reach this close
    features: FeatureConfig = Field(default_factory=FeatureConfig)
    sampling: SamplingConfig = Field(default_factory=SamplingConfig)
    model: ModelConfig = Field(default_factory=ModelConfig)
    study: StudyConfig = Field(default_factory=StudyConfig)

    @classmethod
    def from_yaml(cls, path: Path | str) -> DepthErrorConfig:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read depth-error settings: {exc}") from exc
        return cls.model_validate(data)
