"""The trunk-feature cache: rows shared by any split of a data set, filled incrementally, resumable."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from deepinspect.config import AugmentConfig
from deepinspect.features import FeatureCache, trunk_forward
from deepinspect.manifest import Sample
from deepinspect.model import FVGG


def _samples(tmp_path, n=10):
    out = []
    rng = np.random.default_rng(0)
    for i in range(n):
        p = tmp_path / "crack" / f"accept{i:03d}001.png"
        p.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(p), rng.integers(0, 255, (40, 40, 3), dtype=np.uint8))
        out.append(Sample(p, "crack", f"crack:{i:03d}", 40, 40))
    return out


def test_cache_fills_missing_rows_only_and_matches_the_trunk(tmp_path):
    torch.set_num_threads(2)
    samples = _samples(tmp_path)
    model = FVGG.from_init("scratch", frozen_layers=4).eval()
    kw = {"input_size": 32, "augment": AugmentConfig(), "seed": 0, "precision": "fp32", "dtype": "float32"}
    cache = FeatureCache(tmp_path / "cache", model, samples, **kw)
    arr, rows = cache.features(0, samples[:4])
    assert cache.done_mask(0).sum() == 4
    # a second cache object over the same data (another split of it, a resumed run) reuses the rows
    again = FeatureCache(tmp_path / "cache", model, list(reversed(samples)), **kw)
    assert again.folder == cache.folder
    arr, rows = again.features(0, samples)
    assert again.done_mask(0).all()
    from deepinspect.augment import load_patch

    x = torch.from_numpy(np.stack([load_patch(s.path, 32) for s in samples])).permute(0, 3, 1, 2)
    ref = trunk_forward(model, x, "fp32").numpy()
    assert np.allclose(arr[rows], ref, atol=1e-5)
    # augmented variants differ from the clean one and are deterministic
    v1, r1 = again.features(1, samples[:3])
    assert not np.allclose(v1[r1], arr[rows[:3]])
    other = FeatureCache(tmp_path / "cache2", model, samples, **kw)
    v1b, r1b = other.features(1, samples[:3])
    assert np.allclose(v1[r1], v1b[r1b])
