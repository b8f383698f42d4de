"""Detections as JSON lines (docs/interfaces.md), one object per frame:

    {"t_ns": int, "camera": "cam0", "window_px": int, "stride_px": int,
     "classes": ["no_defect", "crack", "spalling"],
     "windows": [{"x": int, "y": int, "w": int, "h": int, "p": [p0, p1, p2]}, ...]}

Boxes are in pixels of the original (distorted) image. With a distance-dependent window the boxes of
one frame differ in size; `window_px` and `stride_px` are then those at the frame's median depth.
The writer appends and flushes line by line, so a killed run keeps every finished frame; the reader
names the file and line of anything malformed.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np


class DetectionsError(ValueError):
    def __init__(self, path: Path | str, message: str):
        self.path = Path(path)
        super().__init__(f"{self.path}: {message}")


@dataclass
class Window:
    x: int
    y: int
    w: int
    h: int
    p: list[float]  # class probabilities, in the frame's class order


@dataclass
class FrameDetections:
    t_ns: int
    camera: str
    window_px: int
    stride_px: int
    classes: list[str]
    windows: list[Window] = field(default_factory=list)

    def probs(self) -> np.ndarray:
        return np.array([w.p for w in self.windows], dtype=np.float64).reshape(-1, len(self.classes))

    def boxes(self) -> np.ndarray:
        """(N, 4) x, y, w, h."""
        return np.array([(w.x, w.y, w.w, w.h) for w in self.windows], dtype=np.int64).reshape(-1, 4)

    def to_json(self) -> str:
        return json.dumps(
            {
                "t_ns": int(self.t_ns),
                "camera": self.camera,
                "window_px": int(self.window_px),
                "stride_px": int(self.stride_px),
                "classes": list(self.classes),
                "windows": [
                    {
                        "x": int(w.x),
                        "y": int(w.y),
                        "w": int(w.w),
                        "h": int(w.h),
                        "p": [round(float(v), 5) for v in w.p],
                    }
                    for w in self.windows
                ],
            },
            separators=(",", ":"),
        )


class DetectionsWriter:
    """Appends frames to a .jsonl file (flushed per frame)."""

    def __init__(self, path: Path | str, append: bool = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] = self.path.open("a" if append else "w", buffering=1)

    def write(self, frame: FrameDetections) -> None:
        self._f.write(frame.to_json() + "\n")
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> DetectionsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _int(path: Path, lineno: int, obj: dict, key: str) -> int:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise DetectionsError(path, f"line {lineno}: field '{key}' must be an integer, got {v!r}")
    return v


def parse_frame(path: Path, lineno: int, line: str) -> FrameDetections:
    try:
        obj = json.loads(line)
    except json.JSONDecodeError as exc:
        raise DetectionsError(path, f"line {lineno}: not valid JSON ({exc.msg})") from exc
    if not isinstance(obj, dict):
        raise DetectionsError(path, f"line {lineno}: expected an object")
    classes = obj.get("classes")
    if not isinstance(classes, list) or not classes or not all(isinstance(c, str) for c in classes):
        raise DetectionsError(path, f"line {lineno}: field 'classes' must be a list of class names")
    camera = obj.get("camera")
    if not isinstance(camera, str):
        raise DetectionsError(path, f"line {lineno}: field 'camera' must be a string")
    windows = obj.get("windows")
    if not isinstance(windows, list):
        raise DetectionsError(path, f"line {lineno}: field 'windows' must be a list")
    out = []
    for k, w in enumerate(windows):
        if not isinstance(w, dict):
            raise DetectionsError(path, f"line {lineno}: window {k} is not an object")
        p = w.get("p")
        if not isinstance(p, list) or len(p) != len(classes):
            raise DetectionsError(
                path, f"line {lineno}: window {k}: 'p' must have {len(classes)} probabilities"
            )
        try:
            pv = [float(v) for v in p]
        except (TypeError, ValueError) as exc:
            raise DetectionsError(path, f"line {lineno}: window {k}: 'p' must be numbers") from exc
        if not all(np.isfinite(pv)):
            raise DetectionsError(path, f"line {lineno}: window {k}: 'p' has NaN/inf")
        out.append(
            Window(
                _int(path, lineno, w, "x"),
                _int(path, lineno, w, "y"),
                _int(path, lineno, w, "w"),
                _int(path, lineno, w, "h"),
                pv,
            )
        )
    return FrameDetections(
        _int(path, lineno, obj, "t_ns"),
        camera,
        _int(path, lineno, obj, "window_px"),
        _int(path, lineno, obj, "stride_px"),
        list(classes),
        out,
    )


def iter_detections(path: Path | str) -> Iterator[FrameDetections]:
    """Frames of a .jsonl file in order; a cut last line (a killed writer) is skipped, other errors raise."""
    path = Path(path)
    if not path.is_file():
        raise DetectionsError(path, "detections file not found")
    text = path.read_text()
    lines = text.splitlines()
    for lineno, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        if lineno == len(lines) and not text.endswith("\n"):
            try:
                yield parse_frame(path, lineno, line)
            except DetectionsError:
                return  # the writer was killed mid-line
            continue
        yield parse_frame(path, lineno, line)


def read_detections(path: Path | str) -> list[FrameDetections]:
    return list(iter_detections(path))
