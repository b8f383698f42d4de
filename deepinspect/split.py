"""Train / val / test splits (70/10/20 by default), seeded: by source photo (no photo on two sides),
or by file (the easier random split the paper's 93.36% came from, for comparison only)."""

from __future__ import annotations

from collections import Counter, defaultdict

import numpy as np

from deepinspect.config import SplitConfig
from deepinspect.manifest import SPLITS, Manifest


def split_manifest(manifest: Manifest, cfg: SplitConfig | None = None) -> Manifest:
    """A copy of the manifest with its `split` column filled in."""
    cfg = cfg or SplitConfig()
    fr = np.asarray(cfg.fractions, dtype=float)
    if fr.shape != (3,) or np.any(fr < 0) or fr.sum() <= 0:
        raise ValueError(f"split fractions must be three non-negative numbers, got {cfg.fractions}")
    fr = fr / fr.sum()
    rng = np.random.default_rng(cfg.seed)
    if cfg.by == "file":
        return manifest.with_splits(_split_files(manifest, fr, rng))
    return manifest.with_splits(_split_sources(manifest, fr, rng))


def _cut(n_items: np.ndarray, fr: np.ndarray) -> list[str]:
    """Split names for items in order, cutting where the running file count passes 70% and 80%."""
    edges = np.cumsum(fr)[:2] * n_items.sum()
    mid = np.cumsum(n_items) - n_items / 2.0  # centre of each item on the running count
    return [SPLITS[int(np.searchsorted(edges, m, side="right"))] for m in mid]


def _split_sources(manifest: Manifest, fr: np.ndarray, rng: np.random.Generator) -> list[str]:
    by_source: dict[str, Counter] = defaultdict(Counter)
    for s in manifest.samples:
        by_source[s.source][s.label] += 1
    # Strata: the source's family (crack photos, spalling photos, pseudo-sources, sim logs ...) and its
    # main class, so that every split gets its share of each kind of photo.
    strata: dict[tuple[str, str], list[str]] = defaultdict(list)
    for src, counts in sorted(by_source.items()):
        family = src.split(":")[0] + (":u" if ":u" in src else "")
        strata[(family, counts.most_common(1)[0][0])].append(src)
    split_of_source: dict[str, str] = {}
    for key in sorted(strata):
        sources = strata[key]
        order = rng.permutation(len(sources))
        ordered = [sources[i] for i in order]
        sizes = np.array([sum(by_source[s].values()) for s in ordered], dtype=float)
        for src, sp in zip(ordered, _cut(sizes, fr), strict=True):
            split_of_source[src] = sp
    return [split_of_source[s.source] for s in manifest.samples]


def _split_files(manifest: Manifest, fr: np.ndarray, rng: np.random.Generator) -> list[str]:
    out = [""] * len(manifest)
    by_class: dict[str, list[int]] = defaultdict(list)
    for i, s in enumerate(manifest.samples):
        by_class[s.label].append(i)
    for label in sorted(by_class):
        idx = np.asarray(by_class[label])[rng.permutation(len(by_class[label]))]
        for i, sp in zip(idx, _cut(np.ones(len(idx)), fr), strict=True):
            out[int(i)] = sp
    return out


def sources_on_several_sides(manifest: Manifest) -> dict[str, set[str]]:
    """Sources that appear in more than one split (empty for a proper source split)."""
    sides: dict[str, set[str]] = defaultdict(set)
    for s in manifest.samples:
        if s.split:
            sides[s.source].add(s.split)
    return {src: sp for src, sp in sides.items() if len(sp) > 1}


def split_summary(manifest: Manifest) -> dict[str, dict[str, int]]:
    """{split: {class: count, 'sources': n}}."""
    out: dict[str, dict[str, int]] = {}
    for sp in SPLITS:
        part = manifest.of_split(sp)
        row = {c: part.counts().get(c, 0) for c in manifest.classes}
        row["sources"] = len(part.sources())
        out[sp] = row
    return out
