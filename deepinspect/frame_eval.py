"""Window-level evaluation on labelled frames (simulated logs with mav0/label0): every window the
detector emits gets its true class from the frame's label image by the paper's rule (positive with at
least k * N labelled pixels of a class, negative with none, left out otherwise), then the usual metrics."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepinspect.build import rule_label
from deepinspect.detect import Detector
from deepinspect.labels import DEFECTS, masks_from_class_ids
from deepinspect.metrics import classification_metrics, decide
from deepinspect.progress import progress_bar
from flightlog import FlightLog

RULE_K = 0.04  # the 100x100 value: a window is one sub-image


@dataclass
class FrameEvaluation:
    metrics: dict  # argmax decisions
    thresholded: dict  # with the model's per-class thresholds
    frames: int
    windows_left_out: int  # neither positive nor negative by the rule


def window_truth(labels: np.ndarray, boxes: np.ndarray, k: float = RULE_K) -> np.ndarray:
    """Class id per window box (x, y, w, h) by the rule, -1 where the rule drops it."""
    import cv2

    masks = masks_from_class_ids(labels)
    tables = {c: cv2.integral(m.astype(np.uint8), sdepth=cv2.CV_64F) for c, m in masks.items()}
    totals = {c: int(m.sum()) for c, m in masks.items()}
    out = np.empty(len(boxes), np.int64)
    for i, (x, y, w, h) in enumerate(boxes):
        counts = {c: int(t[y + h, x + w] - t[y, x + w] - t[y + h, x] + t[y, x]) for c, t in tables.items()}
        label = rule_label(counts, totals, k, int(w * h), 0.5)
        out[i] = -1 if label is None else (0 if label == "no_defect" else 1 + DEFECTS.index(label))
    return out


def evaluate_frames(detector: Detector, log_dirs: list[Path], frame_step: int = 1) -> FrameEvaluation:
    """Window metrics over every `frame_step`-th labelled frame of the logs (depth: ground truth)."""
    y_true, probs = [], []
    left_out = frames = 0
    for d in log_dirs:
        log = FlightLog.open(d)
        cam = log.camera(detector.cfg.camera)
        stream = log.images(detector.cfg.camera)
        with progress_bar() as bar:
            task = bar.add_task(
                f"frames {Path(d).name}", total=len(range(0, len(stream), frame_step)), info=""
            )
            for i in range(0, len(stream), frame_step):
                t = int(stream.t_ns[i])
                labels = log.read_labels(detector.cfg.camera, t)
                if labels is None:
                    bar.advance(task)
                    continue
                det = detector.detect(
                    stream.read(i), t, cam.intrinsics[0], log.read_depth_m(detector.cfg.camera, t)
                )
                truth = window_truth(labels, det.boxes())
                keep = truth >= 0
                left_out += int((~keep).sum())
                y_true.append(truth[keep])
                probs.append(det.probs()[keep])
                frames += 1
                bar.advance(task)
    y = np.concatenate(y_true) if y_true else np.zeros(0, int)
    p = np.concatenate(probs) if probs else np.zeros((0, len(detector.classes)))
    classes = detector.classes
    return FrameEvaluation(
        classification_metrics(y, p.argmax(1), classes),
        classification_metrics(y, decide(p, classes, detector.thresholds or None), classes),
        frames,
        left_out,
    )
