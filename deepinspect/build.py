"""Sub-images by the CSSC paper's rule. With N_c labelled pixels of class c in an image, a random cut
I_s of size s is

- positive for c if it holds at least k_s * N_c pixels of c (k = 0.04 for 100x100, 0.06 for 130x130;
  the threshold is capped at `max_threshold_fraction` of the cut so a defect larger than k_s * N_c
  allows can still give positives; when several classes pass, the one furthest above its threshold wins),
- negative (no_defect) if it holds no labelled pixel at all,
- dropped otherwise.

Duplicate cuts (same place and size, or identical pixels) are removed. Half of the cuts are drawn
around labelled pixels (uniform cuts alone rarely meet a thin crack); the rule decides all of them.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from deepinspect.config import BuildConfig
from deepinspect.images import ImageError, read_rgb
from deepinspect.labels import DEFECTS, LabelledImage
from deepinspect.manifest import Manifest, Sample
from deepinspect.progress import track

SEEDED_FRACTION = 0.5  # share of cuts centred near a labelled pixel


@dataclass(frozen=True)
class Cut:
    x: int
    y: int
    size: int
    label: str  # no_defect | crack | spalling


@dataclass
class BuildResult:
    manifest: Manifest
    skipped: list[tuple[Path, str]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)  # positives/negatives/dropped/duplicates


def rule_label(
    counts: dict[str, int],
    totals: dict[str, int],
    k: float,
    area: int,
    max_threshold_fraction: float | None = None,
) -> str | None:
    """The paper's rule for one cut: its labelled pixels per class (`counts`) vs the image's (`totals`)."""
    if sum(counts.values()) == 0:
        return "no_defect"
    best, best_ratio = None, 0.0
    for c, n in counts.items():
        total = totals.get(c, 0)
        if n <= 0 or total <= 0:
            continue
        threshold = (
            k * total if max_threshold_fraction is None else min(k * total, max_threshold_fraction * area)
        )
        ratio = n / threshold
        if ratio >= 1.0 and ratio > best_ratio:
            best, best_ratio = c, ratio
    return best


class _Counter:
    """Labelled-pixel counts of any box from summed-area tables."""

    def __init__(self, masks: dict[str, np.ndarray]):
        import cv2

        self.tables = {c: cv2.integral(m.astype(np.uint8), sdepth=cv2.CV_64F) for c, m in masks.items()}
        self.totals = {c: int(m.sum()) for c, m in masks.items()}

    def counts(self, x: int, y: int, s: int) -> dict[str, int]:
        return {c: int(t[y + s, x + s] - t[y, x + s] - t[y + s, x] + t[y, x]) for c, t in self.tables.items()}


def cut_image(
    masks: dict[str, np.ndarray],
    shape: tuple[int, int],
    cfg: BuildConfig,
    rng: np.random.Generator,
    k_of_size: dict[int, float] | None = None,
) -> tuple[list[Cut], dict[str, int]]:
    """The kept cuts of one image (after the rule and position de-duplication) and tallies."""
    h, w = shape
    masks = {c: m for c, m in masks.items() if c in DEFECTS}
    counter = _Counter(masks) if masks else None
    labelled = np.argwhere(np.any(np.stack(list(masks.values())), axis=0)) if masks else np.zeros((0, 2), int)
    tally = {"positive": 0, "negative": 0, "dropped": 0, "duplicate": 0}
    cuts: list[Cut] = []
    for size, k in sorted((k_of_size or cfg.k_of_size).items()):
        if size > h or size > w:
            continue
        seen: set[tuple[int, int]] = set()
        negatives: list[Cut] = []
        for n in range(cfg.cuts_per_image):
            if len(labelled) and n < cfg.cuts_per_image * SEEDED_FRACTION:
                cy, cx = labelled[rng.integers(len(labelled))]
                x = int(np.clip(cx - rng.integers(0, size), 0, w - size))
                y = int(np.clip(cy - rng.integers(0, size), 0, h - size))
            else:
                x, y = int(rng.integers(0, w - size + 1)), int(rng.integers(0, h - size + 1))
            if (x, y) in seen:
                tally["duplicate"] += 1
                continue
            seen.add((x, y))
            counts = counter.counts(x, y, size) if counter else {}
            label = rule_label(
                counts, counter.totals if counter else {}, k, size * size, cfg.max_threshold_fraction
            )
            if label is None:
                tally["dropped"] += 1
            elif label == "no_defect":
                negatives.append(Cut(x, y, size, label))
            else:
                cuts.append(Cut(x, y, size, label))
                tally["positive"] += 1
        if cfg.max_negatives_per_image is not None and len(negatives) > cfg.max_negatives_per_image:
            keep = rng.choice(len(negatives), size=cfg.max_negatives_per_image, replace=False)
            negatives = [negatives[i] for i in sorted(keep)]
        tally["negative"] += len(negatives)
        cuts += negatives
    return cuts, tally


def build_subimages(
    items: Iterable[LabelledImage], out: Path | str, cfg: BuildConfig | None = None, total: int | None = None
) -> BuildResult:
    """Cut every labelled image into sub-images under out/<class>/ and return their manifest."""
    import cv2

    cfg = cfg or BuildConfig()
    out = Path(out)
    rng = np.random.default_rng(cfg.seed)
    result = BuildResult(Manifest())
    tallies = {"positive": 0, "negative": 0, "dropped": 0, "duplicate": 0, "duplicate_pixels": 0}
    hashes: set[bytes] = set()
    for item in track(items, "build sub-images", total=total):
        try:
            img = item.image if item.image is not None else read_rgb(item.image_path)
        except ImageError as exc:
            result.skipped.append((item.image_path, exc.reason))
            continue
        bad = [c for c, m in item.masks.items() if m.shape != img.shape[:2]]
        if bad:
            result.skipped.append((item.image_path, f"mask size differs from the image for {bad}"))
            continue
        cuts, tally = cut_image(item.masks, img.shape[:2], cfg, rng, item.k_of_size)
        for key, v in tally.items():
            tallies[key] += v
        for cut in cuts:
            patch = img[cut.y : cut.y + cut.size, cut.x : cut.x + cut.size]
            digest = hashlib.blake2b(np.ascontiguousarray(patch).tobytes(), digest_size=16).digest()
            if digest in hashes:
                tallies["duplicate_pixels"] += 1
                continue
            hashes.add(digest)
            stem = f"{_safe(item.source)}_{_safe(item.image_path.stem)}"
            name = f"{stem}_{cut.size}_{cut.x}_{cut.y}.{cfg.image_format}"
            path = out / cut.label / name
            path.parent.mkdir(parents=True, exist_ok=True)
            bgr = patch if patch.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(patch), cv2.COLOR_RGB2BGR)
            if not cv2.imwrite(str(path), bgr):
                raise OSError(f"{path}: could not write sub-image")
            result.manifest.samples.append(
                Sample(path.resolve(), cut.label, item.source, cut.size, cut.size, "", f"cut{cut.size}")
            )
    result.counts = tallies
    return result


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-." else "_" for ch in name)
