"""The measurement gain: a spall-like recess of known depth measured from raw and from
corrected stereo depth (surface plane fitted around it, recess depth = median distance of
the floor points behind that plane), and the stand-off distance to the surface."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from registration.depth_error.correction import DepthErrorModel
from registration.depth_error.dataset import EstimatorCache
from registration.depth_error.targets import FlatTargetSweep, TargetPose, recess_frame
from registration.stereo import LeftImageDepth

_TRIM_K = 3.0  # plane fit: drop points beyond this many robust sigmas, refit


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """(unit normal pointing away from the camera, offset) with n . p = offset, by SVD with one
    trimming pass."""
    pts = points[np.all(np.isfinite(points), axis=1)]
    if len(pts) < 10:
        raise ValueError(f"only {len(pts)} surface points to fit a plane to")
    for _ in range(2):
        centre = pts.mean(axis=0)
        normal = np.linalg.svd(pts - centre, full_matrices=False)[2][2]
        dist = (pts - centre) @ normal
        mad = np.median(np.abs(dist - np.median(dist))) * 1.4826
        pts = pts[np.abs(dist) <= max(_TRIM_K * mad, 1e-6)]
    if normal @ centre < 0:
        normal = -normal
    return normal, float(normal @ centre)


@dataclass
class RecessMeasurement:
    recess_depth_m: float  # floor behind the surface plane (median)
    standoff_m: float  # perpendicular distance from the camera to the surface plane
    n_surface: int
    n_floor: int


def measure_recess(
    depth: LeftImageDepth, surface_mask: np.ndarray, floor_mask: np.ndarray, ring_px: int = 25
) -> RecessMeasurement:
    """Measure from a depth map; the surface plane is fitted in a ring of `ring_px` around the floor."""
    floor = floor_mask & depth.valid
    near = cv2.dilate(floor_mask.astype(np.uint8), np.ones((2 * ring_px + 1, 2 * ring_px + 1), np.uint8)) > 0
    ring = surface_mask & near & depth.valid
    normal, offset = fit_plane(depth.p_in_left_m[ring].astype(np.float64))
    behind = depth.p_in_left_m[floor].astype(np.float64) @ normal - offset
    if len(behind) == 0:
        raise ValueError("no valid stereo points on the recess floor")
    return RecessMeasurement(float(np.median(behind)), abs(offset), int(ring.sum()), int(floor.sum()))


@dataclass
class RecessTrial:
    distance_m: float
    incidence_deg: float
    true_depth_m: float
    true_standoff_m: float
    raw: RecessMeasurement
    corrected: RecessMeasurement


def recess_trials(
    model: DepthErrorModel,
    sweep: FlatTargetSweep,
    poses: Sequence[TargetPose],
    recess_m: tuple[float, float, float] = (0.4, 0.3, 0.03),
    temperature_c: float = 30.0,
    seed: int = 100,
    progress: Callable[[], None] | None = None,
) -> list[RecessTrial]:
    """Render a recess at each pose, measure it from raw and from corrected depth."""
    estimators = EstimatorCache(model.config)
    trials = []
    for k, pose in enumerate(poses):
        rf = recess_frame(sweep, pose, recess_m, temperature_c=temperature_c, seed=seed + k)
        f = rf.frame
        est = estimators.get(f.cam0, f.cam1)
        raw = est.compute(f.left, f.right).on_left_image()
        corrected = model.correct(raw, f.left, f.cam0, f.scalars)
        true_standoff = pose.distance_m * float(np.cos(pose.incidence_rad))
        trials.append(
            RecessTrial(
                pose.distance_m,
                float(np.degrees(pose.incidence_rad)),
                rf.recess_depth_m,
                true_standoff,
                measure_recess(raw, rf.surface_mask, rf.floor_mask),
                measure_recess(corrected, rf.surface_mask, rf.floor_mask),
            )
        )
        if progress is not None:
            progress()
    return trials
