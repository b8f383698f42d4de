"""Settings of the chessboard stereo calibration (pydantic, loadable from YAML)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field


class DetectionConfig(BaseModel):
    """How chessboard corners are found in one image."""

    model_config = ConfigDict(extra="forbid")

    # "auto": the sector-based detector (findChessboardCornersSB, accurate to ~0.1 px
    # and robust to blur) first, the classic detector + cornerSubPix where it fails;
    # "sb" / "classic": only that one.
    method: Literal["auto", "sb", "classic"] = "auto"
    sb_exhaustive: bool = True  # CALIB_CB_EXHAUSTIVE: slower, finds more boards
    sb_accuracy: bool = True  # CALIB_CB_ACCURACY: up-sampled refinement of the corners
    classic_max_scale: int = 2  # retry the classic detector on images enlarged up to this factor
    subpix_window_px: int = 11  # cornerSubPix half-window (as OpenCV's stereo_calib sample)
    subpix_max_iter: int = 30
    subpix_eps_px: float = 0.01


class CalibrationConfig(BaseModel):
    """Intrinsic and stereo calibration, outlier views and the quality check.

    Distortion is radial-tangential (k1, k2, p1, p2; k3 fixed at 0), the model
    EuRoC sensor.yaml files and vio/ use."""

    model_config = ConfigDict(extra="forbid")

    detection: DetectionConfig = Field(default_factory=DetectionConfig)
    # A view is an outlier when its RMS reprojection error exceeds both the floor and
    # median + mad_k * 1.4826 * MAD of all views; the worst outlier is dropped and the
    # calibration rerun until none is left (or only min_views remain).
    outlier_floor_px: float = 0.5
    outlier_mad_k: float = 3.0
    min_views: int = 6
    refine_intrinsics_in_stereo: bool = True  # joint refinement after the per-camera fits
    max_iter: int = 100
    eps: float = 1e-6
    rate_hz: float = 20.0  # written to sensor.yaml

    @classmethod
    def from_yaml(cls, path: Path | str) -> CalibrationConfig:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read calibration settings: {exc}") from exc
        return cls.model_validate(data)
