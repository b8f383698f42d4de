"""EKF updates shared by the updaters (Kalman, QR-compressed and information form) and chi-square gates."""

from __future__ import annotations

from functools import cache

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.stats import chi2

from vio.state import State

JITTER = 1e-9


@cache
def chi2_threshold(dof: int, quantile: float) -> float:
    """The chi-square value a whitened residual of `dof` dimensions stays below with `quantile`."""
    return float(chi2.ppf(quantile, dof))


def compress(H: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """QR compression (Mourikis 2007): rows of (H, r) with white unit noise -> at most dim(x) rows."""
    n_rows, n_cols = H.shape
    if n_rows <= n_cols:
        return H, r
    Rfull = np.linalg.qr(np.hstack([H, r[:, None]]), mode="r")
    return Rfull[:n_cols, :n_cols], Rfull[:n_cols, n_cols]


def ekf_update(state: State, H: np.ndarray, r: np.ndarray, noise_var: float | np.ndarray = 1.0) -> np.ndarray:
    """Apply z = H dx + n (n ~ N(0, diag(noise_var))) to the state; returns the correction dx."""
    P = state.P
    PHt = P @ H.T
    S = H @ PHt
    S[np.diag_indices_from(S)] += noise_var
    try:
        c = cho_factor(S, lower=False, check_finite=False)
        K_T = cho_solve(c, PHt.T, check_finite=False)  # (m, n) = S^-1 H P
    except np.linalg.LinAlgError:
        K_T = np.linalg.lstsq(S, PHt.T, rcond=None)[0]
    dx = K_T.T @ r
    state.P = P - PHt @ K_T
    state.symmetrise()
    _clip_negative_diagonal(state)
    state.apply_correction(dx)
    return dx


def information_update(state: State, Y: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Apply whitened measurements given as Y = H^T H and b = H^T r; returns dx.

    P+ = L (I + L^T Y L)^-1 L^T and dx = P+ b with P = L L^T: symmetric and positive by
    construction. When P is not positive definite, Y is factored instead (eigen square root)
    and the Kalman form is used."""
    from scipy.linalg import cholesky, solve_triangular

    P = state.P
    # A fresh clone duplicates the IMU pose, so P is singular: a relative jitter of 1e-9 on the
    # diagonal (far below any variance that matters) makes it factorable.
    Pj = P + np.diag(JITTER * np.diag(P) + 1e-300)
    try:
        L = cholesky(Pj, lower=True, check_finite=False)
        M = L.T @ Y @ L
        M[np.diag_indices_from(M)] += 1.0
        C = cholesky(0.5 * (M + M.T), lower=False, check_finite=False)  # M = C^T C
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(0.5 * (Y + Y.T))
        keep = w > 1e-12 * max(float(w.max()), 1e-300)
        H = np.sqrt(w[keep])[:, None] * V[:, keep].T
        r = (V[:, keep].T @ b) / np.sqrt(w[keep])
        return ekf_update(state, H, r, 1.0)
    Gt = solve_triangular(C, L.T, trans="T", lower=False, check_finite=False)  # G = L C^-1
    dx = Gt.T @ (Gt @ b)
    state.P = Gt.T @ Gt
    state.symmetrise()
    state.apply_correction(dx)
    return dx


def mahalanobis_sq(H: np.ndarray, r: np.ndarray, P: np.ndarray, noise_var: float | np.ndarray = 1.0) -> float:
    S = H @ P @ H.T
    S[np.diag_indices_from(S)] += noise_var
    return float(r @ np.linalg.solve(S, r))


def _clip_negative_diagonal(state: State) -> None:
    d = np.diag(state.P)
    if np.any(d < 0):
        idx = np.where(d < 0)[0]
        state.P[idx, idx] = 1e-12
