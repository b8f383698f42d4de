"""The learned depth-error model: GPR against the linear baseline on held-out frames, the
correction of stereo depth, the Table-1 study and report, and the recess measurement."""

from __future__ import annotations

import numpy as np
import pytest

from registration.depth_error import (
    DepthErrorConfig,
    DepthErrorModel,
    FlatTargetSweep,
    ModelConfig,
    RigConfig,
    StudyConfig,
    TargetPose,
    build_dataset,
    flat_target_frames,
    measure_recess,
    recess_frame,
    recess_trials,
    run_study,
)
from registration.depth_error.dataset import EstimatorCache
from registration.depth_error.report import (
    markdown_table,
    plot_study,
    recess_summary,
    study_table,
    write_results,
)
from registration.depth_error.study import holdout_split
from registration.stereo import LeftImageDepth

SWEEP = FlatTargetSweep(n_frames=24, seed=0, supersample=1, rig=RigConfig(scale=0.5), distance_m=(1.2, 4.0))
FAST_GPR = ModelConfig(gpr_hyper_points=400, gpr_train_points=1500)
CFG = DepthErrorConfig(
    min_depth_m=0.8,
    model=FAST_GPR,
    study=StudyConfig(
        refit_gpr_hyperparameters_in_cv=False, cv_folds=10, importance_repeats=3, importance_points=1500
    ),
)


@pytest.fixture(scope="module")
def frames():
    return flat_target_frames(SWEEP)


@pytest.fixture(scope="module")
def dataset(frames):
    return build_dataset(frames, CFG)


@pytest.mark.slow
def test_gpr_beats_linear_on_heldout_folds(dataset):
    cfg = CFG.model_copy(
        update={
            "model": FAST_GPR.model_copy(update={"models": ("linear", "gpr_matern52")}),
            "study": CFG.study.model_copy(update={"feature_selection": False}),
        }
    )
    result = run_study(dataset, cfg)
    linear, gpr = result.score("linear"), result.score("gpr_matern52")
    print(f"holdout raw {result.raw.holdout_mae_m:.4f} linear {linear.holdout_mae_m:.4f}")
    print(f"holdout gpr {gpr.holdout_mae_m:.4f}")
    print(f"cv linear {linear.cv_mean_m:.4f} gpr {gpr.cv_mean_m:.4f}")
    assert len(gpr.cv_mae_m) == 10
    assert gpr.cv_mean_m < linear.cv_mean_m
    assert gpr.holdout_mae_m < linear.holdout_mae_m
    assert linear.holdout_mae_m < result.raw.holdout_mae_m


@pytest.mark.slow
def test_corrected_depth_has_lower_error_than_raw(frames, dataset):
    """Fit on the training frames, correct whole depth maps of the held-out frames."""
    train, _ = holdout_split(dataset, 0.3, 0)
    train_frames = np.unique(dataset.groups[train])
    model = DepthErrorModel.fit(dataset.subset(train), "gpr_matern52", dataset.feature_names, CFG)
    held_out = [f for f in frames if f.frame_id not in {dataset.frame_ids[g] for g in train_frames}]
    assert len(held_out) >= 5
    held_out = held_out[:4]
    estimators = EstimatorCache(CFG)
    raw_err, cor_err = [], []
    stereo_err = []
    for f in held_out:
        stereo = estimators.get(f.cam0, f.cam1).compute(f.left, f.right)
        raw = stereo.on_left_image()
        cor = model.correct(raw, f.left, f.cam0, f.scalars)
        # The same correction applied on the rectified grid (what registration fuses).
        cor_rect = model.correct_stereo(stereo, f.left, f.cam0, f.scalars).on_left_image()
        known = (f.depth_true_m > 0) & raw.valid & cor.valid & cor_rect.valid
        raw_e = np.abs(raw.depth_m[known] - f.depth_true_m[known])
        cor_e = np.abs(cor.depth_m[known] - f.depth_true_m[known])
        inlier = raw_e < 0.1 * f.depth_true_m[known]  # leave gross mismatches out of both
        raw_err.append(raw_e[inlier])
        cor_err.append(cor_e[inlier])
        stereo_err.append(np.abs(cor_rect.depth_m[known] - f.depth_true_m[known])[inlier])
        # Points moved along their rays: z of the point map is the corrected depth.
        np.testing.assert_allclose(cor.p_in_left_m[known][:, 2], cor.depth_m[known], rtol=1e-5)
    raw_mae, cor_mae = np.mean(np.concatenate(raw_err)), np.mean(np.concatenate(cor_err))
    print(f"per-pixel MAE raw {1e3 * raw_mae:.1f} mm, corrected {1e3 * cor_mae:.1f} mm")
    assert cor_mae < 0.85 * raw_mae
    assert np.mean(np.concatenate(stereo_err)) < 0.9 * raw_mae


