"""Tiny training runs on real CSSC photos: the loss goes down and held-out photos beat chance;
checkpoint/resume continues a run; evaluation uses the recorded split."""

from __future__ import annotations

import numpy as np
import pytest

from deepinspect.checkpoint import load_model
from deepinspect.config import SplitConfig, TrainConfig
from deepinspect.evaluate import evaluate
from deepinspect.manifest import Manifest
from deepinspect.split import split_manifest
from deepinspect.train import train


@pytest.fixture(scope="module")
def small_cssc(shared_data, tmp_path_factory):
    """~5 patches per class from each of 60 CSSC photos, split by photo."""
    m = _subset(shared_data)
    out = tmp_path_factory.mktemp("cssc") / "small.csv"
    split_manifest(m, SplitConfig(seed=0, fractions=(0.6, 0.1, 0.3))).write(out)
    return out


def _subset(shared_data) -> Manifest:
    from deepinspect.config import ImportConfig
    from deepinspect.dataset_import import source_of
    from deepinspect.manifest import Sample

    cfg = ImportConfig()
    root = shared_data / "cssc" / "patches100"
    rng = np.random.default_rng(0)
    listing = [
        (folder, name)
        for folder in sorted(cfg.class_of_folder)
        if (root / folder).is_dir()
        for name in sorted((root / folder).iterdir())
    ]
    sources = [source_of(f, p.stem, cfg.class_of_folder[f], cfg)[0] for f, p in listing]
    numbered = sorted({s for s in sources if s and ":u" not in s})
    photos = set(rng.choice(numbered, size=60, replace=False))
    keep, per = [], {}
    for (folder, path), src in zip(listing, sources, strict=True):
        label = cfg.class_of_folder[folder]
        if src in photos and per.get((src, label), 0) < 5:
            per[(src, label)] = per.get((src, label), 0) + 1
            keep.append(Sample(path, label, src, 100, 100))
    return Manifest(keep)


def _cfg(tmp_path, **kw) -> TrainConfig:
    return TrainConfig(cache_dir=tmp_path / "cache", threads=2, checkpoint_every=10, **kw)


@pytest.mark.slow
def test_fvgg_tiny_run_learns_and_beats_chance_on_held_out_photos(small_cssc, tmp_path):
    cfg = _cfg(
        tmp_path,
        init="auto",
        input_size=64,
        iterations=40,
        batch_size=16,
        optimizer="adam",  # the randomly initialised fc6-fc8 fit in 40 steps
        lr=1e-4,
        lr_steps={},
        weight_decay=0.0,
        cache_variants=1,
    )
    _model, info = train([small_cssc], tmp_path / "fvgg.pt", cfg)
    first, last = info.meta["loss_first_last"]
    assert last < first
    test = info.metrics["test"]
    assert test["n"] > 100 and test["mean_class_accuracy"] > 0.5  # chance is 1/3
    _loaded, linfo = load_model(tmp_path / "fvgg.pt")
    assert linfo.input_size == 64 and linfo.meta["manifests"][0]["by"] == "source"
    ev = evaluate(tmp_path / "fvgg.pt", [small_cssc], tmp_path / "cm.png")
    assert ev.split == "recorded split by source photo" and ev.metrics["n"] == test["n"]
    assert abs(ev.metrics["accuracy"] - test["accuracy"]) < 0.03  # bf16 cache vs fp32 trunk
    assert (tmp_path / "cm.png").is_file()


def test_compact_tiny_run_learns_and_beats_chance(small_cssc, tmp_path):
    cfg = _cfg(
        tmp_path,
        arch="compact",
        iterations=150,
        batch_size=32,
        lr=3e-3,
        lr_steps={100: 1e-3},
        optimizer="adam",
        weight_decay=0.0,
    )
    _, info = train([small_cssc], tmp_path / "compact.pt", cfg)
    first, last = info.meta["loss_first_last"]
    assert last < first
    assert info.metrics["test"]["mean_class_accuracy"] > 0.45
    assert set(info.thresholds) == {"crack", "spalling"}


def test_resume_continues_an_interrupted_run(small_cssc, tmp_path):
    cfg = _cfg(tmp_path, arch="compact", iterations=30, batch_size=16, optimizer="adam", lr=1e-3)
    _, full = train([small_cssc], tmp_path / "a.pt", cfg)
    assert not (tmp_path / "a.pt.resume.pt").exists()  # a finished run removes its checkpoint
    # interrupted: run 30 iterations with checkpoints every 10, then pretend it died at 20
    cfg2 = cfg.model_copy(update={"checkpoint_every": 10})
    import sys

    train_mod = sys.modules["deepinspect.train"]  # the package exports the function `train` by that name

    calls = {"n": 0}
    orig = train_mod.BalancedSampler.batch

    def dying(self, n):
        calls["n"] += 1
        if calls["n"] == 21:
            raise KeyboardInterrupt
        return orig(self, n)

    train_mod.BalancedSampler.batch = dying
    try:
        with pytest.raises(KeyboardInterrupt):
            train([small_cssc], tmp_path / "c.pt", cfg2)
    finally:
        train_mod.BalancedSampler.batch = orig
    assert (tmp_path / "c.pt.resume.pt").is_file()
    _, resumed = train([small_cssc], tmp_path / "c.pt", cfg2)
    hist_full = [h["loss"] for h in full.meta["history"]]
    hist_res = [h["loss"] for h in resumed.meta["history"]]
    assert len(hist_res) == 30
    assert np.allclose(hist_full, hist_res, rtol=1e-4, atol=1e-5)  # the same run, seeded


def test_a_checkpoint_resumes_with_a_longer_schedule_only_if_its_past_is_unchanged():
    from deepinspect.train import _resumable, lr_at

    ran = TrainConfig(arch="compact", iterations=30, lr=1e-3, lr_steps={25: 1e-4})
    history = [{"iteration": i + 1, "lr": lr_at(i, ran)} for i in range(20)]
    state = {"config": ran.model_dump(mode="json"), "n_train": 100, "iteration": 20, "history": history}
    assert _resumable(state, ran, 100)
    longer = ran.model_copy(update={"iterations": 60, "lr_steps": {40: 1e-4}})
    assert _resumable(state, longer, 100)  # iterations 1-20 ran at the same rate
    assert not _resumable(state, ran.model_copy(update={"lr_steps": {10: 1e-4}}), 100)  # past changed
    assert not _resumable(state, ran.model_copy(update={"iterations": 15}), 100)  # already past its end
    assert not _resumable(state, ran.model_copy(update={"lr": 2e-3}), 100)
    assert not _resumable(state, ran, 99)  # other data


def test_bf16_is_native_only_where_the_cpu_says_so(monkeypatch):
    """head_precision 'auto' trains in bf16 only on CPUs with bf16 arithmetic: emulated, its
    backward pass was over 10x slower than fp32 (an AVX2 CPU: 24 s a step, under 2 s in fp32)."""
    import torch

    from deepinspect.features import native_bf16

    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    assert not native_bf16()
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True, raising=False)
    assert native_bf16()
    assert TrainConfig().head_precision == "auto"
