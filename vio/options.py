"""Configuration of the VIO as typed pydantic models with working defaults, loadable from YAML.

Every number the estimator uses lives here (OpenVINS keeps them in VioManagerOptions
the same way). `VioOptions.from_yaml(path)` reads a partial YAML file: keys that are
absent keep their defaults, unknown keys are an error naming the key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError


class _Options(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class FrontEndOptions(_Options):
    """Stereo KLT front end (corners with grid bucketing, KLT, stereo matching, RANSAC)."""

    max_features: int = Field(180, gt=0, description="features kept per frame over the whole image")
    detect_min_room: float = Field(
        0.1, ge=0, lt=1, description="detect new corners once this fraction of max_features is missing"
    )
    grid_rows: int = Field(4, gt=0)
    grid_cols: int = Field(5, gt=0)
    detector: Literal["fast", "gftt"] = "fast"
    fast_threshold: int = Field(15, gt=0, description="FAST intensity threshold")
    gftt_quality: float = Field(0.01, gt=0, description="goodFeaturesToTrack quality level")
    min_distance_px: float = Field(15.0, ge=0, description="minimum spacing of new corners from tracked ones")
    border_px: int = Field(8, ge=0, description="corners closer to the border are not used")
    histogram_equalisation: bool = Field(
        True, description="equalise both images first (left/right gains differ; KLT compares raw patches)"
    )
    klt_window_px: int = Field(15, gt=2)
    klt_pyramid_levels: int = Field(3, ge=0)
    klt_max_iterations: int = Field(20, gt=0)
    klt_epsilon: float = Field(0.01, gt=0)
    klt_max_error: float = Field(30.0, gt=0, description="largest KLT patch error accepted")
    klt_backward_check_px: float = Field(
        0.0, ge=0, description="forward-backward KLT consistency limit (px); 0 switches the check off"
    )
    stereo_epipolar_px: float = Field(
        2.5, gt=0, description="largest distance of a right match from its epipolar line"
    )
    stereo_guess_depth_m: float = Field(
        5.0, gt=0, description="depth assumed to place the first guess of a right-image match"
    )
    stereo_max_depth_m: float = Field(80.0, gt=0, description="matches implying a farther point are rejected")
    stereo_min_depth_m: float = Field(0.2, gt=0, description="matches implying a nearer point are rejected")
    ransac_threshold_px: float = Field(1.5, gt=0, description="two-point RANSAC inlier limit (px)")
    ransac_iterations: int = Field(60, gt=0)
    ransac_min_points: int = Field(8, ge=3, description="below this many matches RANSAC is skipped")
    max_track_length: int = Field(
        60, ge=2, description="frames after which a track is ended and its corner re-detected with a new id"
    )


class ImuNoiseOptions(_Options):
    """Continuous-time IMU noise densities; None takes the figure from imu0/sensor.yaml."""

    gyroscope_noise_density: float | None = Field(None, gt=0, description="rad/s/sqrt(Hz)")
    gyroscope_random_walk: float | None = Field(None, gt=0, description="rad/s^2/sqrt(Hz)")
    accelerometer_noise_density: float | None = Field(None, gt=0, description="m/s^2/sqrt(Hz)")
    accelerometer_random_walk: float | None = Field(None, gt=0, description="m/s^3/sqrt(Hz)")
    # Measured on simulated 60 s flights (bench/vio.py): with the bare sensor.yaml densities and 1 px the
    # filter was 2-3x overconfident under aggressive motion; x3 and 1.5 px keep the pose NEES in its 95 %
    # band for about 90 % of both flights at the same accuracy.
    noise_inflation: float = Field(
        3.0,
        gt=0,
        description="factor on the white-noise densities (sensor.yaml figures are optimistic)",
    )
    random_walk_inflation: float = Field(1.0, gt=0, description="factor on the bias random walks")
    gravity_m_s2: float = Field(9.81, gt=0)


class PropagationOptions(_Options):
    """IMU propagation and its input checks."""

    discretisation: Literal["closed_form", "van_loan"] = Field(
        "closed_form",
        description="closed_form: trapezoidal Q per IMU step (fast); van_loan: filterpy's exact "
        "van Loan discretisation per IMU step (slow, for checking)",
    )
    first_estimate_jacobians: bool = Field(
        True, description="FEJ: linearise about first estimates so yaw and position stay unobservable"
    )
    max_imu_gap_s: float = Field(0.05, gt=0, description="longer IMU gaps are reported (and bridged)")
    max_bridged_gap_s: float = Field(
        0.5, gt=0, description="longer IMU gaps cannot be bridged: the filter is reset after them"
    )
    gap_noise_inflation: float = Field(10.0, ge=1, description="noise factor while bridging an IMU gap")
    max_gyro_rad_s: float = Field(35.0, gt=0, description="samples beyond the sensor range are skipped")
    max_accel_m_s2: float = Field(160.0, gt=0, description="samples beyond the sensor range are skipped")


class MsckfOptions(_Options):
    """Sliding window, triangulation and the MSCKF update."""

    max_clones: int = Field(20, ge=3, description="camera clones in the sliding window")
    min_observation_clones: int = Field(3, ge=2, description="clones a feature must be seen in to be used")
    pixel_sigma_px: float = Field(1.5, gt=0, description="feature measurement noise (undistorted pixels)")
    chi2_quantile: float = Field(0.95, gt=0, lt=1, description="per-feature chi-square gate")
    tall_update: Literal["information", "qr"] = Field(
        "information",
        description="update with more rows than states: information form (fast) or QR compression "
        "(Mourikis 2007); both give the same result",
    )
    max_features_per_update: int = Field(150, gt=0, description="features used in one update at most")
    triangulation_iterations: int = Field(8, gt=0, description="Gauss-Newton iterations (inverse depth)")
    min_depth_m: float = Field(0.2, gt=0)
    max_depth_m: float = Field(80.0, gt=0)
    max_reprojection_px: float = Field(
        4.0, gt=0, description="features triangulated worse than this are dropped"
    )
    strict_velocity_sigma_m_s: float = Field(
        0.3, gt=0, description="above this velocity sigma, triangulations are not rejected for reprojection"
    )
    max_condition_number: float = Field(1e7, gt=1, description="ill-conditioned triangulations are dropped")


class CalibrationOptions(_Options):
    """Online camera-IMU calibration (off by default; the calibration in sensor.yaml is used as is)."""

    estimate_extrinsics: bool = False
    estimate_time_offset: bool = False
    extrinsic_rotation_sigma_rad: float = Field(0.01, gt=0)
    extrinsic_translation_sigma_m: float = Field(0.01, gt=0)
    time_offset_s: float = Field(0.0, description="initial t_imu = t_cam + offset")
    time_offset_sigma_s: float = Field(0.005, gt=0)


class InitOptions(_Options):
    """Static initialisation (gravity direction and gyro bias from a still IMU window)."""

    window_s: float = Field(0.5, gt=0, description="length of the still IMU window used")
    max_accel_std_m_s2: float = Field(
        1.5, gt=0, description="stillness limit on the accelerometer spread (rotor vibration is allowed for)"
    )
    max_gyro_std_rad_s: float = Field(0.15, gt=0, description="stillness limit on the gyroscope spread")
    max_disparity_px: float = Field(1.5, gt=0, description="stillness limit on the median feature motion")
    max_wait_s: float = Field(
        5.0, gt=0, description="after this long without a still window, initialise anyway (with wide priors)"
    )
    sigma_tilt_rad: float = Field(0.05, gt=0, description="roll/pitch prior before the gravity measurement")
    sigma_yaw_rad: float = Field(1e-4, gt=0, description="yaw prior (the yaw gauge of the world frame)")
    sigma_position_m: float = Field(1e-4, gt=0, description="position prior (the origin gauge)")
    sigma_velocity_m_s: float = Field(0.02, gt=0, description="velocity prior when still")
    sigma_velocity_moving_m_s: float = Field(1.0, gt=0, description="velocity prior when not found still")
    sigma_gyro_bias_rad_s: float = Field(0.01, gt=0)
    sigma_accel_bias_m_s2: float = Field(0.1, gt=0)


class ZuptOptions(_Options):
    """Zero-velocity update while the vehicle stands or hovers still."""

    enabled: bool = True
    max_disparity_px: float = Field(
        0.8, gt=0, description="median feature motion below which a frame may be still"
    )
    min_features: int = Field(10, ge=0, description="features needed to judge the disparity")
    velocity_sigma_m_s: float = Field(0.01, gt=0, description="noise of the v = 0 pseudo-measurement")
    imu_noise_inflation: float = Field(
        2.0, gt=0, description="factor on the noise of the still-IMU measurements (already vibration-aware)"
    )
    chi2_quantile: float = Field(0.99, gt=0, lt=1, description="gate that decides whether the IMU agrees")
    max_velocity_m_s: float = Field(0.1, gt=0, description="estimated speed above which no ZUPT is tried")
    still_keyframe_interval_s: float = Field(
        0.5, gt=0, description="while still, one clone per this interval stays in the window"
    )


class HealthOptions(_Options):
    """Divergence detection and reset."""

    max_speed_m_s: float = Field(40.0, gt=0)
    max_position_sigma_m: float = Field(50.0, gt=0)
    max_rejected_frames: int = Field(
        10,
        gt=0,
        description="consecutive updates in which no feature fits (triangulation or gate) before a reset",
    )
    min_features_for_rejection: int = Field(
        10, gt=0, description="updates with fewer candidates do not count"
    )
    reset_sigma_velocity_m_s: float = Field(2.0, gt=0, description="velocity prior after a reset")
    reset_sigma_position_m: float = Field(0.05, gt=0)
    reset_sigma_rotation_rad: float = Field(0.02, gt=0)


class VioOptions(_Options):
    """Everything the stereo MSCKF needs; the defaults work on EuRoC and on bridgescan logs."""

    frontend: FrontEndOptions = Field(default_factory=FrontEndOptions)
    imu: ImuNoiseOptions = Field(default_factory=ImuNoiseOptions)
    propagation: PropagationOptions = Field(default_factory=PropagationOptions)
    msckf: MsckfOptions = Field(default_factory=MsckfOptions)
    calibration: CalibrationOptions = Field(default_factory=CalibrationOptions)
    init: InitOptions = Field(default_factory=InitOptions)
    zupt: ZuptOptions = Field(default_factory=ZuptOptions)
    health: HealthOptions = Field(default_factory=HealthOptions)
    left_camera: str = "cam0"
    right_camera: str = "cam1"
    stereo_tolerance_ns: int = Field(
        1_000_000, ge=0, description="left/right timestamps closer than this pair up"
    )
    dropped_frame_factor: float = Field(
        1.5, gt=1, description="a frame gap this many nominal periods is reported"
    )

    @classmethod
    def from_yaml(cls, path: Path | str) -> VioOptions:
        """Options from a YAML file (missing keys keep their defaults); errors name the file and key."""
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read VIO options ({exc})") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path}: VIO options must be a mapping")
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise ValueError(f"{path}: invalid VIO options:\n{exc}") from exc

    def to_yaml(self, path: Path | str) -> None:
        Path(path).write_text(yaml.safe_dump(self.model_dump(), sort_keys=False))
