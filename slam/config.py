"""Typed configuration of the loop-closing back end and front end (pydantic, loadable from YAML).

Every threshold the pipeline uses lives here with a default that works on EuRoC-like
stereo at 20 Hz and on the simulator's inspection flights.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class KeyframeConfig(_Model):
    """When a frame becomes a key frame (any criterion triggers one)."""

    min_distance_m: float = 0.5  # travelled since the last key frame
    min_rotation_rad: float = 0.26  # ~15 deg since the last key frame
    min_parallax_px: float = 25.0  # median rotation-compensated parallax of matched ORB features
    min_tracked_ratio: float = 0.3  # fewer matched features than this share of the last key frame's
    max_interval_s: float = 5.0  # a key frame at least this often, even when hovering
    min_interval_s: float = 0.2  # never two key frames closer than this


class FeatureConfig(_Model):
    """ORB features and stereo triangulation of a key frame."""

    n_features: int = 1000
    scale_factor: float = 1.2
    n_levels: int = 8
    fast_threshold: int = 12
    stereo_max_hamming: int = 50
    stereo_ratio: float = 0.8  # Lowe ratio between best and second-best stereo match
    stereo_max_reproj_px: float = 1.5
    min_depth_m: float = 0.3
    max_depth_m: float = 30.0


class VocabularyConfig(_Model):
    """Training of the ORB bag-of-visual-words vocabulary."""

    n_words: int = 1000
    max_descriptors: int = 200_000  # subsampled from the training images
    frame_step: int = 5  # use every n-th stereo frame of each log
    batch_size: int = 4096
    seed: int = 0
    n_threads: int = 1


class RecognitionConfig(_Model):
    """Place recognition in the key-frame database and covariance gating of candidates."""

    min_separation_s: float = 20.0  # no loops to key frames this recent
    min_separation_keyframes: int = 10
    min_score: float = 0.02  # absolute TF-IDF L1 similarity floor
    min_score_ratio: float = 0.5  # relative to the current key frame's score with its predecessor
    max_candidates: int = 3
    view_radius_m: float = 4.0  # two cameras farther apart than this (plus drift) cannot see the same place
    max_view_angle_rad: float = (
        1.2  # optical axes differing by more than this (plus drift) see different places
    )
    gate_chi2_3dof: float = 16.27  # 99.9% of chi2(3)


class VerificationConfig(_Model):
    """Stereo 3D-2D PnP RANSAC between a candidate key frame (3D) and the query key frame (2D)."""

    match_max_hamming: int = 60
    match_ratio: float = 0.8
    ransac_reproj_px: float = 2.5
    ransac_iterations: int = 300
    ransac_confidence: float = 0.999
    min_inliers: int = 25
    min_inlier_ratio: float = 0.3
    pixel_sigma_floor_px: float = 0.5  # lower bound of the residual sigma used for the covariance
    gate_chi2_6dof: float = 22.46  # 99.9% of chi2(6): measured relative pose vs VIO prediction


class ConfirmationConfig(_Model):
    """ORB-SLAM3-style confirmation over consecutive key frames."""

    required: int = 3  # verified, mutually consistent detections before a loop is accepted
    max_missed: int = 2  # consecutive key frames without a consistent detection drop the hypothesis
    neighbour_window: int = 3  # an old key frame within this many of the hypothesis' counts as the same place
    max_translation_m: float = 0.5  # correction T_world_old * z * T_world_cur^-1 agreement
    max_rotation_rad: float = 0.1


class DriftConfig(_Model):
    """Odometry covariance when the VIO gives none: random walk in travelled distance and time."""

    sigma_translation_per_sqrt_m: float = 0.06
    sigma_rotation_per_sqrt_m: float = 0.006
    sigma_translation_per_sqrt_s: float = 0.005
    sigma_rotation_per_sqrt_s: float = 0.0005
    sigma_translation_floor_m: float = 0.002
    sigma_rotation_floor_rad: float = 0.0005
    # odometry across a VIO reset (the filter re-initialised; vio/ keeps the pose continuous)
    reset_sigma_translation_m: float = 0.5
    reset_sigma_rotation_rad: float = 0.2
    # MSCKF covariances are optimistic (filter inconsistency, increments chained as independent):
    # add the drift model to the VIO's own covariance rather than trusting it alone
    add_model_to_vio_covariance: bool = True


class BackendConfig(_Model):
    """The GTSAM pose graph and its outlier handling."""

    outlier_rejection: Literal["pcm", "gnc", "none"] = "pcm"
    robust_kernel: Literal["cauchy", "huber", "none"] = "cauchy"
    robust_kernel_width: float = 1.0  # in whitened units (sigmas)
    pcm_chi2_6dof: float = 22.46  # pairwise consistency threshold (99.9% of chi2(6))
    pcm_odometry_chi2_6dof: float = 22.46  # each loop against the odometry chain
    pcm_exact_max_loops: int = 40  # exact maximum clique over up to this many neighbours, greedy beyond
    gnc_loss: Literal["tls", "gm"] = "tls"
    gnc_inlier_probability: float = 0.999
    gnc_min_new_loops: int = (
        10  # GNC re-solves the whole graph once this many new loops wait (and at the end)
    )
    prior_sigma_rotation_rad: float = 1e-4  # fixes the gauge; much tighter makes iSAM2 ill-conditioned
    prior_sigma_translation_m: float = 1e-4
    isam2_relinearize_threshold: float = 0.01
    isam2_relinearize_skip: int = 1
    isam2_extra_iterations: int = 2  # extra iSAM2 updates after a loop to converge


class FixConfig(_Model):
    """The autopilot's position estimate (telemetry: GNSS and barometer) as position fixes in the
    pose graph (slam/fixes.py)."""

    enabled: bool = True
    # per MAVLink GPS_FIX_TYPE, the (horizontal, vertical) standard deviation (m) of the
    # autopilot's position while it reports that fix: RTK fixed, RTK float. Other fixes (a plain
    # 3D fix wanders by metres, slowly) are not used: weighed as RTK they drag the map to their
    # error, and their weight cannot be told from the flight (slam/fixes.py)
    sigma_by_fix_type_m: dict[int, tuple[float, float]] = Field(
        default_factory=lambda: {6: (0.03, 0.05), 5: (0.3, 0.5)}
    )
    max_dt_s: float = Field(0.06, gt=0.0)  # a fix this close in time to a key frame is its
    huber_k: float = Field(1.345, gt=0.0)  # robust kernel of each fix, in sigmas
    iterations: int = Field(2, ge=1)  # align the fixes and solve this often
    min_fixes: int = Field(20, ge=1)  # fewer key frames with a fix: none used
    # the autopilot's position errors are correlated over about this long (its filter, the
    # receiver's multipath): the fixes within it count as one, each sigma x sqrt(the number of key
    # frame fixes in it). 0: each fix independent (the previous default; on the demo flights it
    # moved neighbouring key frames apart, README)
    correlation_s: float = Field(4.0, ge=0.0)


class SlamConfig(_Model):
    keyframes: KeyframeConfig = Field(default_factory=KeyframeConfig)
    features: FeatureConfig = Field(default_factory=FeatureConfig)
    vocabulary: VocabularyConfig = Field(default_factory=VocabularyConfig)
    recognition: RecognitionConfig = Field(default_factory=RecognitionConfig)
    verification: VerificationConfig = Field(default_factory=VerificationConfig)
    confirmation: ConfirmationConfig = Field(default_factory=ConfirmationConfig)
    drift: DriftConfig = Field(default_factory=DriftConfig)
    backend: BackendConfig = Field(default_factory=BackendConfig)
    fixes: FixConfig = Field(default_factory=FixConfig)

    @classmethod
    def from_yaml(cls, path: Path | str) -> SlamConfig:
        """Load from YAML; unknown keys are an error naming the field."""
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read SLAM config: {exc}") from exc
        try:
            return cls.model_validate(data)
        except Exception as exc:
            raise ValueError(f"{path}: invalid SLAM config: {exc}") from exc

    def to_yaml(self, path: Path | str) -> None:
        Path(path).write_text(yaml.safe_dump(self.model_dump(), sort_keys=False))
