"""The model comparison of the sidewalk paper's Table 1: every model's depth MAE after
correction, on a 70/30 holdout and in k-fold cross-validation, both split by frame (pixels
of one frame are never on both sides); then a permutation feature-importance step on
frames held out of the training frames, and the best GPR refitted on the selected features.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from sklearn.inspection import permutation_importance
from sklearn.model_selection import GroupKFold, GroupShuffleSplit
from sklearn.pipeline import Pipeline

from registration.depth_error.config import DepthErrorConfig
from registration.depth_error.dataset import DepthErrorDataset
from registration.depth_error.models import MODEL_LABELS, fitted_kernel, is_gpr, make_model


@dataclass
class ModelScore:
    """One row of the table (MAE of the corrected depth, m)."""

    name: str
    label: str
    features: tuple[str, ...]
    holdout_mae_m: float
    cv_mae_m: list[float] = field(default_factory=list)  # per fold
    fit_s: float = 0.0

    @property
    def cv_mean_m(self) -> float:
        return float(np.mean(self.cv_mae_m)) if self.cv_mae_m else float("nan")

    @property
    def cv_std_m(self) -> float:
        return float(np.std(self.cv_mae_m)) if self.cv_mae_m else float("nan")


@dataclass
class StudyResult:
    raw: ModelScore  # no correction
    scores: list[ModelScore]
    importance: dict[str, tuple[float, float]]  # feature -> (mean, std) MAE increase in target units
    importance_model: str
    selected: tuple[str, ...]
    chosen: ModelScore  # the best by mean CV MAE
    n_points: int
    n_frames: int
    gross_outlier_rate: float
    target: str
    gpr_points: tuple[int, int]  # (hyperparameter fit, conditioning) rows per GPR
    notes: list[str] = field(default_factory=list)

    def score(self, name: str) -> ModelScore:
        return next(s for s in self.scores if s.name == name)


def holdout_split(ds: DepthErrorDataset, test_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    split = GroupShuffleSplit(n_splits=1, test_size=test_fraction, random_state=seed)
    train, test = next(split.split(ds.X, groups=ds.groups))
    return train, test


def fit_model(
    ds: DepthErrorDataset,
    idx: np.ndarray,
    name: str,
    features: tuple[str, ...],
    cfg: DepthErrorConfig,
    kernel=None,
    optimize: bool = True,
) -> Pipeline:
    model = make_model(name, len(features), cfg.model, cfg.study.seed, kernel, optimize)
    return model.fit(ds.columns(features)[idx], ds.target(cfg.model.target)[idx])


def corrected_mae_m(
    model: Pipeline | None,
    ds: DepthErrorDataset,
    idx: np.ndarray,
    features: tuple[str, ...],
    cfg: DepthErrorConfig,
) -> float:
    """Mean |corrected - true z| over rows `idx` (no model: the raw error)."""
    if model is None:
        return float(np.mean(np.abs(ds.depth_error_m[idx])))
    pred = model.predict(ds.columns(features)[idx])
    z = ds.corrected_depth_m(pred, cfg.model.target, idx)
    err = np.abs(z - ds.z_true_m[idx])
    return float(np.mean(np.where(np.isfinite(err), err, np.abs(ds.depth_error_m[idx]))))


def _score(
    ds: DepthErrorDataset,
    name: str,
    label: str,
    features: tuple[str, ...],
    cfg: DepthErrorConfig,
    holdout: tuple[np.ndarray, np.ndarray],
    folds: list[tuple[np.ndarray, np.ndarray]],
) -> ModelScore:
    t0 = time.perf_counter()
    model = fit_model(ds, holdout[0], name, features, cfg)
    score = ModelScore(name, label, features, corrected_mae_m(model, ds, holdout[1], features, cfg))
    kernel = fitted_kernel(model)
    refit = cfg.study.refit_gpr_hyperparameters_in_cv or not is_gpr(name)
    for train, test in folds:
        fold_model = fit_model(ds, train, name, features, cfg, kernel=kernel, optimize=refit)
        score.cv_mae_m.append(corrected_mae_m(fold_model, ds, test, features, cfg))
    score.fit_s = time.perf_counter() - t0
    return score


def feature_importance(
    ds: DepthErrorDataset,
    train: np.ndarray,
    cfg: DepthErrorConfig,
    gpr_names: list[str],
    features: tuple[str, ...],
) -> tuple[str, dict[str, tuple[float, float]]]:
    """Permutation importance (increase of the target MAE) of the best GPR, fitted on part of the
    training frames and measured on the rest (the holdout test frames are not used)."""
    sub = ds.subset(train)
    fit_idx, val_idx = holdout_split(sub, 0.25, cfg.study.seed + 1)
    best_name, best_mae, best_model = "", np.inf, None
    for name in gpr_names:
        model = fit_model(sub, fit_idx, name, features, cfg)
        mae = corrected_mae_m(model, sub, val_idx, features, cfg)
        if mae < best_mae:
            best_name, best_mae, best_model = name, mae, model
    rng = np.random.default_rng(cfg.study.seed)
    pick = rng.choice(val_idx, size=min(cfg.study.importance_points, len(val_idx)), replace=False)
    result = permutation_importance(
        best_model,
        sub.columns(features)[pick],
        sub.target(cfg.model.target)[pick],
        scoring="neg_mean_absolute_error",
        n_repeats=cfg.study.importance_repeats,
        random_state=cfg.study.seed,
    )
    imp = {
        f: (float(m), float(s))
        for f, m, s in zip(features, result.importances_mean, result.importances_std, strict=True)
    }
    return best_name, imp


def select_features(importance: dict[str, tuple[float, float]], min_fraction: float) -> tuple[str, ...]:
    top = max(m for m, _ in importance.values())
    if top <= 0:
        return tuple(importance)
    return tuple(f for f, (m, _) in importance.items() if m >= min_fraction * top and m > 0)


def run_study(
    ds: DepthErrorDataset, cfg: DepthErrorConfig | None = None, progress: Callable[[str], None] | None = None
) -> StudyResult:
    """Compare the configured models on `ds` (see the module docstring)."""
    cfg = cfg or DepthErrorConfig()
    st = cfg.study
    n_frames = ds.n_frames
    if n_frames < max(st.cv_folds, 4):
        raise ValueError(f"{n_frames} frames are too few for {st.cv_folds}-fold cross-validation by frame")
    features = ds.feature_names
    holdout = holdout_split(ds, st.holdout_test_fraction, st.seed)
    folds = list(GroupKFold(n_splits=st.cv_folds).split(ds.X, groups=ds.groups))
    note = progress or (lambda _msg: None)

    raw = ModelScore(
        "raw",
        "No correction (raw stereo)",
        (),
        corrected_mae_m(None, ds, holdout[1], (), cfg),
        [corrected_mae_m(None, ds, te, (), cfg) for _, te in folds],
    )
    scores = []
    for name in cfg.model.models:
        note(f"fitting {MODEL_LABELS[name]}")
        scores.append(_score(ds, name, MODEL_LABELS[name], features, cfg, holdout, folds))

    gpr_names = [n for n in cfg.model.models if is_gpr(n)]
    importance: dict[str, tuple[float, float]] = {}
    importance_model, selected = "", features
    if gpr_names and st.feature_selection:
        note("feature importance")
        importance_model, importance = feature_importance(ds, holdout[0], cfg, gpr_names, features)
        selected = select_features(importance, st.select_min_fraction)
        if selected != features:
            note(f"fitting {MODEL_LABELS[importance_model]} on the selected features")
            label = f"{MODEL_LABELS[importance_model]}, selected features ({len(selected)})"
            sel = _score(ds, importance_model, label, selected, cfg, holdout, folds)
            sel.name = f"{importance_model}_selected"
            scores.append(sel)
    chosen = min(scores, key=lambda s: s.cv_mean_m)
    return StudyResult(
        raw=raw,
        scores=scores,
        importance=importance,
        importance_model=importance_model,
        selected=selected,
        chosen=chosen,
        n_points=len(ds),
        n_frames=n_frames,
        gross_outlier_rate=ds.n_gross_outliers / max(ds.n_measured, 1),
        target=cfg.model.target,
        gpr_points=(
            min(cfg.model.gpr_hyper_points, len(holdout[0])),
            min(cfg.model.gpr_train_points, len(holdout[0])),
        ),
    )