def test_study_table_report_and_model_files(dataset, tmp_path):
    small = dataset.subset(np.arange(0, len(dataset), 8))
    cfg = CFG.model_copy(
        update={
            "model": ModelConfig(gpr_hyper_points=100, gpr_train_points=300),
            "study": CFG.study.model_copy(update={"cv_folds": 5, "importance_points": 500}),
        }
    )
    result = run_study(small, cfg)
    names = [s.name for s in result.scores]
    assert names[:6] == ["linear", "linear_interactions", "quadratic", "gpr_rq", "gpr_se", "gpr_matern52"]
    assert set(result.importance) == set(small.feature_names)
    assert 0 < len(result.selected) <= len(small.feature_names)
    assert result.chosen in result.scores
    assert all(len(s.cv_mae_m) == 5 and np.isfinite(s.holdout_mae_m) for s in result.scores)
    md = markdown_table(result)
    assert "GPR Matern 5/2" in md and "No correction" in md and "k-fold" in md
    assert study_table(result).row_count == len(result.scores) + 1
    paths = write_results(result, tmp_path)
    assert all(p.stat().st_size > 0 for p in paths)
    assert plot_study(result, small, None, tmp_path / "study.png").stat().st_size > 0

    base = result.chosen.name.removesuffix("_selected")
    model = DepthErrorModel.fit(small, base, result.chosen.features, cfg)
    path = model.save(tmp_path / "model.joblib")
    back = DepthErrorModel.load(path)
    X = small.columns(model.features)[:50]
    np.testing.assert_allclose(back.predict(X), model.predict(X))
    assert back.config == cfg and back.features == model.features
    (tmp_path / "bad.joblib").write_bytes(b"junk")
    with pytest.raises(ValueError, match="cannot read the depth-error model"):
        DepthErrorModel.load(tmp_path / "bad.joblib")


def test_correction_needs_the_frame_scalars(frames, dataset):
    model = DepthErrorModel.fit(dataset.subset(np.arange(500)), "linear", dataset.feature_names, CFG)
    f = frames[0]
    raw = EstimatorCache(CFG).get(f.cam0, f.cam1).compute(f.left, f.right).on_left_image()
    with pytest.raises(KeyError, match="temperature_c"):
        model.correct(raw, f.left, f.cam0, {})


def test_recess_depth_from_perfect_depth_is_exact():
    rf = recess_frame(SWEEP, TargetPose(2.0, np.deg2rad(30), 0.4), recess_m=(0.4, 0.3, 0.04))
    cam = rf.frame.cam0
    h, w = rf.frame.depth_true_m.shape
    uu, vv = np.meshgrid(np.arange(w), np.arange(h))
    xy = cam.undistort_normalized(np.stack([uu.ravel(), vv.ravel()], 1)).reshape(h, w, 2)
    z = np.where(rf.frame.depth_true_m > 0, rf.frame.depth_true_m, np.nan)
    p = np.dstack([xy * z[..., None], z]).astype(np.float32)
    perfect = LeftImageDepth(
        z.astype(np.float32), p, np.full_like(z, 10.0, dtype=np.float32), np.ones_like(z, dtype=np.float32)
    )
    m = measure_recess(perfect, rf.surface_mask, rf.floor_mask)
    assert abs(m.recess_depth_m - 0.04) < 1e-4
    assert abs(m.standoff_m - 2.0 * np.cos(np.deg2rad(30))) < 1e-3


def test_recess_trials_raw_and_corrected(dataset):
    model = DepthErrorModel.fit(dataset, "linear", dataset.feature_names, CFG)
    trials = recess_trials(
        model, SWEEP, [TargetPose(1.5, 0.1, 0.0), TargetPose(2.0, 0.4, 1.0)], recess_m=(0.5, 0.4, 0.05)
    )
    assert len(trials) == 2
    summary = recess_summary(trials)
    for t in trials:
        assert t.raw.n_floor > 100 and t.corrected.n_floor > 100
        assert abs(t.raw.recess_depth_m - 0.05) < 0.03
    assert summary["standoff_mae_corrected_m"] < summary["standoff_mae_raw_m"]
