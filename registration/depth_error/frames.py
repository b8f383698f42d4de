"""Calibration frames for the depth-error model: a stereo pair, its calibration and the
ground-truth depth of the left image. Read from a flight log that has ground-truth depth
(sim/ writes mav0/depth0), or made by `registration.depth_error.targets`."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightlog import CameraCalibration, FlightLog, LogError

log = logging.getLogger(__name__)


@dataclass
class DepthFrame:
    """One stereo frame with ground truth. `scalars` are per-frame features (e.g. temperature_c)."""

    frame_id: str
    left: np.ndarray  # (H, W) uint8, original (distorted) left image
    right: np.ndarray  # (H, W) uint8
    depth_true_m: np.ndarray  # (H, W) float32 z in the left camera frame, 0 or NaN where unknown
    cam0: CameraCalibration
    cam1: CameraCalibration
    scalars: dict[str, float] = field(default_factory=dict)
    truth: dict[str, object] = field(default_factory=dict)  # generator parameters (not features)

    def __post_init__(self) -> None:
        shape = (self.cam0.height, self.cam0.width)
        for name in ("left", "right", "depth_true_m"):
            arr = getattr(self, name)
            if arr.shape != shape:
                raise ValueError(f"frame {self.frame_id}: {name} is {arr.shape}, calibration says {shape}")


def _telemetry_scalar(log_: FlightLog, column: str, t_ns: int) -> float | None:
    table = log_.table("telemetry")
    if table is None or column not in table:
        return None
    t = np.asarray(table["timestamp"], dtype=np.int64)
    vals = np.asarray(table[column], dtype=np.float64)
    ok = np.isfinite(vals)
    if not np.any(ok):
        return None
    return float(np.interp(float(t_ns), t[ok].astype(np.float64), vals[ok]))


def frames_from_log(
    path: Path | str, every_nth: int = 1, max_frames: int | None = None, scalar_columns: tuple[str, ...] = ()
) -> Iterator[DepthFrame]:
    """Stereo frames of a log with ground-truth depth for cam0; LogError if it has none.

    scalar_columns: telemetry columns (e.g. a temperature) interpolated to each frame as features.
    Frames whose images cannot be read are skipped and recorded in the log's issues.
    """
    flight = FlightLog.open(path)
    if flight.depth_stream("cam0") is None:
        raise LogError(flight.mav0 / "depth0", "this log has no ground-truth depth for cam0 (depth0)")
    cam0, cam1 = flight.camera("cam0"), flight.camera("cam1")
    count = 0
    for i, pair in enumerate(flight.stereo_pairs()):
        if i % every_nth:
            continue
        try:
            depth = flight.read_depth_m("cam0", pair.t_ns)
            if depth is None:
                continue
            from flightlog import read_gray

            left, right = read_gray(pair.left), read_gray(pair.right)
        except LogError as exc:
            flight.issues.add(
                "unreadable_image", exc.path, f"{exc}; frame skipped for the depth-error model", pair.t_ns
            )
            continue
        scalars = {}
        for column in scalar_columns:
            value = _telemetry_scalar(flight, column, pair.t_ns)
            if value is not None:
                scalars[column] = value
        yield DepthFrame(f"{flight.root.name}:{pair.t_ns}", left, right, depth, cam0, cam1, scalars)
        count += 1
        if max_frames is not None and count >= max_frames:
            return
