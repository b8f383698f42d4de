"""Dataset statistics (counts per class, split and source; image sizes; name deviations) and a
contact sheet PNG per class."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from deepinspect.images import ImageError, read_rgb
from deepinspect.manifest import Manifest


def dataset_stats(manifest: Manifest) -> dict:
    per_class = manifest.counts()
    per_source: dict[str, Counter] = defaultdict(Counter)
    for s in manifest.samples:
        per_source[s.source][s.label] += 1
    sources_of_class = {c: sorted(src for src, cnt in per_source.items() if cnt[c]) for c in manifest.classes}
    per_source_n = {c: [per_source[src][c] for src in sources_of_class[c]] for c in manifest.classes}
    families = Counter(src.split(":")[0] for src in per_source)
    splits = defaultdict(Counter)
    for s in manifest.samples:
        splits[s.split or "unassigned"][s.label] += 1
    sizes = Counter(f"{s.width}x{s.height}" for s in manifest.samples)
    return {
        "n": len(manifest),
        "classes": {c: int(per_class.get(c, 0)) for c in manifest.classes},
        "sources": len(per_source),
        "sources_by_family": dict(families),
        "sources_per_class": {c: len(v) for c, v in sources_of_class.items()},
        "patches_per_source": {c: _summary(v) for c, v in per_source_n.items()},
        "splits": {k: dict(v) for k, v in sorted(splits.items())},
        "sizes": dict(sizes.most_common()),
        "notes": dict(Counter(s.note for s in manifest.samples if s.note)),
    }


def _summary(v: list[int]) -> dict:
    if not v:
        return {"min": 0, "median": 0, "max": 0}
    return {"min": int(np.min(v)), "median": float(np.median(v)), "max": int(np.max(v))}


def contact_sheets(
    manifest: Manifest,
    out_dir: Path | str,
    per_class: int = 64,
    cols: int = 8,
    tile_px: int = 96,
    seed: int = 0,
) -> list[Path]:
    """One PNG per class: a seeded sample of its patches, each captioned with its source."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    written = []
    for c in manifest.classes:
        samples = [s for s in manifest.samples if s.label == c]
        if not samples:
            continue
        pick = [
            samples[i]
            for i in sorted(rng.choice(len(samples), size=min(per_class, len(samples)), replace=False))
        ]
        rows = -(-len(pick) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(cols * 1.3, rows * 1.45), dpi=100, squeeze=False)
        for ax in axes.ravel():
            ax.axis("off")
        for ax, s in zip(axes.ravel(), pick, strict=False):
            try:
                ax.imshow(read_rgb(s.path))
            except ImageError:
                ax.text(0.5, 0.5, "unreadable", ha="center", va="center", fontsize=6)
            ax.set_title(s.source, fontsize=5)
        fig.suptitle(f"{c}: {len(samples)} patches, {len({s.source for s in samples})} sources", fontsize=9)
        fig.tight_layout()
        path = out_dir / f"sheet_{c}.png"
        fig.savefig(path)
        plt.close(fig)
        written.append(path)
    return written
