"""The regression models compared for the depth error: linear, linear with interactions and
quadratic least squares, and Gaussian process regression with rational quadratic, squared
exponential and Matern 5/2 kernels (scikit-learn). Features are standardised first."""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin, clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import (
    RBF,
    ConstantKernel,
    Kernel,
    Matern,
    RationalQuadratic,
    WhiteKernel,
)
from sklearn.linear_model import LinearRegression
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import PolynomialFeatures, StandardScaler
from threadpoolctl import threadpool_limits

from registration.depth_error.config import ModelConfig

MODEL_LABELS = {
    "linear": "Linear",
    "linear_interactions": "Linear + interactions",
    "quadratic": "Quadratic",
    "gpr_rq": "GPR rational quadratic",
    "gpr_se": "GPR squared exponential",
    "gpr_matern52": "GPR Matern 5/2",
}


def is_gpr(name: str) -> bool:
    return name.startswith("gpr")


def gpr_kernel(name: str, n_features: int, ard: bool) -> Kernel:
    """Signal variance x shape + white noise, on standardised features."""
    scale = np.ones(n_features) if ard and name != "gpr_rq" else 1.0
    bounds = (1e-2, 1e3)
    if name == "gpr_rq":
        shape: Kernel = RationalQuadratic(
            length_scale=1.0, alpha=1.0, length_scale_bounds=bounds, alpha_bounds=(1e-3, 1e3)
        )
    elif name == "gpr_se":
        shape = RBF(length_scale=scale, length_scale_bounds=bounds)
    elif name == "gpr_matern52":
        shape = Matern(length_scale=scale, length_scale_bounds=bounds, nu=2.5)
    else:
        raise ValueError(f"unknown GPR model '{name}'")
    return ConstantKernel(1.0, (1e-3, 1e3)) * shape + WhiteKernel(0.1, (1e-6, 1e1))


class SubsampledGPR(BaseEstimator, RegressorMixin):
    """GPR whose hyperparameters are fitted on `hyper_points` rows, then conditioned on up to
    `train_points` rows with the fitted kernel fixed (GPR costs O(n^3) in the rows).

    basis "linear": an explicit linear mean function (least squares on all rows, as MATLAB
    fitrgp's BasisFunction 'linear') with the GP on its residuals, so that away from the
    training data predictions fall back to the linear trend instead of the constant mean.
    """

    def __init__(
        self,
        kernel: Kernel,
        hyper_points: int = 600,
        train_points: int = 2000,
        restarts: int = 1,
        optimize: bool = True,
        seed: int = 0,
        predict_batch: int = 20000,
        basis: str = "linear",
        blas_threads: int | None = 1,
    ):
        self.kernel = kernel
        self.basis = basis
        self.blas_threads = blas_threads
        self.hyper_points = hyper_points
        self.train_points = train_points
        self.restarts = restarts
        self.optimize = optimize
        self.seed = seed
        self.predict_batch = predict_batch

    def fit(self, X: np.ndarray, y: np.ndarray) -> SubsampledGPR:
        with threadpool_limits(limits=self.blas_threads):
            return self._fit(X, y)

    def _fit(self, X: np.ndarray, y: np.ndarray) -> SubsampledGPR:
        rng = np.random.default_rng(self.seed)
        kernel = self.kernel
        if self.basis not in ("constant", "linear"):
            raise ValueError(f"GPR basis must be 'constant' or 'linear', got {self.basis!r}")
        self.mean_ = LinearRegression().fit(X, y) if self.basis == "linear" else None
        if self.mean_ is not None:
            y = y - self.mean_.predict(X)
        if self.optimize:
            idx = rng.choice(len(X), size=min(self.hyper_points, len(X)), replace=False)
            tuner = GaussianProcessRegressor(
                kernel, normalize_y=True, n_restarts_optimizer=self.restarts, random_state=self.seed
            )
            with warnings.catch_warnings():  # ARD length scales of irrelevant features run to their bound
                warnings.simplefilter("ignore", ConvergenceWarning)
                tuner.fit(X[idx], y[idx])
            kernel = tuner.kernel_
        idx = rng.choice(len(X), size=min(self.train_points, len(X)), replace=False)
        self.gpr_ = GaussianProcessRegressor(kernel, normalize_y=True, optimizer=None)
        self.gpr_.fit(X[idx], y[idx])
        self.kernel_ = kernel
        self.n_train_ = len(idx)
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        out = np.empty(len(X))
        with threadpool_limits(limits=self.blas_threads):
            for start in range(0, len(X), self.predict_batch):
                out[start : start + self.predict_batch] = self.gpr_.predict(
                    X[start : start + self.predict_batch]
                )
        if self.mean_ is not None:
            out += self.mean_.predict(X)
        return out


def make_model(
    name: str,
    n_features: int,
    cfg: ModelConfig | None = None,
    seed: int = 0,
    kernel: Kernel | None = None,
    optimize: bool = True,
) -> Pipeline:
    """An unfitted pipeline (standardise, then the model) for `name`; `kernel` warm-starts a GPR."""
    cfg = cfg or ModelConfig()
    if name == "linear":
        return make_pipeline(StandardScaler(), LinearRegression())
    if name == "linear_interactions":
        return make_pipeline(
            StandardScaler(),
            PolynomialFeatures(2, interaction_only=True, include_bias=False),
            LinearRegression(),
        )
    if name == "quadratic":
        return make_pipeline(StandardScaler(), PolynomialFeatures(2, include_bias=False), LinearRegression())
    if is_gpr(name):
        k = clone(kernel) if kernel is not None else gpr_kernel(name, n_features, cfg.gpr_ard)
        return make_pipeline(
            StandardScaler(),
            SubsampledGPR(
                k,
                cfg.gpr_hyper_points,
                cfg.gpr_train_points,
                cfg.gpr_restarts,
                optimize,
                seed,
                cfg.predict_batch,
                cfg.gpr_basis,
                cfg.blas_threads,
            ),
        )
    raise ValueError(f"unknown model '{name}' (one of {', '.join(MODEL_LABELS)})")


def fitted_kernel(model: Pipeline) -> Kernel | None:
    last = model[-1]
    return getattr(last, "kernel_", None)
