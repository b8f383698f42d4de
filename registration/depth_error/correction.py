"""The learned depth-error model, saved with what it needs, and applied to stereo depth."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import joblib
import numpy as np
from sklearn.pipeline import Pipeline

from flightlog import CameraCalibration
from registration.depth_error.config import DepthErrorConfig
from registration.depth_error.dataset import DepthErrorDataset, correct_depth
from registration.depth_error.features import feature_maps, stack
from registration.depth_error.models import make_model
from registration.stereo import LeftImageDepth, StereoDepth

_FORMAT = "bridgescan-depth-error-model/1"


@dataclass
class DepthErrorModel:
    """A fitted model: `features` in, the error in `config.model.target` space out.

    The stereo settings in `config` are the ones it was trained with; correct only depth
    measured with them (`StereoDepthEstimator.for_min_depth(cam0, cam1, config.min_depth_m,
    config.stereo)`).
    """

    pipeline: Pipeline
    model_name: str
    features: tuple[str, ...]
    config: DepthErrorConfig
    info: dict[str, object] = field(default_factory=dict)  # training summary (points, frames, MAE)

    @property
    def target(self) -> str:
        return self.config.model.target

    @classmethod
    def fit(
        cls,
        ds: DepthErrorDataset,
        model_name: str,
        features: tuple[str, ...],
        cfg: DepthErrorConfig,
        info: Mapping[str, object] | None = None,
    ) -> DepthErrorModel:
        """Fit `model_name` on every row of `ds`."""
        pipe = make_model(model_name, len(features), cfg.model, cfg.study.seed)
        pipe.fit(ds.columns(features), ds.target(cfg.model.target))
        meta = {"n_points": len(ds), "n_frames": ds.n_frames, **(info or {})}
        return cls(pipe, model_name, tuple(features), cfg, meta)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Predicted error (px or m, see `target`) for feature rows (N, F) in `features` order."""
        return self.pipeline.predict(np.asarray(X, dtype=np.float64))

    def depth_ratio_map(
        self,
        depth: LeftImageDepth,
        left: np.ndarray,
        cam0: CameraCalibration,
        scalars: Mapping[str, float] | None = None,
        mask: np.ndarray | None = None,
    ) -> np.ndarray:
        """(H, W) corrected / measured depth on the left image grid (NaN where not corrected).
        Only pixels in `mask` (default all valid ones) within the trained depth range are corrected.
        Frame scalars the model uses (e.g. temperature_c) must be given."""
        missing = [
            f
            for f in self.features
            if f in self.config.features.frame_scalars and (scalars is None or f not in scalars)
        ]
        if missing:
            raise KeyError(f"the depth-error model needs frame values {missing} (e.g. from telemetry)")
        sel = depth.valid if mask is None else (mask & depth.valid)
        # only inside the depth range the model was trained on: no extrapolation
        z_m = depth.depth_m
        sel = sel & (z_m >= self.config.min_depth_m) & (z_m <= self.config.sampling.max_depth_m)
        maps = feature_maps(depth, left, cam0, self.config.features, scalars, self.features)
        X = stack(maps, self.features, sel)
        ok = np.all(np.isfinite(X), axis=1)
        ys, xs = np.nonzero(sel)
        ys, xs = ys[ok], xs[ok]
        z_old = depth.depth_m[ys, xs].astype(np.float64)
        d_old = depth.disparity_px[ys, xs].astype(np.float64)
        z_new = correct_depth(z_old, d_old, self.predict(X[ok]), self.target)  # type: ignore[arg-type]
        ratio = np.full(depth.depth_m.shape, np.nan, np.float32)
        good = np.isfinite(z_new) & (z_new > 0)
        ratio[ys[good], xs[good]] = (z_new[good] / z_old[good]).astype(np.float32)
        return ratio

    def correct(
        self,
        depth: LeftImageDepth,
        left: np.ndarray,
        cam0: CameraCalibration,
        scalars: Mapping[str, float] | None = None,
        mask: np.ndarray | None = None,
    ) -> LeftImageDepth:
        """A corrected copy of `depth` (left image grid); points move along their rays."""
        ratio = self.depth_ratio_map(depth, left, cam0, scalars, mask)
        fix = np.isfinite(ratio)
        out = replace(
            depth,
            depth_m=depth.depth_m.copy(),
            p_in_left_m=depth.p_in_left_m.copy(),
            disparity_px=depth.disparity_px.copy(),
        )
        out.depth_m[fix] *= ratio[fix]
        out.p_in_left_m[fix] *= ratio[fix][:, None]
        out.disparity_px[fix] /= ratio[fix]  # distance along a ray goes as 1 / disparity
        return out

    def correct_stereo(
        self,
        depth: StereoDepth,
        left: np.ndarray,
        cam0: CameraCalibration,
        scalars: Mapping[str, float] | None = None,
    ) -> StereoDepth:
        """A corrected copy of a rectified-grid StereoDepth: the correction is computed on the left
        image grid (where the model's features live) and resampled onto the rectified grid, where
        it scales the disparity. `left` is the original left image."""
        ratio = self.depth_ratio_map(depth.on_left_image(), left, cam0, scalars)
        map_x, map_y = depth.rectifier.left_coords_of_rectified_pixels()
        has = cv2.remap(np.isfinite(ratio).astype(np.float32), map_x, map_y, cv2.INTER_LINEAR)
        ratio_rect = cv2.remap(np.nan_to_num(ratio, nan=1.0), map_x, map_y, cv2.INTER_LINEAR, borderValue=1.0)
        disparity = depth.disparity_px.copy()
        fix = (has > 0.999) & np.isfinite(disparity)
        disparity[fix] /= ratio_rect[fix]
        return replace(depth, disparity_px=disparity)

    # ------------------------------------------------------------------ files
    def save(self, path: Path | str) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        joblib.dump(
            {
                "format": _FORMAT,
                "pipeline": self.pipeline,
                "model_name": self.model_name,
                "features": list(self.features),
                "config": self.config.model_dump(mode="json"),
                "info": self.info,
            },
            path,
        )
        return path

    @classmethod
    def load(cls, path: Path | str) -> DepthErrorModel:
        """Load a model saved by `save` (a pickle: load only files you made)."""
        path = Path(path)
        try:
            data = joblib.load(path)
        except Exception as exc:  # unpickling fails in many ways on a foreign or cut file
            raise ValueError(f"{path}: cannot read the depth-error model ({exc})") from exc
        if not isinstance(data, dict) or data.get("format") != _FORMAT:
            raise ValueError(f"{path}: not a bridgescan depth-error model")
        return cls(
            data["pipeline"],
            data["model_name"],
            tuple(data["features"]),
            DepthErrorConfig.model_validate(data["config"]),
            dict(data["info"]),
        )
