"""Settings of the stereo matcher (pydantic, loadable from YAML)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator


class SgbmConfig(BaseModel):
    """OpenCV StereoSGBM parameters (disparities in pixels of the rectified images)."""

    model_config = ConfigDict(extra="forbid")

    min_disparity_px: int = 0
    num_disparities_px: int = 64  # multiple of 16; minimum depth = f * baseline / (min + num)
    block_size_px: int = 5  # odd, 3..11
    p1_factor: int = 8  # P1 = p1_factor * block_size^2 (smoothness penalty for +-1 px steps)
    p2_factor: int = 32  # P2 = p2_factor * block_size^2 (larger steps)
    uniqueness_ratio_pct: int = 10
    speckle_window_px: int = 100  # regions smaller than this are removed (0 = off)
    speckle_range_px: int = 2
    pre_filter_cap: int = 63
    mode: Literal["sgbm", "hh", "3way", "hh4"] = "sgbm"
    # OpenCV leaves an image's first min + num columns unmatched: the left image's first columns,
    # and, through the left-right check (the right image's disparities), its last ones. Padding
    # the pair matches them (`full_width_lr_check`: the right image's, `match_left_edge`: the
    # left's). Both off: on three flown demos the right band (0.08 -> 0.31 of its pixels valid)
    # left the map's RMS as it was (+0.0-0.4 mm), spall figures mixed and crack widths worse on
    # two; the left band's new depth had 2-3x the gross errors of the image's middle, and more
    # false regions (bench configs relief-lr-full, relief-padded-left; README).
    full_width_lr_check: bool = False
    match_left_edge: bool = False

    @field_validator("num_disparities_px")
    @classmethod
    def _multiple_of_16(cls, v: int) -> int:
        if v <= 0 or v % 16:
            raise ValueError("num_disparities_px must be a positive multiple of 16")
        return v

    @field_validator("block_size_px")
    @classmethod
    def _odd(cls, v: int) -> int:
        if v < 1 or v % 2 == 0:
            raise ValueError("block_size_px must be odd and positive")
        return v


class ConfidenceConfig(BaseModel):
    """Per-pixel confidence in [0, 1] = left-right term x texture term (0 where invalid)."""

    model_config = ConfigDict(extra="forbid")

    lr_check: bool = True  # match right-to-left too and reject inconsistent pixels
    lr_max_diff_px: float = 1.0  # |d_left(x) - d_right(x - d_left)| above this: invalid
    lr_sigma_px: float = 0.5  # left-right term exp(-0.5 (diff / sigma)^2)
    texture_scale: float = 4.0  # texture term 1 - exp(-g / scale), g = mean |dI/dx| over the block
    min_confidence: float = 0.0  # pixels below are marked invalid


class StereoConfig(BaseModel):
    """Everything `StereoMatcher` needs; the defaults suit 752x480 EuRoC-like rigs at 1-10 m."""

    model_config = ConfigDict(extra="forbid")

    sgbm: SgbmConfig = Field(default_factory=SgbmConfig)
    confidence: ConfidenceConfig = Field(default_factory=ConfidenceConfig)
    rectify_alpha: float = 0.0  # 0: rectified images hold only valid pixels
    max_depth_m: float = math.inf  # depths beyond are marked invalid

    @classmethod
    def from_yaml(cls, path: Path | str) -> StereoConfig:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read stereo settings: {exc}") from exc
        return cls.model_validate(data)

    def for_min_depth(self, min_depth_m: float, f_px: float, baseline_m: float) -> StereoConfig:
        """A copy whose disparity range reaches down to `min_depth_m`."""
        need = f_px * baseline_m / min_depth_m - self.sgbm.min_disparity_px + 1  # SGBM reaches min + num - 1
        num = max(16, math.ceil(need / 16.0) * 16)
        return self.model_copy(update={"sgbm": self.sgbm.model_copy(update={"num_disparities_px": num})})
