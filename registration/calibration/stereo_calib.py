"""Stereo calibration from chessboard views.

Steps: detect the board in every image (unusable images are skipped with a
message), calibrate each camera on all of its views, dropping outlier views one
at a time, then calibrate the pair jointly on the views both cameras saw
(dropping outlier pairs the same way), and check the result by the epipolar
error and by the row disagreement of the corners after rectification.

Extrinsic convention: `T_cam1_cam0` maps left-camera coordinates into the right
camera (p_cam1 = R p_cam0 + t), which is what cv2.stereoCalibrate returns.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from flightlog import CameraCalibration
from registration.calibration.board import Chessboard
from registration.calibration.config import CalibrationConfig
from registration.calibration.detect import BoardDetection, DetectionError, detect_board_in_file
from registration.calibration.pairs import ImagePair
from registration.calibration.quality import epipolar_error_px, rectified_row_error_px

log = logging.getLogger(__name__)


class CalibrationError(Exception):
    """The calibration cannot be computed (too few usable views, inconsistent image sizes)."""


@dataclass
class ViewRecord:
    """One image pair: what was detected, its reprojection errors and whether it was used."""

    pair: ImagePair
    left: BoardDetection | None = None
    right: BoardDetection | None = None
    skipped: list[str] = field(default_factory=list)  # messages for images that could not be used
    mono_rms_px: list[float | None] = field(default_factory=lambda: [None, None])  # per camera
    stereo_rms_px: list[float | None] = field(default_factory=lambda: [None, None])
    dropped: list[str] = field(default_factory=list)  # why a view was dropped as an outlier

    @property
    def both_detected(self) -> bool:
        return self.left is not None and self.right is not None

    @property
    def used_in_stereo(self) -> bool:
        return self.stereo_rms_px[0] is not None


@dataclass
class MonoCalibration:
    """One camera's intrinsics from its views."""

    K: np.ndarray  # (3, 3)
    dist: np.ndarray  # (5,) k1, k2, p1, p2, k3 (= 0)
    rms_px: float
    n_views: int


@dataclass
class StereoCalibrationResult:
    board: Chessboard
    image_size: tuple[int, int]  # (width, height)
    K: tuple[np.ndarray, np.ndarray]  # left, right (3, 3)
    dist: tuple[np.ndarray, np.ndarray]  # left, right (5,) with k3 = 0
    R_cam1_cam0: np.ndarray  # (3, 3)
    t_cam1_cam0_m: np.ndarray  # (3,)
    F: np.ndarray  # fundamental matrix (undistorted pixels), x1^T F x0 = 0
    rms_px: float  # joint stereo RMS reprojection error
    mono: tuple[MonoCalibration, MonoCalibration]
    views: list[ViewRecord]
    epipolar_error_px: float  # mean |d(x1, F x0)| + |d(x0, F^T x1)| per corner (OpenCV sample's metric)
    rectified_row_error_px: tuple[float, float]  # mean and max |y_left - y_right| after rectification
    messages: list[str] = field(default_factory=list)  # skipped images and dropped views

    @property
    def T_cam1_cam0(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_cam1_cam0
        T[:3, 3] = self.t_cam1_cam0_m
        return T

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.t_cam1_cam0_m))

    @property
    def n_stereo_views(self) -> int:
        return sum(v.used_in_stereo for v in self.views)

    def camera_calibrations(
        self, T_body_cam0: np.ndarray | None = None, rate_hz: float = 20.0
    ) -> tuple[CameraCalibration, CameraCalibration]:
        """cam0 (left) and cam1 (right) as EuRoC calibrations: T_body_cam1 = T_body_cam0 T_cam0_cam1."""
        T_body_cam0 = np.eye(4) if T_body_cam0 is None else np.asarray(T_body_cam0, dtype=np.float64)
        if T_body_cam0.shape != (4, 4) or not np.all(np.isfinite(T_body_cam0)):
            raise ValueError("T_body_cam0 must be a finite 4x4 transform")
        T_body_cam1 = T_body_cam0 @ np.linalg.inv(self.T_cam1_cam0)
        cams = []
        for i, (K, d, T) in enumerate(zip(self.K, self.dist, (T_body_cam0, T_body_cam1), strict=True)):
            cams.append(
                CameraCalibration(
                    T_body_cam=T,
                    resolution=self.image_size,
                    intrinsics=(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])),
                    distortion_coefficients=tuple(float(v) for v in d[:4]),
                    rate_hz=rate_hz,
                    comment=(
                        f"cam{i} from chessboard stereo calibration ({self.n_stereo_views} views, "
                        f"stereo RMS {self.rms_px:.3f} px)"
                    ),
                )
            )
        return cams[0], cams[1]


