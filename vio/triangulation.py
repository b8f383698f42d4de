"""Feature triangulation, vectorised over features: linear initial guess, then Gauss-Newton
on the inverse-depth parameters (alpha, beta, rho) = (x/z, y/z, 1/z) in the anchor camera.

Views are padded to a common count with a mask, so one numpy pass handles all features.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Views:
    """Camera views of F features, padded to V views each (mask False for padding).

    R_world_cam (F, V, 3, 3), p_cam_in_world (F, V, 3), xy (F, V, 2) normalised measurements,
    sigma (F, V) measurement noise in normalised units. View 0 of each feature is its anchor.
    """

    R_world_cam: np.ndarray
    p_cam_in_world: np.ndarray
    xy: np.ndarray
    mask: np.ndarray
    sigma: np.ndarray


@dataclass
class TriangulationResult:
    p_feat_in_world: np.ndarray  # (F, 3)
    valid: np.ndarray  # (F,) bool
    rms_error: np.ndarray  # (F,) normalised units (whitened residual RMS)


def triangulate(
    views: Views,
    *,
    iterations: int = 8,
    min_depth_m: float = 0.2,
    max_depth_m: float = 80.0,
    max_whitened_rms: float = 4.0,
    max_condition_number: float = 1e7,
) -> TriangulationResult:
    F = views.xy.shape[0]
    if F == 0:
        return TriangulationResult(np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0))
    m = views.mask.astype(np.float64)
    R_wA = views.R_world_cam[:, 0]
    p_A = views.p_cam_in_world[:, 0]
    # Relative poses: point in view c = R_cA p_A + t_cA.
    R_cA = np.einsum("fvji,fjk->fvik", views.R_world_cam, R_wA)
    t_cA = np.einsum("fvji,fvj->fvi", views.R_world_cam, (p_A[:, None, :] - views.p_cam_in_world))
    R_cA[~views.mask] = np.eye(3)
    t_cA[~views.mask] = 0.0
    z = np.where(views.mask[..., None], views.xy, 0.0)
    w = np.where(views.mask, 1.0 / np.where(views.mask, views.sigma, 1.0), 0.0)  # whitening weights

    X0 = _linear_guess(R_cA, t_cA, z, m)
    ok = np.isfinite(X0).all(axis=1) & (X0[:, 2] > 1e-6)
    X0[~ok] = [0.0, 0.0, 1.0]
    theta = np.stack([X0[:, 0] / X0[:, 2], X0[:, 1] / X0[:, 2], 1.0 / X0[:, 2]], axis=1)

    lam = np.full(F, 1e-3)
    cost = _cost(theta, R_cA, t_cA, z, w)
    for _ in range(iterations):
        r, J = _residual_jacobian(theta, R_cA, t_cA, z, w)
        H = np.einsum("fvki,fvkj->fij", J, J)
        b = np.einsum("fvki,fvk->fi", J, r)
        Hd = H + lam[:, None, None] * (
            np.eye(3) * np.maximum(np.diagonal(H, axis1=1, axis2=2), 1e-12)[:, None, :]
        )
        try:
            step = np.linalg.solve(Hd, b[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = np.zeros_like(theta)
            for f in range(F):
                try:
                    step[f] = np.linalg.solve(Hd[f], b[f])
                except np.linalg.LinAlgError:
                    ok[f] = False
        cand = theta + step
        new_cost = _cost(cand, R_cA, t_cA, z, w)
        better = np.isfinite(new_cost) & (new_cost <= cost)
        theta[better] = cand[better]
        cost[better] = new_cost[better]
        lam = np.where(better, lam * 0.3, lam * 10.0)
        lam = np.clip(lam, 1e-8, 1e6)
        if np.all(~better | (np.abs(step) <= 1e-7 * (1.0 + np.abs(theta))).all(axis=1)):
            break  # converged (or stuck) everywhere

    r, J = _residual_jacobian(theta, R_cA, t_cA, z, w)
    H = np.einsum("fvki,fvkj->fij", J, J)
    n_res = np.maximum(2.0 * m.sum(axis=1), 1.0)
    rms = np.sqrt(np.einsum("fvk,fvk->f", r, r) / n_res)
    sv = np.linalg.svd(H, compute_uv=False)
    cond = sv[:, 0] / np.maximum(sv[:, -1], 1e-300)

    rho = theta[:, 2]
    p_in_A = (
        np.stack([theta[:, 0], theta[:, 1], np.ones(F)], axis=1)
        / np.where(np.abs(rho) > 1e-12, rho, np.nan)[:, None]
    )
    depth_A = p_in_A[:, 2]
    g = (
        np.einsum("fvij,fj->fvi", R_cA, np.stack([theta[:, 0], theta[:, 1], np.ones(F)], axis=1))
        + rho[:, None, None] * t_cA
    )
    depth_views = g[..., 2] / np.where(np.abs(rho) > 1e-12, rho, np.nan)[:, None]
    in_front = np.all((depth_views > min_depth_m) | ~views.mask, axis=1)
    valid = (
        ok
        & np.isfinite(depth_A)
        & (depth_A > min_depth_m)
        & (depth_A < max_depth_m)
        & in_front
        & (rms < max_whitened_rms)
        & (cond < max_condition_number)
    )
    p_world = np.einsum("fij,fj->fi", R_wA, np.nan_to_num(p_in_A)) + p_A
    return TriangulationResult(p_world, valid, rms)


def _linear_guess(R_cA, t_cA, z, m) -> np.ndarray:
    """Point (anchor frame) nearest to all viewing rays in the least-squares sense."""
    b = np.concatenate([z, np.ones((*z.shape[:2], 1))], axis=2)
    d = np.einsum("fvji,fvj->fvi", R_cA, b)  # ray directions in the anchor frame: R_Ac b
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    o = -np.einsum("fvji,fvj->fvi", R_cA, t_cA)  # camera centres in the anchor frame
    P = np.eye(3) - d[..., :, None] * d[..., None, :]
    P *= m[..., None, None]
    A = P.sum(axis=1)
    rhs = np.einsum("fvij,fvj->fi", P, o)
    out = np.full((len(A), 3), np.nan)
    det = np.linalg.det(A)
    good = np.abs(det) > 1e-12
    if np.any(good):
        out[good] = np.linalg.solve(A[good], rhs[good][..., None])[..., 0]
    return out


def _project(theta, R_cA, t_cA):
    a = np.stack([theta[:, 0], theta[:, 1], np.ones(len(theta))], axis=1)
    g = np.einsum("fvij,fj->fvi", R_cA, a) + theta[:, 2][:, None, None] * t_cA
    return g


def _cost(theta, R_cA, t_cA, z, w) -> np.ndarray:
    g = _project(theta, R_cA, t_cA)
    gz = g[..., 2]
    bad = np.any((gz <= 1e-9) & (w > 0), axis=1)
    gz = np.where(gz > 1e-9, gz, 1.0)
    r = (z - g[..., :2] / gz[..., None]) * w[..., None]
    c = np.einsum("fvk,fvk->f", r, r)
    c[bad] = np.inf
    return c


def _residual_jacobian(theta, R_cA, t_cA, z, w):
    g = _project(theta, R_cA, t_cA)
    gz = np.where(np.abs(g[..., 2]) > 1e-9, g[..., 2], 1e-9)
    h = g[..., :2] / gz[..., None]
    r = (z - h) * w[..., None]
    dh_dg = np.zeros((*g.shape[:2], 2, 3))
    dh_dg[..., 0, 0] = 1.0 / gz
    dh_dg[..., 1, 1] = 1.0 / gz
    dh_dg[..., 0, 2] = -g[..., 0] / gz**2
    dh_dg[..., 1, 2] = -g[..., 1] / gz**2
    dg_dtheta = np.stack([R_cA[..., :, 0], R_cA[..., :, 1], t_cA], axis=-1)  # (F, V, 3, 3)
    J = np.einsum("fvij,fvjk->fvik", dh_dg, dg_dtheta) * w[..., None, None]
    return r, J
