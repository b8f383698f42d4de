"""The depth-error model's data from the simulator: sim/sensors renders pier faces (flat concrete)
with ground-truth depth, SGBM measures them, the model trains and corrects."""

from __future__ import annotations

import numpy as np
import pytest

from bridgescan.commands.calibrate_cmds import sim_target_frames
from registration.depth_error import DepthErrorConfig, DepthErrorModel, build_dataset
from registration.depth_error.dataset import EstimatorCache


@pytest.mark.slow
def test_simulated_calibration_frames_train_and_correct():
    frames = sim_target_frames(6, seed=0, scale=0.5)
    assert len(frames) == 6
    cfg = DepthErrorConfig(min_depth_m=0.8)
    est = EstimatorCache(cfg)
    for f in frames:
        assert 1.4 < f.truth["distance_m"] < 4.1
        depth = est.get(f.cam0, f.cam1).compute(f.left, f.right).on_left_image()
        ok = depth.valid & (f.depth_true_m > 0)
        assert ok.mean() > 0.3
        rel = (depth.depth_m[ok] - f.depth_true_m[ok]) / f.depth_true_m[ok]
        assert np.median(np.abs(rel)) < 0.03  # the simulator's depth and the stereo agree
    ds = build_dataset(frames[:4], cfg)
    assert ds.n_frames == 4 and "temperature_c" not in ds.feature_names
    model = DepthErrorModel.fit(ds, "linear", ds.feature_names, cfg)
    f = frames[4]
    raw = est.get(f.cam0, f.cam1).compute(f.left, f.right).on_left_image()
    corrected = model.correct(raw, f.left, f.cam0, f.scalars)
    changed = corrected.valid & raw.valid
    assert changed.mean() > 0.3
    assert np.all(np.abs(corrected.depth_m[changed] / raw.depth_m[changed] - 1) < 0.2)
