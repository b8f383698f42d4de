"""The training data of the depth-error model: sampled pixels of calibration frames, their
features and their depth error (measured - true z, m), grouped by frame."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from flightlog import CameraCalibration
from registration.depth_error.config import DepthErrorConfig
from registration.depth_error.features import feature_maps, local_mean, stack
from registration.depth_error.frames import DepthFrame
from registration.stereo import LeftImageDepth, StereoDepthEstimator

TargetSpace = Literal["disparity", "depth"]


@dataclass
class DepthErrorDataset:
    """Sampled pixels: features, measurement and truth. The model's target is the disparity
    error (px, `target("disparity")`) or the depth error (m, `target("depth")`); either way
    `corrected_depth_m` turns a prediction into a corrected depth."""

    X: np.ndarray  # (N, F) features
    groups: np.ndarray  # (N,) frame index
    feature_names: tuple[str, ...]
    frame_ids: list[str]
    z_true_m: np.ndarray  # (N,) true z in the left camera frame (local mean, see FeatureConfig.window_px)
    z_meas_m: np.ndarray  # (N,) measured z (local mean)
    d_meas_px: np.ndarray  # (N,) measured disparity (local mean)
    n_gross_outliers: int = 0  # measured pixels left out as wrong matches
    n_measured: int = 0  # valid stereo pixels with ground truth in all frames

    def __len__(self) -> int:
        return len(self.z_true_m)

    @property
    def n_frames(self) -> int:
        return len(np.unique(self.groups))

    @property
    def depth_error_m(self) -> np.ndarray:
        """Raw error: measured - true z (m)."""
        return self.z_meas_m - self.z_true_m

    def target(self, space: TargetSpace) -> np.ndarray:
        if space == "depth":
            return self.depth_error_m
        return disparity_error_px(self.d_meas_px, self.z_meas_m, self.z_true_m)

    def corrected_depth_m(
        self, predicted: np.ndarray, space: TargetSpace, idx: np.ndarray | None = None
    ) -> np.ndarray:
        """z after removing a predicted error (rows `idx`, default all)."""
        sel = slice(None) if idx is None else idx
        return correct_depth(self.z_meas_m[sel], self.d_meas_px[sel], predicted, space)

    def subset(self, idx: np.ndarray) -> DepthErrorDataset:
        return DepthErrorDataset(
            self.X[idx],
            self.groups[idx],
            self.feature_names,
            self.frame_ids,
            self.z_true_m[idx],
            self.z_meas_m[idx],
            self.d_meas_px[idx],
            self.n_gross_outliers,
            self.n_measured,
        )

    def columns(self, names: tuple[str, ...]) -> np.ndarray:
        return self.X[:, [self.feature_names.index(n) for n in names]]

    def save(self, path: Path | str) -> None:
        np.savez_compressed(
            path,
            X=self.X,
            groups=self.groups,
            z_true_m=self.z_true_m,
            z_meas_m=self.z_meas_m,
            d_meas_px=self.d_meas_px,
            feature_names=np.array(self.feature_names),
            frame_ids=np.array(self.frame_ids),
            counts=np.array([self.n_gross_outliers, self.n_measured]),
        )

    @classmethod
    def load(cls, path: Path | str) -> DepthErrorDataset:
        try:
            d = np.load(path, allow_pickle=False)
            counts = d["counts"]
            return cls(
                d["X"],
                d["groups"],
                tuple(str(n) for n in d["feature_names"]),
                [str(f) for f in d["frame_ids"]],
                d["z_true_m"],
                d["z_meas_m"],
                d["d_meas_px"],
                int(counts[0]),
                int(counts[1]),
            )
        except (OSError, KeyError, ValueError) as exc:
            raise ValueError(f"{path}: not a depth-error data set ({exc})") from exc


def disparity_error_px(d_meas_px: np.ndarray, z_meas_m: np.ndarray, z_true_m: np.ndarray) -> np.ndarray:
    """Measured - true disparity of a pixel. Measured and true point lie on the pixel's ray, and
    a point's distance along the ray is proportional to 1 / disparity, so d_true = d z_meas / z_true
    (z in the left camera frame; no rectified quantities needed)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return d_meas_px * (1.0 - z_meas_m / z_true_m)


def correct_depth(
    z_meas_m: np.ndarray, d_meas_px: np.ndarray, predicted: np.ndarray, space: TargetSpace
) -> np.ndarray:
    """Corrected z (left camera frame) from a predicted disparity error (px) or depth error (m)."""
    if space == "depth":
        return z_meas_m - predicted
    d = d_meas_px - predicted
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, z_meas_m * d_meas_px / d, np.nan)


class EstimatorCache:
    """One StereoDepthEstimator per distinct calibration (frames of one rig share it)."""

    def __init__(self, cfg: DepthErrorConfig):
        self.cfg = cfg
        self._cache: dict[tuple, StereoDepthEstimator] = {}

    @staticmethod
    def _key(cam: CameraCalibration) -> tuple:
        return (
            cam.resolution,
            tuple(cam.intrinsics),
            tuple(cam.distortion_coefficients),
            tuple(np.round(np.asarray(cam.T_body_cam).ravel(), 12)),
        )

    def get(self, cam0: CameraCalibration, cam1: CameraCalibration) -> StereoDepthEstimator:
        key = (self._key(cam0), self._key(cam1))
        if key not in self._cache:
            self._cache[key] = StereoDepthEstimator.for_min_depth(
                cam0, cam1, self.cfg.min_depth_m, self.cfg.stereo
            )
        return self._cache[key]


