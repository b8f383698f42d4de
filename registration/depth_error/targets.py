"""Synthetic calibration flights over a flat target, and targets with a recess (a spall of
known depth) for the measurement check.

The rig is rendered as it truly is and matched with its nominal calibration: `RigError`
is the residual miscalibration a real stereo head has after chessboard calibration
(a small yaw of cam1 drifting with temperature, baseline and focal-length scale,
residual radial distortion). It is one source of the depth error the model learns;
the others come from SGBM itself (sub-pixel locking, slant bias, noise, saturation).
Set every field of `RigError` to zero for a perfectly calibrated rig.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation
from scipy.stats import qmc

from flightlog import CameraCalibration
from registration.depth_error.frames import DepthFrame
from registration.depth_error.synthetic import (
    Photometry,
    RenderedView,
    TexturedRect,
    concrete_texture,
    render_view,
)


class RigError(BaseModel):
    """How the true rig differs from its calibration."""

    model_config = ConfigDict(extra="forbid")

    yaw_rad: float = 3.0e-4  # extra rotation of cam1 about its y axis at the reference temperature
    pitch_rad: float = 1.0e-4  # about its x axis (row misalignment)
    yaw_per_deg_c_rad: float = 2.0e-5  # thermal drift of the yaw
    reference_temperature_c: float = 20.0
    baseline_scale: float = 1.003  # true baseline / calibrated
    focal_scale: float = 1.002  # true focal length / calibrated (both cameras)
    k1_delta: float = 0.004  # true k1 - calibrated k1 (both cameras)
    # Radial distortion the 4-coefficient model cannot hold (true k3, different per lens): the
    # image-position-dependent residual a real chessboard calibration leaves (~0.1-0.3 px).
    k3_left: float = 0.0015
    k3_right: float = -0.001


class RigConfig(BaseModel):
    """A VI-Sensor-like stereo head (EuRoC cam0/cam1 figures); `scale` shrinks the images."""

    model_config = ConfigDict(extra="forbid")

    width_px: int = 752
    height_px: int = 480
    f_px: float = 458.0
    c_px: tuple[float, float] = (367.2, 248.4)
    k1: float = -0.28
    k2: float = 0.074
    baseline_m: float = 0.11
    scale: float = 1.0
    error: RigError = Field(default_factory=RigError)


def _camera(
    cfg: RigConfig,
    T_body_cam: np.ndarray,
    focal_scale: float = 1.0,
    k1_delta: float = 0.0,
    k3: float = 0.0,
    comment: str = "",
) -> CameraCalibration:
    s = cfg.scale
    f = cfg.f_px * s * focal_scale
    dist = (cfg.k1 + k1_delta, cfg.k2, 0.0, 0.0) + ((k3,) if k3 else ())
    return CameraCalibration(
        T_body_cam=T_body_cam,
        resolution=(round(cfg.width_px * s), round(cfg.height_px * s)),
        intrinsics=(f, f, cfg.c_px[0] * s, cfg.c_px[1] * s),
        distortion_coefficients=dist,
        comment=comment,
    )


def _T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def nominal_rig(cfg: RigConfig) -> tuple[CameraCalibration, CameraCalibration]:
    """The calibration the stereo matcher uses: cam1 `baseline_m` to the right of cam0."""
    T_body_cam1 = _T(np.eye(3), np.array([cfg.baseline_m, 0.0, 0.0]))
    return (
        _camera(cfg, np.eye(4), comment="synthetic cam0 (nominal)"),
        _camera(cfg, T_body_cam1, comment="synthetic cam1 (nominal)"),
    )


def true_rig(cfg: RigConfig, temperature_c: float) -> tuple[CameraCalibration, CameraCalibration]:
    """The rig as it is at `temperature_c` (what the images are rendered with)."""
    e = cfg.error
    yaw = e.yaw_rad + e.yaw_per_deg_c_rad * (temperature_c - e.reference_temperature_c)
    R_cam0_cam1 = Rotation.from_euler("yx", [yaw, e.pitch_rad]).as_matrix()
    T_body_cam1 = _T(R_cam0_cam1, np.array([cfg.baseline_m * e.baseline_scale, 0.0, 0.0]))
    return (
        _camera(cfg, np.eye(4), e.focal_scale, e.k1_delta, e.k3_left),
        _camera(cfg, T_body_cam1, e.focal_scale, e.k1_delta, e.k3_right),
    )


@dataclass
class TargetPose:
    """A flat target seen by cam0: `distance_m` along the optical axis, turned by `incidence_rad`
    about an axis in the image plane at `tilt_axis_rad` from the image x axis."""

    distance_m: float
    incidence_rad: float
    tilt_axis_rad: float = 0.0
    texture_rotation_rad: float = 0.0

    def rotation(self) -> np.ndarray:
        """R_cam_target: target axes (u, v, normal towards the camera = -z) in cam0."""
        axis = np.array([np.cos(self.tilt_axis_rad), np.sin(self.tilt_axis_rad), 0.0])
        tilt = Rotation.from_rotvec(axis * self.incidence_rad)
        spin = Rotation.from_rotvec([0.0, 0.0, self.texture_rotation_rad])
        return (tilt * spin).as_matrix()


_MAX_TEXTURE_TEXELS = 2500  # per side
_FAR_FACTOR = 2.5  # the target is cut where it is farther than this times its distance


def _visible_bounds(pose: TargetPose, cam: CameraCalibration, margin: float = 0.05) -> tuple[float, ...]:
    """(u0, u1, v0, v1): the part of the target plane (coordinates from its centre, m) that the
    camera sees, up to _FAR_FACTOR x distance away."""
    R = pose.rotation()
    centre = np.array([0.0, 0.0, pose.distance_m])
    g = np.linspace(0, 1, 9)
    px = np.array([[x * (cam.width - 1), y * (cam.height - 1)] for x in g for y in g])
    xy = cam.undistort_normalized(px)
    rays = np.hstack([xy, np.ones((len(xy), 1))])
    normal = R[:, 2]
    lam = (centre @ normal) / (rays @ normal)
    far = _FAR_FACTOR * pose.distance_m
    lam = np.where((lam > 0) & (lam < far), lam, far)
    hits = rays * lam[:, None] - centre
    uc, vc = hits @ R[:, 0], hits @ R[:, 1]
    du, dv = margin * (uc.max() - uc.min()), margin * (vc.max() - vc.min())
    return uc.min() - du, uc.max() + du, vc.min() - dv, vc.max() + dv


def _plane_rects(
    pose: TargetPose,
    cam: CameraCalibration,
    rng: np.random.Generator,
    contrast: float,
    recess: tuple[float, float, float] | None = None,
    supersample: int = 2,
) -> tuple[list[TexturedRect], dict[str, int]]:
    """The target as rectangles in the cam0 (= world) frame; optionally with a box recess
    (width_m, height_m, depth_m) at its centre. Returns the rects and the index of each part."""
    R = pose.rotation()
    u, v, away = R[:, 0], R[:, 1], R[:, 2]  # `away`: the target's normal pointing away from the camera
    centre = np.array([0.0, 0.0, pose.distance_m])
    u0, u1, v0, v1 = _visible_bounds(pose, cam)
    # Texels as small as the (sub-)pixel footprint at the target's distance.
    texel = max(
        pose.distance_m / cam.intrinsics[0] / supersample, max(u1 - u0, v1 - v0) / _MAX_TEXTURE_TEXELS
    )

    def rect(origin, au, av, size, albedo_scale=1.0, tex_contrast=contrast):
        shape = (max(8, int(size[1] / texel)), max(8, int(size[0] / texel)))
        tex = np.clip(concrete_texture(shape, texel, rng, tex_contrast) * albedo_scale, 0.0, 1.0)
        return TexturedRect(origin, au, av, size, tex)

    def at(a: float, b: float) -> np.ndarray:
        return centre + a * u + b * v

    if recess is None:
        return [rect(at(u0, v0), u, v, (u1 - u0, v1 - v0))], {"surface": 0}
    w, h, d = recess
    hu, hv = w / 2, h / 2
    if not (u0 < -hu and hu < u1 and v0 < -hv and hv < v1):
        raise ValueError(f"a {w} x {h} m recess does not fit the visible target at {pose.distance_m} m")
    rough = 1.6 * contrast
    rects = [  # the surface around the hole (four strips), the floor d behind, four walls
        rect(at(u0, v0), u, v, (u1 - u0, -hv - v0)),
        rect(at(u0, hv), u, v, (u1 - u0, v1 - hv)),
        rect(at(u0, -hv), u, v, (-hu - u0, h)),
        rect(at(hu, -hv), u, v, (u1 - hu, h)),
        rect(at(-hu, -hv) + d * away, u, v, (w, h), 0.8, rough),
        rect(at(-hu, -hv), u, away, (w, d), 0.75, rough),
        rect(at(-hu, hv), u, away, (w, d), 0.75, rough),
        rect(at(-hu, -hv), away, v, (d, h), 0.75, rough),
        rect(at(hu, -hv), away, v, (d, h), 0.75, rough),
    ]
    return rects, {"surface": 0, "surface_last": 3, "floor": 4}


class FlatTargetSweep(BaseModel):
    """The calibration flights: frames over a flat target at several distances, incidence
    angles, exposures and temperatures (Latin-hypercube samples of the ranges)."""

    model_config = ConfigDict(extra="forbid")

    n_frames: int = 30
    distance_m: tuple[float, float] = (1.5, 6.0)
    incidence_deg: tuple[float, float] = (0.0, 60.0)
    exposure_gain: tuple[float, float] = (0.45, 1.5)
    temperature_c: tuple[float, float] = (5.0, 40.0)
    texture_contrast: tuple[float, float] = (0.5, 1.5)
    supersample: int = 2
    seed: int = 0
    rig: RigConfig = Field(default_factory=RigConfig)
    photometry: Photometry = Field(default_factory=Photometry)


def render_pair(
    rects: list[TexturedRect],
    cfg: FlatTargetSweep,
    temperature_c: float,
    gain: float,
    rng: np.random.Generator,
) -> tuple[RenderedView, np.ndarray, np.ndarray]:
    """(left view with ground truth, left image, right image) of the true rig."""
    cam0_true, cam1_true = true_rig(cfg.rig, temperature_c)
    photometry = Photometry(
        gain, cfg.photometry.vignetting, cfg.photometry.read_noise_dn, cfg.photometry.shot_noise_dn
    )
    left = render_view(rects, cam0_true, np.eye(4), cfg.supersample)
    right = render_view(rects, cam1_true, cam1_true.T_body_cam, cfg.supersample)
    return left, photometry.apply(left.albedo, rng), photometry.apply(right.albedo, rng)


def flat_target_frames(cfg: FlatTargetSweep, progress=None) -> list[DepthFrame]:
    """Render the sweep; every frame carries temperature_c and exposure_gain as scalars."""
    rng = np.random.default_rng(cfg.seed)
    samples = qmc.LatinHypercube(d=5, seed=cfg.seed).random(cfg.n_frames)
    lo = np.array(
        [
            cfg.distance_m[0],
            cfg.incidence_deg[0],
            cfg.exposure_gain[0],
            cfg.temperature_c[0],
            cfg.texture_contrast[0],
        ]
    )
    hi = np.array(
        [
            cfg.distance_m[1],
            cfg.incidence_deg[1],
            cfg.exposure_gain[1],
            cfg.temperature_c[1],
            cfg.texture_contrast[1],
        ]
    )
    values = qmc.scale(samples, lo, hi) if cfg.n_frames else np.zeros((0, 5))
    cam0, cam1 = nominal_rig(cfg.rig)
    frames = []
    for i, (dist, inc_deg, gain, temp, contrast) in enumerate(values):
        pose = TargetPose(
            float(dist),
            float(np.deg2rad(inc_deg)),
            float(rng.uniform(0, 2 * np.pi)),
            float(rng.uniform(0, 2 * np.pi)),
        )
        rects, _ = _plane_rects(pose, cam0, rng, float(contrast), supersample=cfg.supersample)
        view, left, right = render_pair(rects, cfg, float(temp), float(gain), rng)
        frames.append(
            DepthFrame(
                frame_id=f"flat{i:03d}",
                left=left,
                right=right,
                depth_true_m=view.depth_m,
                cam0=cam0,
                cam1=cam1,
                scalars={"temperature_c": float(temp), "exposure_gain": float(gain)},
                truth={
                    "distance_m": float(dist),
                    "incidence_deg": float(inc_deg),
                    "texture_contrast": float(contrast),
                },
            )
        )
        if progress is not None:
            progress()
    return frames


@dataclass
class RecessFrame:
    """A target with a box recess of known depth: the frame and which pixels see what."""

    frame: DepthFrame
    recess_depth_m: float
    surface_mask: np.ndarray  # (H, W) bool: the surface around the recess
    floor_mask: np.ndarray  # (H, W) bool: the recess floor
    pose: TargetPose


def recess_frame(
    cfg: FlatTargetSweep,
    pose: TargetPose,
    recess_m: tuple[float, float, float] = (0.4, 0.3, 0.03),
    temperature_c: float = 30.0,
    exposure_gain: float = 1.0,
    texture_contrast: float = 1.0,
    seed: int = 0,
    frame_id: str = "recess",
) -> RecessFrame:
    """A spall-like recess (width, height, depth in m) in a flat target, rendered like the sweep."""
    rng = np.random.default_rng(seed)
    cam0, cam1 = nominal_rig(cfg.rig)
    rects, parts = _plane_rects(
        pose, cam0, rng, texture_contrast, recess=recess_m, supersample=cfg.supersample
    )
    view, left, right = render_pair(rects, cfg, temperature_c, exposure_gain, rng)
    frame = DepthFrame(
        frame_id,
        left,
        right,
        view.depth_m,
        cam0,
        cam1,
        scalars={"temperature_c": temperature_c, "exposure_gain": exposure_gain},
    )
    surface = (view.rect_id >= parts["surface"]) & (view.rect_id <= parts["surface_last"])
    return RecessFrame(frame, recess_m[2], surface, view.rect_id == parts["floor"], pose)