def _robust_threshold(errors: np.ndarray, cfg: CalibrationConfig) -> float:
    median = float(np.median(errors))
    mad = float(np.median(np.abs(errors - median)))
    return max(cfg.outlier_floor_px, median + cfg.outlier_mad_k * 1.4826 * mad)


def drop_outlier_views(
    indices: Sequence[int],
    fit: Callable[[list[int]], np.ndarray],
    cfg: CalibrationConfig,
    on_drop: Callable[[int, float, float], None],
) -> tuple[list[int], np.ndarray]:
    """Refit without the worst view while it is an outlier; returns the kept views and their errors.

    `fit(views)` calibrates on `views` and returns one RMS error per view (px).
    """
    kept = list(indices)
    errors = fit(kept)
    while len(kept) > cfg.min_views:
        threshold = _robust_threshold(errors, cfg)
        worst = int(np.argmax(errors))
        if errors[worst] <= threshold:
            break
        on_drop(kept[worst], float(errors[worst]), threshold)
        del kept[worst]
        errors = fit(kept)
    return kept, errors


def _criteria(cfg: CalibrationConfig) -> tuple[int, int, float]:
    return (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, cfg.max_iter, cfg.eps)


class StereoCalibrator:
    """Calibrates a stereo pair from chessboard image pairs (see the module docstring)."""

    def __init__(self, board: Chessboard, config: CalibrationConfig | None = None):
        self.board = board
        self.cfg = config or CalibrationConfig()
        self._p_board = board.p_corners_in_board_m()

    # ------------------------------------------------------------- detection
    def detect(
        self, pairs: Sequence[ImagePair], progress: Callable[[], None] | None = None
    ) -> list[ViewRecord]:
        """Detect the board in every image; problems become messages in `ViewRecord.skipped`.
        Images whose size differs from the most common one are skipped too."""
        views = []
        for pair in pairs:
            view = ViewRecord(pair)
            for side, path in (("left", pair.left), ("right", pair.right)):
                try:
                    setattr(view, side, detect_board_in_file(path, self.board, self.cfg.detection))
                except DetectionError as exc:
                    view.skipped.append(f"{exc}; skipped")
            views.append(view)
            if progress is not None:
                progress()
        sizes = Counter(d.image_size for v in views for d in (v.left, v.right) if d is not None)
        if sizes:
            size = sizes.most_common(1)[0][0]
            for view in views:
                for side in ("left", "right"):
                    det = getattr(view, side)
                    if det is not None and det.image_size != size:
                        view.skipped.append(
                            f"{det.path}: image size {det.image_size} differs from {size}; skipped"
                        )
                        setattr(view, side, None)
        for view in views:
            for msg in view.skipped:
                log.warning("%s", msg)
        return views

    # ----------------------------------------------------------- calibration
    def _mono(
        self, views: list[ViewRecord], cam: int, size: tuple[int, int], messages: list[str]
    ) -> MonoCalibration:
        side = ("left", "right")[cam]
        usable = [i for i, v in enumerate(views) if getattr(v, side) is not None]
        if len(usable) < 3:
            raise CalibrationError(f"{side} camera: only {len(usable)} images with a complete board (need 3)")
        fitted: dict[str, object] = {}

        def fit(idx: list[int]) -> np.ndarray:
            pts = [getattr(views[i], side).corners_px for i in idx]
            rms, K, dist, _, _, _, _, per_view = cv2.calibrateCameraExtended(
                [self._p_board] * len(idx),
                pts,
                size,
                None,
                None,
                flags=cv2.CALIB_FIX_K3,
                criteria=_criteria(self.cfg),
            )
            fitted.update(rms=rms, K=K, dist=dist.ravel()[:5])
            return per_view.ravel()

        def on_drop(i: int, err: float, thr: float) -> None:
            msg = f"{getattr(views[i], side).path}: {side} view dropped, RMS {err:.3f} px > {thr:.3f} px"
            views[i].dropped.append(msg)
            messages.append(msg)
            log.info("%s", msg)

        kept, errors = drop_outlier_views(usable, fit, self.cfg, on_drop)
        for i, err in zip(kept, errors, strict=True):
            views[i].mono_rms_px[cam] = float(err)
        return MonoCalibration(fitted["K"], fitted["dist"], float(fitted["rms"]), len(kept))  # type: ignore[arg-type]

    def calibrate_views(self, views: list[ViewRecord]) -> StereoCalibrationResult:
        """Calibrate from detections (as returned by `detect`)."""
        messages = [m for v in views for m in v.skipped]
        sizes = {d.image_size for v in views for d in (v.left, v.right) if d is not None}
        if not sizes:
            raise CalibrationError("no image with a complete chessboard")
        size = next(iter(sizes))
        mono = (self._mono(views, 0, size, messages), self._mono(views, 1, size, messages))
        candidates = [i for i, v in enumerate(views) if v.both_detected and not v.dropped]
        if len(candidates) < 3:
            raise CalibrationError(
                f"only {len(candidates)} usable pairs with the board in both images (need 3)"
            )

        flags = cv2.CALIB_FIX_K3
        flags |= (
            cv2.CALIB_USE_INTRINSIC_GUESS if self.cfg.refine_intrinsics_in_stereo else cv2.CALIB_FIX_INTRINSIC
        )
        fitted: dict[str, object] = {}

        def fit(idx: list[int]) -> np.ndarray:
            left = [views[i].left.corners_px for i in idx]  # type: ignore[union-attr]
            right = [views[i].right.corners_px for i in idx]  # type: ignore[union-attr]
            out = cv2.stereoCalibrateExtended(
                [self._p_board] * len(idx),
                left,
                right,
                mono[0].K.copy(),
                mono[0].dist.copy(),
                mono[1].K.copy(),
                mono[1].dist.copy(),
                size,
                None,
                None,
                flags=flags,
                criteria=_criteria(self.cfg),
            )
            rms, K0, d0, K1, d1, R, T, _E, F, _rv, _tv, per_view = out
            fitted.update(rms=rms, K0=K0, d0=d0.ravel()[:5], K1=K1, d1=d1.ravel()[:5], R=R, T=T.ravel(), F=F)
            per_view = per_view.reshape(-1, 2)
            fitted["per_view"] = per_view
            return per_view.max(axis=1)

        def on_drop(i: int, err: float, thr: float) -> None:
            msg = f"{views[i].pair.name}: stereo pair dropped, RMS {err:.3f} px > {thr:.3f} px"
            views[i].dropped.append(msg)
            messages.append(msg)
            log.info("%s", msg)

        kept, _ = drop_outlier_views(candidates, fit, self.cfg, on_drop)
        per_view = fitted["per_view"]
        for i, errs in zip(kept, per_view, strict=True):  # type: ignore[call-overload]
            views[i].stereo_rms_px = [float(errs[0]), float(errs[1])]

        K = (fitted["K0"], fitted["K1"])
        dist = (fitted["d0"], fitted["d1"])
        R, t, F = fitted["R"], fitted["T"], fitted["F"]
        left = [views[i].left.corners_px for i in kept]  # type: ignore[union-attr]
        right = [views[i].right.corners_px for i in kept]  # type: ignore[union-attr]
        epi = epipolar_error_px(left, right, K, dist, F)  # type: ignore[arg-type]
        rows = rectified_row_error_px(left, right, K, dist, R, t, size)  # type: ignore[arg-type]
        return StereoCalibrationResult(
            board=self.board,
            image_size=size,
            K=K,
            dist=dist,
            R_cam1_cam0=R,
            t_cam1_cam0_m=t,  # type: ignore[arg-type]
            F=F,
            rms_px=float(fitted["rms"]),
            mono=mono,
            views=views,  # type: ignore[arg-type]
            epipolar_error_px=epi,
            rectified_row_error_px=rows,
            messages=messages,
        )

    def calibrate(
        self, pairs: Sequence[ImagePair], progress: Callable[[], None] | None = None
    ) -> StereoCalibrationResult:
        return self.calibrate_views(self.detect(pairs, progress))


def calibrate_stereo(
    pairs: Sequence[ImagePair], board: Chessboard, config: CalibrationConfig | None = None
) -> StereoCalibrationResult:
    """Detect, calibrate and check (see StereoCalibrator)."""
    return StereoCalibrator(board, config).calibrate(pairs)


def write_sensor_yamls(
    result: StereoCalibrationResult,
    out_dir: Path | str,
    T_body_cam0: np.ndarray | None = None,
    rate_hz: float = 20.0,
) -> tuple[Path, Path]:
    """Write OUT/cam0/sensor.yaml and OUT/cam1/sensor.yaml (EuRoC layout, as vio/ reads them)."""
    out_dir = Path(out_dir)
    cam0, cam1 = result.camera_calibrations(T_body_cam0, rate_hz)
    paths = (out_dir / "cam0" / "sensor.yaml", out_dir / "cam1" / "sensor.yaml")
    cam0.to_yaml(paths[0])
    cam1.to_yaml(paths[1])
    return paths
