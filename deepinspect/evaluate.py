"""Evaluation of a model file on the test split it was trained with (the split recorded in the model
file: by source photo, or by file for the paper-style random split), or on any other manifest less
the photos the model saw in training."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from deepinspect.checkpoint import load_model
from deepinspect.manifest import Manifest, Sample, manifest_hash, sample_key
from deepinspect.metrics import classification_metrics, decide, plot_confusion
from deepinspect.train import predict_patches

log = logging.getLogger("deepinspect")


@dataclass
class Evaluation:
    metrics: dict
    thresholded: dict
    split: str  # how the test samples were chosen
    excluded: int = 0  # samples left out because the model trained on their photo
    confusion_png: Path | None = None
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "split": self.split,
            "excluded": self.excluded,
            "metrics": self.metrics,
            "thresholded": self.thresholded,
            "confusion_png": str(self.confusion_png or ""),
            "notes": self.notes,
        }


def select_test(manifest: Manifest, meta: dict) -> tuple[list[Sample], str, int]:
    """The test samples for a model: its recorded split when this is its manifest, else the manifest's
    test rows (all rows without a split) less any source the model trained on."""
    h = manifest_hash(manifest)
    train_sources: set[str] = set()
    for m in meta.get("manifests", []):
        train_sources |= set(m.get("sources", {}).get("train", []))
        if m.get("hash") != h:
            continue
        if m.get("by") == "file":
            keys = set(m.get("test_files", []))
            return (
                [s for s in manifest.samples if sample_key(s) in keys],
                "recorded split by file (random)",
                0,
            )
        test = set(m.get("sources", {}).get("test", []))
        return [s for s in manifest.samples if s.source in test], "recorded split by source photo", 0
    rows = manifest.of_split("test").samples if manifest.has_split else manifest.samples
    keep = [s for s in rows if s.source not in train_sources]
    how = "manifest test split" if manifest.has_split else "whole manifest"
    return keep, f"{how}, less sources seen in training", len(rows) - len(keep)


def evaluate(
    model_path: Path | str | None,
    manifest_paths: list[Path],
    out_png: Path | str | None = None,
    precision: str = "fp32",
    threads: int = 2,
) -> Evaluation:
    torch.set_num_threads(threads)
    model, info = load_model(model_path)
    samples: list[Sample] = []
    how, excluded = "", 0
    for path in manifest_paths:
        s, how, ex = select_test(Manifest.read(path), info.meta)
        samples += s
        excluded += ex
    if not samples:
        raise ValueError("no test samples left to evaluate (every photo was seen in training?)")
    probs = predict_patches(model, samples, info.input_size, precision=precision, description="evaluate")
    y = np.array([s.class_id for s in samples])
    classes = tuple(info.classes)
    metrics = classification_metrics(y, probs.argmax(1), classes)
    thresholded = classification_metrics(y, decide(probs, classes, info.thresholds or None), classes)
    ev = Evaluation(metrics, thresholded, how, excluded)
    if info.arch == "fvgg" and precision == "bf16":
        ev.notes.append("trunk in bf16")
    if out_png is not None:
        ev.confusion_png = plot_confusion(metrics, out_png, title=f"{Path(info.path).name}: {how}")
    return ev
