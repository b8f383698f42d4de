"""Stereo KLT front end (after Sun et al. 2018's image processor).

Per frame: KLT-track the left features from the previous left image (first guess from
the gyro rotation), reject outliers with two-point RANSAC using that rotation, end tracks
that reached the maximum length, detect new corners (FAST or Shi-Tomasi) where the grid
has room, and match every left feature into the right image with KLT, checked against
the calibrated epipolar geometry and a plausible depth range.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from vio.camera import StereoRig
from vio.features import FrameFeatures
from vio.options import FrontEndOptions
from vio.ransac import two_point_ransac


@dataclass
class _Tracks:
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    px0: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    xy0: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    px1: np.ndarray = field(default_factory=lambda: np.full((0, 2), np.nan, np.float32))
    length: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def select(self, keep: np.ndarray) -> _Tracks:
        return _Tracks(self.ids[keep], self.px0[keep], self.xy0[keep], self.px1[keep], self.length[keep])

    def __len__(self) -> int:
        return len(self.ids)


class StereoTracker:
    """Stable feature ids across frames; `process` returns the frame's FrameFeatures."""

    def __init__(self, rig: StereoRig, options: FrontEndOptions | None = None):
        self.rig = rig
        self.options = options or FrontEndOptions()
        o = self.options
        self._klt = dict(
            winSize=(o.klt_window_px, o.klt_window_px),
            maxLevel=o.klt_pyramid_levels,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, o.klt_max_iterations, o.klt_epsilon),
        )
        self._fast = cv2.FastFeatureDetector_create(threshold=o.fast_threshold, nonmaxSuppression=True)
        self._prev_img: np.ndarray | None = None
        self._tracks = _Tracks()
        self._next_id = 0
        self._rng = np.random.default_rng(0)
        self.timings_ms: dict[str, float] = {}

    def reset(self) -> None:
        self._prev_img = None
        self._tracks = _Tracks()

    def process(
        self, t_ns: int, left: np.ndarray, right: np.ndarray, R_cam_cur_prev: np.ndarray | None = None
    ) -> FrameFeatures:
        """Track into the new stereo frame; `R_cam_cur_prev` rotates previous-cam0 to current-cam0 vectors."""
        o = self.options
        t0 = time.perf_counter()
        if o.histogram_equalisation:
            left, right = cv2.equalizeHist(left), cv2.equalizeHist(right)
        # OpenCV's Python binding cannot take prebuilt pyramids, so KLT gets the images.
        t1 = time.perf_counter()
        tracks, disparity, n_tracked = self._track_temporal(left, R_cam_cur_prev)
        t2 = time.perf_counter()
        tracks = self._add_new(left, tracks)
        t3 = time.perf_counter()
        xy1 = self._match_stereo(left, right, tracks)
        t4 = time.perf_counter()
        self._prev_img = left
        self._tracks = tracks
        self.timings_ms = {
            "equalise_ms": (t1 - t0) * 1e3,
            "temporal_ms": (t2 - t1) * 1e3,
            "detect_ms": (t3 - t2) * 1e3,
            "stereo_ms": (t4 - t3) * 1e3,
        }
        return FrameFeatures(t_ns, tracks.ids.copy(), tracks.xy0.copy(), xy1, disparity, n_tracked)

    # ------------------------------------------------------------- temporal
    def _track_temporal(self, img0, R_cam_cur_prev) -> tuple[_Tracks, float, int]:
        o, cam0 = self.options, self.rig.cam0
        prev = self._tracks
        if self._prev_img is None or len(prev) == 0:
            return _Tracks(), float("nan"), 0
        R = np.eye(3) if R_cam_cur_prev is None else R_cam_cur_prev
        guess = prev.px0.copy()
        rays = np.hstack([prev.xy0, np.ones((len(prev), 1))]) @ R.T
        front = rays[:, 2] > 1e-3
        if np.any(front):
            g = cam0.distort(rays[front, :2] / rays[front, 2:3]).astype(np.float32)
            ok = cam0.inside(g)
            guess[np.where(front)[0][ok]] = g[ok]
        cur, status, err = cv2.calcOpticalFlowPyrLK(
            self._prev_img,
            img0,
            prev.px0.reshape(-1, 1, 2),
            guess.reshape(-1, 1, 2).copy(),
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
            **self._klt,
        )
        cur = cur.reshape(-1, 2)
        keep = (status.reshape(-1) == 1) & (err.reshape(-1) < o.klt_max_error) & cam0.inside(cur, o.border_px)
        if o.klt_backward_check_px > 0 and np.any(keep):
            back, st_b, _ = cv2.calcOpticalFlowPyrLK(
                img0,
                self._prev_img,
                cur.reshape(-1, 1, 2),
                prev.px0.reshape(-1, 1, 2).copy(),
                flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                **self._klt,
            )
            fb = np.linalg.norm(back.reshape(-1, 2) - prev.px0, axis=1)
            keep &= (st_b.reshape(-1) == 1) & (fb < o.klt_backward_check_px)
        idx = np.where(keep)[0]
        xy_cur = cam0.undistort(cur[idx])
        inl = two_point_ransac(
            prev.xy0[idx],
            xy_cur,
            R,
            o.ransac_threshold_px / cam0.focal_px,
            o.ransac_iterations,
            self._rng,
            o.ransac_min_points,
        )
        idx, xy_cur = idx[inl], xy_cur[inl]
        # First guess of the right-image match: last frame's match moved like the left point.
        px1_guess = (prev.px1[idx] + (cur[idx] - prev.px0[idx])).astype(np.float32)
        tracks = _Tracks(prev.ids[idx], cur[idx].astype(np.float32), xy_cur, px1_guess, prev.length[idx] + 1)
        # Parallax for the stillness test: the image motion the gyro's rotation does not explain.
        motion = np.linalg.norm(cur[idx] - guess[idx], axis=1)
        disparity = float(np.median(motion)) if len(motion) else float("nan")
        n_tracked = len(tracks)
        tracks = tracks.select(tracks.length < o.max_track_length)
        return tracks, disparity, n_tracked

    # ------------------------------------------------------------ detection
    def _add_new(self, left: np.ndarray, tracks: _Tracks) -> _Tracks:
        o = self.options
        h, w = left.shape[:2]
        room = o.max_features - len(tracks)
        if room < max(1, int(o.detect_min_room * o.max_features)):
            return tracks  # not worth a detection pass yet
        mask = np.zeros((h, w), np.uint8)
        b = o.border_px
        mask[b : h - b, b : w - b] = 255
        r = max(round(o.min_distance_px), 1)
        for x, y in tracks.px0:
            cv2.circle(mask, (int(x), int(y)), r, 0, -1)
        pts, score = self._detect(left, mask)
        if len(pts) == 0:
            return tracks
        pts, score = _best_per_cell(pts, score, max(o.min_distance_px, 1.0))
        # Grid bucketing: each cell of the grid gets at most its share of features.
        cells = o.grid_rows * o.grid_cols
        quota = int(np.ceil(o.max_features / cells))
        cell_new = _cell_of(pts, w, h, o.grid_rows, o.grid_cols)
        count = np.bincount(_cell_of(tracks.px0, w, h, o.grid_rows, o.grid_cols), minlength=cells)
        allowed = np.maximum(quota - count, 0)
        order = np.lexsort((-score, cell_new))
        sorted_cells = cell_new[order]
        first = np.searchsorted(sorted_cells, np.arange(cells))
        rank = np.arange(len(order)) - first[sorted_cells]
        chosen = order[rank < allowed[sorted_cells]]
        chosen = chosen[np.argsort(-score[chosen])][:room]
        new_px = pts[chosen].astype(np.float32)
        n = len(new_px)
        if n == 0:
            return tracks
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        return _Tracks(
            np.concatenate([tracks.ids, ids]),
            np.vstack([tracks.px0, new_px]),
            np.vstack([tracks.xy0, self.rig.cam0.undistort(new_px)]),
            np.vstack([tracks.px1, np.full((n, 2), np.nan, np.float32)]),
            np.concatenate([tracks.length, np.ones(n, np.int64)]),
        )

    def _detect(self, img: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o = self.options
        if o.detector == "fast":
            kps = self._fast.detect(img, mask)
            if not kps:
                return np.zeros((0, 2)), np.zeros(0)
            pts = cv2.KeyPoint_convert(kps).astype(np.float64)
            score = np.fromiter((k.response for k in kps), dtype=np.float64, count=len(kps))
            return pts, score
        c = cv2.goodFeaturesToTrack(img, o.max_features * 3, o.gftt_quality, o.min_distance_px, mask=mask)
        if c is None:
            return np.zeros((0, 2)), np.zeros(0)
        pts = c.reshape(-1, 2).astype(np.float64)
        return pts, -np.arange(len(pts), dtype=np.float64)  # returned strongest first

    # --------------------------------------------------------------- stereo
    def _match_stereo(self, img0, img1, tracks: _Tracks) -> np.ndarray:
        o, rig = self.options, self.rig
        n = len(tracks)
        xy1 = np.full((n, 2), np.nan)
        if n == 0:
            return xy1
        guess = np.empty((n, 2), np.float32)
        have = np.all(np.isfinite(tracks.px1), axis=1)
        guess[have] = tracks.px1[have]
        p = np.hstack([tracks.xy0[~have], np.ones(((~have).sum(), 1))]) * o.stereo_guess_depth_m
        p1 = p @ rig.R_cam1_cam0.T + rig.p_cam0_in_cam1
        if len(p1):
            guess[~have] = rig.cam1.distort(p1[:, :2] / p1[:, 2:3]).astype(np.float32)
        bad_guess = ~rig.cam1.inside(guess)
        guess[bad_guess] = tracks.px0[bad_guess]
        px1, status, err = cv2.calcOpticalFlowPyrLK(
            img0,
            img1,
            tracks.px0.reshape(-1, 1, 2),
            guess.reshape(-1, 1, 2).copy(),
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
            **self._klt,
        )
        px1 = px1.reshape(-1, 2)
        ok = (
            (status.reshape(-1) == 1)
            & (err.reshape(-1) < o.klt_max_error)
            & rig.cam1.inside(px1, o.border_px)
        )
        idx = np.where(ok)[0]
        cand = rig.cam1.undistort(px1[idx])
        epi = rig.epipolar_distance(tracks.xy0[idx], cand) * rig.cam1.focal_px
        depth = rig.stereo_depth(tracks.xy0[idx], cand)
        good = (epi < o.stereo_epipolar_px) & (depth > o.stereo_min_depth_m) & (depth < o.stereo_max_depth_m)
        idx, cand = idx[good], cand[good]
        xy1[idx] = cand
        tracks.px1[:] = np.nan
        tracks.px1[idx] = px1[idx]
        return xy1


def _cell_of(px: np.ndarray, w: int, h: int, rows: int, cols: int) -> np.ndarray:
    px = np.asarray(px).reshape(-1, 2)
    c = np.clip((px[:, 0] * cols / w).astype(int), 0, cols - 1)
    r = np.clip((px[:, 1] * rows / h).astype(int), 0, rows - 1)
    return r * cols + c


def _best_per_cell(pts: np.ndarray, score: np.ndarray, cell_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Keep the strongest corner per cell_px-sized cell (a cheap minimum-distance rule)."""
    key = (pts[:, 1] // cell_px).astype(np.int64) * 100_000 + (pts[:, 0] // cell_px).astype(np.int64)
    order = np.lexsort((-score, key))
    first = np.r_[True, key[order][1:] != key[order][:-1]]
    keep = order[first]
    return pts[keep], score[keep]
