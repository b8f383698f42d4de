"""Detection over frames and flight logs: distance-dependent dense windows -> detections JSON lines,
with an overlay image sequence or video on request."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from deepinspect.checkpoint import ModelInfo, load_model
from deepinspect.config import DetectConfig
from deepinspect.dense import DenseClassifier, to_tensor
from deepinspect.depth import depth_source
from deepinspect.detections import DetectionsWriter, FrameDetections, Window
from deepinspect.metrics import decide
from deepinspect.progress import progress_bar
from deepinspect.scale import fill_depth, scale_bands
from flightlog import FlightLog, LogError

log = logging.getLogger("deepinspect")


@dataclass
class ScaledPart:
    """The part of a frame one scale band serves, rescaled so a window of `window_m` spans the net."""

    image: np.ndarray  # the rescaled part
    x0_px: int  # its top-left corner in the frame
    y0_px: int
    sx: float  # rescaled / original, per axis
    sy: float
    band_mask: np.ndarray  # (H, W) frame pixels of this band

    def window_box(self, x0: int, y0: int, net_px: int) -> tuple[int, int, int, int] | None:
        """The frame box (x, y, w, h) of the net window at (x0, y0) of the rescaled part, or None
        when its centre belongs to another band."""
        H, W = self.band_mask.shape
        cx = min(W - 1, self.x0_px + int((x0 + net_px / 2) / self.sx))
        cy = min(H - 1, self.y0_px + int((y0 + net_px / 2) / self.sy))
        if not self.band_mask[cy, cx]:
            return None
        x, y = self.x0_px + round(x0 / self.sx), self.y0_px + round(y0 / self.sy)
        return x, y, min(W - x, round(net_px / self.sx)), min(H - y, round(net_px / self.sy))


def scaled_parts(
    image: np.ndarray, depth_m: np.ndarray, focal_px: float, net_px: int, cfg: DetectConfig
) -> Iterator[ScaledPart]:
    """Per scale band of the (hole-free) depth map, the part of the frame it serves (plus a window
    of margin), rescaled; parts smaller than the net window are left out."""
    import cv2

    H, W = image.shape[:2]
    for band in scale_bands(depth_m, focal_px, net_px, cfg):
        ys, xs = np.nonzero(band.mask)
        margin = int(np.ceil(net_px / band.scale))
        bx0, by0 = max(0, xs.min() - margin), max(0, ys.min() - margin)
        bx1, by1 = min(W, xs.max() + 1 + margin), min(H, ys.max() + 1 + margin)
        part = image[by0:by1, bx0:bx1]
        size = (max(1, round(part.shape[1] * band.scale)), max(1, round(part.shape[0] * band.scale)))
        interp = cv2.INTER_AREA if band.scale < 1.0 else cv2.INTER_LINEAR
        scaled = cv2.resize(part, size, interpolation=interp)
        if scaled.shape[0] < net_px or scaled.shape[1] < net_px:
            continue
        yield ScaledPart(
            scaled, int(bx0), int(by0), size[0] / part.shape[1], size[1] / part.shape[0], band.mask
        )


class Detector:
    """A loaded model with its dense form; `detect` turns one frame into FrameDetections."""

    def __init__(self, model_path: Path | str | None = None, cfg: DetectConfig | None = None):
        self.cfg = cfg or DetectConfig()
        torch.set_num_threads(self.cfg.threads)
        self.model, self.info = load_model(model_path)
        self.dense = DenseClassifier(self.model, self.info.input_size, precision=self.cfg.precision)
        self.classes = tuple(self.info.classes)
        self.thresholds = dict(self.cfg.thresholds or self.info.thresholds or {})

    @property
    def model_info(self) -> ModelInfo:
        return self.info

    def detect(
        self,
        image: np.ndarray,
        t_ns: int,
        focal_px: float,
        depth_m: np.ndarray | None = None,
        camera: str = "cam0",
    ) -> FrameDetections:
        """Windows covering `window_m` at each part's depth (planned standoff where depth is unknown)."""
        if image.ndim not in (2, 3):
            raise ValueError(f"frame at t_ns={t_ns}: expected a gray or RGB image, got shape {image.shape}")
        H, W = image.shape[:2]
        depth = fill_depth(depth_m, (H, W), self.cfg.standoff_m)
        net = self.dense.window_px
        windows: list[Window] = []
        for part in scaled_parts(image, depth, focal_px, net, self.cfg):
            probs, grid = self.dense.prob_map(to_tensor(part.image))
            for i, y0 in enumerate(grid.y0):
                for j, x0 in enumerate(grid.x0):
                    box = part.window_box(int(x0), int(y0), net)
                    if box is not None:
                        windows.append(Window(*box, [float(v) for v in probs[i, j]]))
        med = float(np.median(depth))
        win_px = round(focal_px * self.cfg.window_m / med)
        stride_px = round(win_px * self.dense.stride_px / net)
        return FrameDetections(int(t_ns), camera, win_px, stride_px, list(self.classes), windows)


@dataclass
class DetectSummary:
    frames: int = 0
    windows: int = 0
    defect_windows: dict[str, int] = field(default_factory=dict)
    depth_mode: str = ""
    model: str = ""
    skipped: list[str] = field(default_factory=list)
    overlay: Path | None = None


def detect_log(
    log_dir: Path | str,
    out: Path | str,
    model_path: Path | str | None = None,
    cfg: DetectConfig | None = None,
    overlay: Path | str | None = None,
) -> DetectSummary:
    """Detections of every `frame_step`-th frame of a log, written to `out` (JSON lines) as they come.

    `overlay`: a folder (PNG sequence) or a .mp4/.avi file (video) of the frames with the decisions.
    """
    from deepinspect.overlay import OverlaySink

    cfg = cfg or DetectConfig()
    detector = Detector(model_path, cfg)
    flight = FlightLog.open(log_dir)
    if cfg.camera not in flight.camera_names:
        raise LogError(
            flight.mav0 / cfg.camera, f"camera '{cfg.camera}' not in this log ({flight.camera_names})"
        )
    cam = flight.camera(cfg.camera)
    stream = flight.images(cfg.camera)
    mode, depth_of = depth_source(flight, cfg.depth, cfg.camera)
    summary = DetectSummary(depth_mode=mode, model=detector.info.describe())
    log.info("detect: %s, depth from %s", summary.model, mode)
    sink = OverlaySink(overlay, detector.classes, detector.thresholds) if overlay else None
    indices = range(0, len(stream), cfg.frame_step)
    with DetectionsWriter(out) as writer, progress_bar() as bar:
        task = bar.add_task("detect", total=len(indices), info="")
        for i in indices:
            t = int(stream.t_ns[i])
            try:
                image = stream.read(i)
                depth = depth_of(t, image)
            except LogError as exc:
                summary.skipped.append(str(exc))
                log.warning("%s", exc)
                bar.advance(task)
                continue
            frame = detector.detect(image, t, cam.intrinsics[0], depth, cfg.camera)
            writer.write(frame)
            summary.frames += 1
            summary.windows += len(frame.windows)
            if frame.windows:
                ids = decide(frame.probs(), detector.classes, detector.thresholds)
                for c_id, c in enumerate(detector.classes[1:], start=1):
                    summary.defect_windows[c] = summary.defect_windows.get(c, 0) + int((ids == c_id).sum())
            if sink is not None:
                sink.add(image, frame)
            bar.advance(task)
    if sink is not None:
        summary.overlay = sink.close()
    summary.skipped += [str(issue) for issue in flight.issues]
    return summary
