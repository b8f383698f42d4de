"""Overlays: the frame with the per-image vote (cells coloured by decided class, opacity by probability)
and a legend; written as a PNG sequence or a video."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deepinspect.detections import FrameDetections
from deepinspect.vote import image_vote, label_map

CLASS_BGR = {"no_defect": (0, 0, 0), "crack": (0, 0, 255), "spalling": (255, 160, 0)}
CELL_PX = 8


def render_overlay(
    image: np.ndarray, frame: FrameDetections, thresholds: dict[str, float] | None, alpha: float = 0.45
) -> np.ndarray:
    """BGR uint8 frame with defect cells tinted by class."""
    import cv2

    bgr = (
        cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    )
    H, W = bgr.shape[:2]
    classes = tuple(frame.classes)
    if frame.windows:
        mean = image_vote(frame, (H, W), CELL_PX)
        ids = label_map(mean, classes, thresholds)
        tint = np.zeros((*ids.shape, 3), np.float32)
        weight = np.zeros(ids.shape, np.float32)
        for c_id, c in enumerate(classes):
            if c_id == 0:
                continue
            sel = ids == c_id
            tint[sel] = CLASS_BGR.get(c, (255, 255, 255))
            weight[sel] = alpha * np.clip(mean[..., c_id][sel], 0.3, 1.0)
        tint = cv2.resize(
            tint, (ids.shape[1] * CELL_PX, ids.shape[0] * CELL_PX), interpolation=cv2.INTER_NEAREST
        )
        weight = cv2.resize(
            weight, (ids.shape[1] * CELL_PX, ids.shape[0] * CELL_PX), interpolation=cv2.INTER_NEAREST
        )
        tint, weight = tint[:H, :W], weight[:H, :W, None]
        bgr = (bgr * (1 - weight) + tint * weight).astype(np.uint8)
    y = 16
    for c_id, c in enumerate(classes):
        if c_id == 0:
            continue
        cv2.rectangle(bgr, (6, y - 10), (18, y + 2), CLASS_BGR.get(c, (255, 255, 255)), -1)
        cv2.putText(bgr, c, (24, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        y += 18
    cv2.putText(
        bgr,
        f"t={frame.t_ns}  window {frame.window_px}px",
        (6, H - 8),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    return bgr


class OverlaySink:
    """Collects overlays into a folder of PNGs or a video file (by the path's suffix)."""

    def __init__(
        self,
        path: Path | str,
        classes: tuple[str, ...],
        thresholds: dict[str, float] | None,
        fps: float = 10.0,
    ):
        self.path = Path(path)
        self.classes = classes
        self.thresholds = thresholds
        self.fps = fps
        self.video = self.path.suffix.lower() in (".mp4", ".avi")
        self._writer = None
        self._n = 0
        if not self.video:
            self.path.mkdir(parents=True, exist_ok=True)

    def add(self, image: np.ndarray, frame: FrameDetections) -> None:
        import cv2

        out = render_overlay(image, frame, self.thresholds)
        if self.video:
            if self._writer is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                fourcc = cv2.VideoWriter_fourcc(*("mp4v" if self.path.suffix.lower() == ".mp4" else "MJPG"))
                self._writer = cv2.VideoWriter(str(self.path), fourcc, self.fps, (out.shape[1], out.shape[0]))
                if not self._writer.isOpened():
                    raise OSError(f"{self.path}: cannot open a video writer")
            self._writer.write(out)
        elif not cv2.imwrite(str(self.path / f"{frame.t_ns}.png"), out):
            raise OSError(f"{self.path / f'{frame.t_ns}.png'}: could not write overlay")
        self._n += 1

    def close(self) -> Path:
        if self._writer is not None:
            self._writer.release()
        return self.path
