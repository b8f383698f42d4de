"""The MSCKF update (Mourikis & Roumeliotis 2007; stereo model of Sun et al. 2018).

For each feature seen in at least `min_observation_clones` clones: triangulate it from the
current clone estimates, linearise every cam0/cam1 observation at the clones' first
estimates (FEJ), project the residual onto the left null space of the feature Jacobian,
gate it with a chi-square test, stack all features and update (QR-compressed, or in the
equivalent and faster information form when there are more rows than states).

Measurements are normalised image coordinates, whitened by `pixel_sigma_px / focal`.
Everything is vectorised over the observations; features with the same number of
measurement rows share one batched QR.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio.camera import StereoRig
from vio.ekf import chi2_threshold, compress, ekf_update, information_update
from vio.features import FeatureTrack
from vio.options import MsckfOptions
from vio.state import State
from vio.triangulation import Views, triangulate


@dataclass
class UpdateStats:
    candidates: int = 0
    triangulation_failed: int = 0
    misfit: int = 0  # features the estimate cannot explain: poor reprojection or failed gate
    gated_out: int = 0
    used: int = 0
    rows: int = 0

    def merge(self, other: UpdateStats) -> None:
        for k in ("candidates", "triangulation_failed", "misfit", "gated_out", "used", "rows"):
            setattr(self, k, getattr(self, k) + getattr(other, k))


@dataclass
class _Observations:
    """Flattened views of the features to update (one row pair each)."""

    feat: np.ndarray  # (V,) feature index
    clone: np.ndarray  # (V,) clone position in the window
    cam: np.ndarray  # (V,) 0 or 1
    xy: np.ndarray  # (V, 2)
    slot: np.ndarray  # (V,) view number within its feature
    n_views: np.ndarray  # (F,)


class MsckfUpdater:
    def __init__(self, options: MsckfOptions, rig: StereoRig):
        self.options = options
        self.rig = rig
        self.sigma = np.array(
            [options.pixel_sigma_px / rig.cam0.focal_px, options.pixel_sigma_px / rig.cam1.focal_px]
        )

    def update(self, state: State, tracks: list[FeatureTrack], *, strict: bool = True) -> UpdateStats:
        """Use `tracks` (their observations at clone times) in one EKF update.

        `strict` False skips the reprojection test of the triangulation (the gate still applies)."""
        stats = UpdateStats(candidates=len(tracks))
        obs, tracks = self._collect(state, tracks)
        if obs is None:
            return stats
        p_feat, valid, misfit = self._triangulate(state, obs, strict)
        stats.triangulation_failed = int(np.sum(~valid))
        stats.misfit = int(np.sum(misfit))
        if not np.any(valid):
            return stats
        keep_views = valid[obs.feat]
        remap = np.cumsum(valid) - 1
        obs = _Observations(
            remap[obs.feat[keep_views]],
            obs.clone[keep_views],
            obs.cam[keep_views],
            obs.xy[keep_views],
            obs.slot[keep_views],
            obs.n_views[valid],
        )
        p_feat = p_feat[valid]
        blocks, passed = self._project_and_gate(state, obs, p_feat)
        stats.gated_out = int(len(p_feat) - passed)
        stats.misfit += stats.gated_out
        stats.used = int(passed)
        if blocks:
            stats.rows = sum(len(r) for _, _, r in blocks)
            stacked_update(state, blocks, qr=self.options.tall_update == "qr")
        return stats

    # ----------------------------------------------------------- assembling
    def _collect(self, state: State, tracks: list[FeatureTrack]):
        """Flatten the observations of the usable tracks into views (cam0, then cam1 if matched)."""
        clone_t = np.array([c.t_ns for c in state.clones], dtype=np.int64)
        tracks = sorted(tracks, key=len, reverse=True)[: self.options.max_features_per_update]
        tracks = [tr for tr in tracks if len(tr) >= self.options.min_observation_clones]
        if not tracks or len(clone_t) == 0:
            return None, []
        owner = np.concatenate([np.full(len(tr), f) for f, tr in enumerate(tracks)])
        t = np.concatenate([tr.t_ns for tr in tracks]).astype(np.int64)
        xy0 = np.concatenate([tr.xy0 for tr in tracks]).reshape(-1, 2)
        xy1 = np.concatenate([tr.xy1 for tr in tracks]).reshape(-1, 2)
        j = np.minimum(np.searchsorted(clone_t, t), len(clone_t) - 1)
        inside = clone_t[j] == t
        ok_feat = np.bincount(owner[inside], minlength=len(tracks)) >= self.options.min_observation_clones
        keep = inside & ok_feat[owner]
        if not np.any(keep):
            return None, []
        owner = (np.cumsum(ok_feat) - 1)[owner[keep]]
        j, xy0, xy1 = j[keep], xy0[keep], xy1[keep]
        kept = [tr for tr, ok in zip(tracks, ok_feat, strict=True) if ok]
        stereo = np.all(np.isfinite(xy1), axis=1)
        # Views: every cam0 observation, followed by its cam1 one when matched.
        n_obs = len(owner)
        order = np.argsort(np.concatenate([np.arange(n_obs) * 2, np.where(stereo)[0] * 2 + 1]), kind="stable")
        feat = np.concatenate([owner, owner[stereo]])[order]
        clone = np.concatenate([j, j[stereo]])[order]
        cam = np.concatenate([np.zeros(n_obs, int), np.ones(int(stereo.sum()), int)])[order]
        xy = np.concatenate([xy0, xy1[stereo]])[order]
        n_views = np.bincount(feat, minlength=len(kept))
        start = np.concatenate([[0], np.cumsum(n_views)[:-1]])
        slot = np.arange(len(feat)) - start[feat]
        return _Observations(feat, clone, cam, xy, slot, n_views), kept

    def _camera_poses(self, state: State, fej: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """World poses of the IMU and of both cameras for every clone."""
        if fej:
            R_wi = np.stack([c.R_world_imu_fej for c in state.clones])
            p_wi = np.stack([c.p_imu_in_world_fej for c in state.clones])
        else:
            R_wi = np.stack([c.R_world_imu for c in state.clones])
            p_wi = np.stack([c.p_imu_in_world for c in state.clones])
        return R_wi, p_wi, state.R_imu_cam0, state.p_cam0_in_imu

    def _triangulate(
        self, state: State, obs: _Observations, strict: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Feature positions, which are usable, and which reproject badly (the state does not fit)."""
        R_wi, p_wi, R_ic, p_ci = self._camera_poses(state, fej=False)
        R_10, t_10 = self.rig.R_cam1_cam0, self.rig.p_cam0_in_cam1
        R_wc0 = R_wi @ R_ic
        p_wc0 = p_wi + R_wi @ p_ci
        R_wc1 = R_wc0 @ R_10.T
        p_wc1 = p_wc0 + np.einsum("nij,j->ni", R_wc0, -R_10.T @ t_10)
        F, V = len(obs.n_views), int(obs.n_views.max())
        R = np.tile(np.eye(3), (F, V, 1, 1))
        p = np.zeros((F, V, 3))
        xy = np.zeros((F, V, 2))
        mask = np.zeros((F, V), bool)
        sigma = np.ones((F, V))
        is1 = obs.cam == 1
        R[obs.feat, obs.slot] = np.where(is1[:, None, None], R_wc1[obs.clone], R_wc0[obs.clone])
        p[obs.feat, obs.slot] = np.where(is1[:, None], p_wc1[obs.clone], p_wc0[obs.clone])
        xy[obs.feat, obs.slot] = obs.xy
        mask[obs.feat, obs.slot] = True
        sigma[obs.feat, obs.slot] = self.sigma[obs.cam]
        o = self.options
        res = triangulate(
            Views(R, p, xy, mask, sigma),
            iterations=o.triangulation_iterations,
            min_depth_m=o.min_depth_m,
            max_depth_m=o.max_depth_m,
            max_whitened_rms=o.max_reprojection_px / o.pixel_sigma_px if strict else np.inf,
            max_condition_number=o.max_condition_number,
        )
        return (
            res.p_feat_in_world,
            res.valid,
            ~res.valid & ~(res.rms_error < o.max_reprojection_px / o.pixel_sigma_px),
        )

    def measurement_jacobians(self, state: State, obs: _Observations, p_feat: np.ndarray):
        """Whitened residuals (V, 2) and Jacobians per view: clone pose (V, 2, 6), feature (V, 2, 3),
        extrinsics (V, 2, 6). Residuals use current estimates, Jacobians the first estimates."""
        R_wi, p_wi, R_ic, p_ci = self._camera_poses(state, fej=False)
        R_wi_fej, p_wi_fej, _, _ = self._camera_poses(state, fej=True)
        R_10, t_10 = self.rig.R_cam1_cam0, self.rig.p_cam0_in_cam1
        pf = p_feat[obs.feat]
        j = obs.clone
        is1 = obs.cam == 1

        p_i = np.einsum("nji,nj->ni", R_wi[j], pf - p_wi[j])
        p_c0 = (p_i - p_ci) @ R_ic  # R_ic^T (p_i - p_ci) for each row
        p_c = np.where(is1[:, None], p_c0 @ R_10.T + t_10, p_c0)
        z = p_c[:, 2]
        h = p_c[:, :2] / z[:, None]
        w = 1.0 / self.sigma[obs.cam]
        r = (obs.xy - h) * w[:, None]

        dh = np.zeros((len(z), 2, 3))
        dh[:, 0, 0] = 1.0 / z
        dh[:, 1, 1] = 1.0 / z
        dh[:, 0, 2] = -p_c[:, 0] / z**2
        dh[:, 1, 2] = -p_c[:, 1] / z**2
        dh *= w[:, None, None]
        B = np.where(is1[:, None, None], R_10[None], np.eye(3)[None])  # d p_c / d p_c0
        A = B @ R_ic.T  # d p_c / d p_i
        dh_dpi = dh @ A  # (V, 2, 3)
        Rt_fej = np.transpose(R_wi_fej[j], (0, 2, 1))
        J_f = dh_dpi @ Rt_fej
        J_theta = J_f @ _skew_batch(pf - p_wi_fej[j])
        J_pos = -J_f
        J_pose = np.concatenate([J_theta, J_pos], axis=2)
        dh_dpc0 = dh @ B
        J_ext = np.concatenate([dh_dpc0 @ R_ic.T @ _skew_batch(p_i - p_ci), -(dh_dpc0 @ R_ic.T)], axis=2)
        return r, J_pose, J_f, J_ext

    def _project_and_gate(self, state: State, obs: _Observations, p_feat: np.ndarray):
        """Null-space projected, gated rows, computed per group of features of similar size.

        Features are grouped by their number of measurement rows rounded up to a short ladder of
        sizes (zero rows pad the rest: Householder reflections leave them zero), so a few batched
        passes cover the update. Returns [(columns, H (rows, len(columns)), r (rows,))]: each group
        only carries the state columns its features touch (their clones and the extrinsics)."""
        r, J_pose, J_f, J_ext = self.measurement_jacobians(state, obs, p_feat)
        n_rows = 2 * obs.n_views
        n_pad_all = _ROW_LADDER[np.searchsorted(_ROW_LADDER, n_rows)]
        blocks = []
        passed = 0
        ext = state.extrinsics_index
        base = state.clone_index(0)
        for n in np.unique(n_pad_all):
            feats = np.where(n_pad_all == n)[0]
            G = len(feats)
            local = np.full(len(obs.n_views), -1)
            local[feats] = np.arange(G)
            sel = np.where(local[obs.feat] >= 0)[0]
            g = local[obs.feat[sel]]
            rows = 2 * obs.slot[sel][:, None] + np.arange(2)  # (S, 2)
            clones = np.unique(obs.clone[sel])
            col_of_clone = np.full(len(state.clones), -1)
            col_of_clone[clones] = 6 * np.arange(len(clones))
            n_ext = 6 if ext is not None else 0
            n_cols = 6 * len(clones) + n_ext
            columns = (base + 6 * clones[:, None] + np.arange(6)).reshape(-1)
            if ext is not None:
                columns = np.concatenate([columns, ext + np.arange(6)])
            A = np.zeros((G, n, n_cols + 1))  # [H_x | r] on the group's columns
            Hf = np.zeros((G, n, 3))
            cols = col_of_clone[obs.clone[sel]][:, None] + np.arange(6)
            A[g[:, None, None], rows[:, :, None], cols[:, None, :]] = J_pose[sel]
            if ext is not None:
                ecols = 6 * len(clones) + np.arange(6)
                A[g[:, None, None], rows[:, :, None], ecols[None, None, :]] = J_ext[sel]
            A[g[:, None], rows, n_cols] = r[sel]
            Hf[g[:, None], rows, :] = J_f[sel]
            A = _left_nullspace_project(Hf, A)
            Ho, ro = A[:, :, :n_cols], A[:, :, n_cols]
            # Chi-square gate per feature: ro^T (Ho P Ho^T + I)^-1 ro (padding rows give identity).
            P_cc = state.P[np.ix_(columns, columns)]
            HoP = (Ho.reshape(-1, n_cols) @ P_cc).reshape(G, n - 3, n_cols)
            S = HoP @ np.transpose(Ho, (0, 2, 1))
            S += np.eye(n - 3)[None]
            gamma = np.einsum("gi,gi->g", ro, np.linalg.solve(S, ro[..., None])[..., 0])
            dof = n_rows[feats] - 3
            ok = gamma < np.array([chi2_threshold(int(d), self.options.chi2_quantile) for d in dof])
            passed += int(ok.sum())
            if np.any(ok):
                real = np.arange(n - 3)[None, :] < dof[ok][:, None]  # drop the padding rows
                blocks.append((columns, Ho[ok][real], ro[ok][real]))
        return blocks, passed