@dataclass
class MeasuredFrame:
    """A frame's stereo measurement on the left grid, with the ground truth beside it."""

    frame: DepthFrame
    depth: LeftImageDepth
    truth_valid: np.ndarray  # (H, W) bool: ground truth known
    inlier: np.ndarray  # (H, W) bool: measured, known, and not a gross mismatch


def measure_frame(frame: DepthFrame, estimators: EstimatorCache) -> MeasuredFrame:
    est = estimators.get(frame.cam0, frame.cam1)
    depth = est.compute(frame.left, frame.right).on_left_image()
    gt = frame.depth_true_m
    truth_valid = np.isfinite(gt) & (gt > 0)
    disparity_error = disparity_error_px(depth.disparity_px, depth.depth_m, np.where(truth_valid, gt, np.nan))
    measured = depth.valid & truth_valid
    inlier = measured & (np.abs(disparity_error) <= estimators.cfg.sampling.outlier_disparity_px)
    return MeasuredFrame(frame, depth, truth_valid, inlier)


def _sample_mask(
    m: MeasuredFrame, cfg: DepthErrorConfig, rng: np.random.Generator
) -> tuple[np.ndarray, int, int]:
    """Pixels drawn from a frame, and its counts of measured pixels and gross outliers."""
    s = cfg.sampling
    h, w = m.inlier.shape
    inner = np.zeros((h, w), bool)
    inner[s.border_px : h - s.border_px, s.border_px : w - s.border_px] = True
    measured = m.depth.valid & m.truth_valid & inner
    in_range = (m.depth.depth_m <= s.max_depth_m) & (np.nan_to_num(m.frame.depth_true_m) <= s.max_depth_m)
    measured &= in_range
    pool = m.inlier & inner & in_range & (m.depth.confidence >= s.min_confidence)
    ys, xs = np.nonzero(pool)
    mask = np.zeros((h, w), bool)
    if len(ys):
        pick = rng.choice(len(ys), size=min(s.points_per_frame, len(ys)), replace=False)
        mask[ys[pick], xs[pick]] = True
    return mask, int(measured.sum()), int((measured & ~m.inlier).sum())


def build_dataset(
    frames: Iterable[DepthFrame],
    cfg: DepthErrorConfig | None = None,
    progress: Callable[[], None] | None = None,
) -> DepthErrorDataset:
    """Measure every frame with the configured stereo matcher and sample its pixels."""
    cfg = cfg or DepthErrorConfig()
    rng = np.random.default_rng(cfg.sampling.seed)
    estimators = EstimatorCache(cfg)
    names = (*cfg.features.pixel_features, *cfg.features.frame_scalars)
    n_pixel = len(cfg.features.pixel_features)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("X", "groups", "z_true", "z_meas", "d_meas")}
    frame_ids: list[str] = []
    n_out = n_meas = 0
    for frame in frames:
        m = measure_frame(frame, estimators)
        mask, measured, outliers = _sample_mask(m, cfg, rng)
        n_meas += measured
        n_out += outliers
        if mask.any():
            available = tuple(n for n in names if n in cfg.features.pixel_features or n in frame.scalars)
            maps = feature_maps(m.depth, frame.left, frame.cam0, cfg.features, frame.scalars, available)
            nan = np.full(frame.left.shape, np.nan, np.float32)
            X = stack({n: maps.get(n, nan) for n in names}, names, mask)
            # Measurement and truth as local means over the inliers (the systematic error).
            win = cfg.features.window_px
            z_meas = local_mean(m.depth.depth_m, m.inlier, win)[mask]
            z_true = local_mean(np.nan_to_num(frame.depth_true_m), m.inlier, win)[mask]
            d_meas = local_mean(m.depth.disparity_px, m.inlier, win)[mask]
            keep = np.all(np.isfinite(X[:, :n_pixel]), axis=1) & np.isfinite(z_meas + z_true + d_meas)
            cols["X"].append(X[keep])
            cols["groups"].append(np.full(int(keep.sum()), len(frame_ids)))
            cols["z_true"].append(z_true[keep].astype(np.float64))
            cols["z_meas"].append(z_meas[keep].astype(np.float64))
            cols["d_meas"].append(d_meas[keep].astype(np.float64))
            frame_ids.append(frame.frame_id)
        if progress is not None:
            progress()
    if not frame_ids:
        raise ValueError("no frame gave usable stereo pixels with ground truth")
    X = np.concatenate(cols["X"])
    usable = [i for i, n in enumerate(names) if np.all(np.isfinite(X[:, i]))]  # scalars every frame has
    return DepthErrorDataset(
        X[:, usable],
        np.concatenate(cols["groups"]),
        tuple(names[i] for i in usable),
        frame_ids,
        np.concatenate(cols["z_true"]),
        np.concatenate(cols["z_meas"]),
        np.concatenate(cols["d_meas"]),
        n_out,
        n_meas,
    )