def stacked_update(
    state: State, blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]], *, qr: bool = False
) -> np.ndarray:
    """EKF update with whitened rows given on column subsets: [(columns, H, r)].

    Few rows: the usual Kalman form. More rows than states: the information form with the
    Cholesky factor of P, P+ = L (I + L^T Y L)^-1 L^T with Y = H^T H, which equals the QR-
    compressed update (Mourikis 2007) at a fraction of the cost of a tall QR (`qr` uses that)."""
    D = state.dim
    n_rows = sum(len(r) for _, _, r in blocks)
    if n_rows <= D or qr:
        H = np.zeros((n_rows, D))
        r = np.zeros(n_rows)
        i = 0
        for cols, Hb, rb in blocks:
            H[i : i + len(rb), cols] = Hb
            r[i : i + len(rb)] = rb
            i += len(rb)
        if n_rows > D:
            H, r = compress(H, r)
        return ekf_update(state, H, r, 1.0)
    Y = np.zeros((D, D))
    b = np.zeros(D)
    for cols, Hb, rb in blocks:
        Y[np.ix_(cols, cols)] += Hb.T @ Hb
        b[cols] += Hb.T @ rb
    return information_update(state, Y, b)


# Row counts the feature groups are padded to (a feature has 2 rows per camera observation).
_ROW_LADDER = np.array([6, 8, 10, 12, 16, 20, 24, 32, 40, 48, 64, 80, 96, 128, 160, 192, 256, 384, 512, 1024])


def _left_nullspace_project(Hf: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Rows of Q2^T A, where [Q1 Q2] is the QR basis of each feature Jacobian Hf (G, n, 3).

    Three Householder reflections per feature turn Hf into [R; 0]; applied to A they cost
    O(n D) instead of the O(n^2 D) of forming Q2 (Givens rotations in msckf_vio do the same).
    Hf and A are overwritten."""
    for k in range(3):
        x = Hf[:, k:, k]
        alpha = np.linalg.norm(x, axis=1)
        sign = np.where(x[:, 0] >= 0, 1.0, -1.0)
        v = x.copy()
        v[:, 0] += sign * alpha
        vv = np.einsum("gi,gi->g", v, v)
        scale = np.where(vv > 1e-300, 2.0 / np.where(vv > 1e-300, vv, 1.0), 0.0)
        sv = (scale[:, None] * v)[:, :, None]  # (G, m, 1)
        vt = v[:, None, :]  # (G, 1, m)
        Hf[:, k:, k:] -= sv * (vt @ Hf[:, k:, k:])
        A[:, k:, :] -= sv * (vt @ A[:, k:, :])
    return A[:, 3:, :]


def _skew_batch(v: np.ndarray) -> np.ndarray:
    S = np.zeros((*v.shape[:-1], 3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S
