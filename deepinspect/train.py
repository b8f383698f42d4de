"""Training: FVGG (trained layers on cached trunk features) and the compact model (end to end, with
FVGG's soft targets). Seeded, class-balanced, checkpointed every `checkpoint_every` iterations
(`<out>.resume.pt`) so an interrupted run continues where it stopped, with a rich progress bar.

The paper's schedule is the default: 400 iterations of batch 40, SGD lr 1e-3, 5e-4 after 200,
cross-entropy. The model file records the data manifest hash, the split (its sources), the classes,
the input size, the calibrated per-class thresholds and the validation/test metrics.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 (torch convention)

from deepinspect.augment import augment, load_patch
from deepinspect.checkpoint import ModelInfo, load_model, save_model
from deepinspect.compact import CompactNet, CompactSpec
from deepinspect.config import AugmentConfig, TrainConfig
from deepinspect.features import FeatureCache, native_bf16
from deepinspect.manifest import Manifest, Sample, manifest_hash, sample_key
from deepinspect.metrics import calibrate_thresholds, classification_metrics, decide
from deepinspect.model import FVGG
from deepinspect.progress import progress_bar
from deepinspect.split import sources_on_several_sides, split_manifest, split_summary

log = logging.getLogger("deepinspect")


def default_cache_dir() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "bridgescan" / "features"


@dataclass
class TrainData:
    """The samples of each split (from one or more manifests) and where they came from."""

    train: list[Sample]
    val: list[Sample]
    test: list[Sample]
    manifests: list[dict] = field(default_factory=list)  # path, hash, split origin, summary

    def labels(self, split: str) -> np.ndarray:
        return np.array([s.class_id for s in getattr(self, split)], dtype=np.int64)


def prepare_data(manifest_paths: list[Path], cfg: TrainConfig, resplit: bool = False) -> TrainData:
    """Read the manifests; use their split column, or split them by cfg.split (by source unless asked)."""
    train, val, test, meta = [], [], [], []
    for path in manifest_paths:
        m = Manifest.read(path)
        origin = "manifest"
        if resplit or not m.has_split:
            m = split_manifest(m, cfg.split)
            origin = f"split by {cfg.split.by}, seed {cfg.split.seed}, fractions {list(cfg.split.fractions)}"
        leaks = sources_on_several_sides(m)
        if leaks and cfg.split.by == "source":
            raise ValueError(
                f"{path}: {len(leaks)} source(s) lie in several splits, e.g. {next(iter(leaks))}; "
                "re-split by source (bridgescan dataset split)"
            )
        part = m.of_split("train")
        part.check_classes(f"{path} (train split)")
        train += part.samples
        val += m.of_split("val").samples
        test += m.of_split("test").samples
        entry = {
            "path": str(Path(path).resolve()),
            "hash": manifest_hash(m),
            "split": origin,
            "by": "file" if leaks else "source",
            "summary": split_summary(m),
            "sources": {sp: sorted(m.of_split(sp).sources()) for sp in ("train", "val", "test")},
        }
        if leaks:  # a file split: the sources do not say which files were held out
            entry["test_files"] = sorted(sample_key(s) for s in m.of_split("test").samples)
        meta.append(entry)
    return TrainData(train, val, test, meta)


def cap_per_source(samples: list[Sample], cap: int | None, seed: int) -> list[Sample]:
    """At most `cap` samples of each (source, class): patches of one photo are near duplicates."""
    if cap is None:
        return samples
    rng = np.random.default_rng(seed)
    groups: dict[tuple[str, str], list[int]] = {}
    for i, s in enumerate(samples):
        groups.setdefault((s.source, s.label), []).append(i)
    keep = []
    for key in sorted(groups):
        idx = groups[key]
        keep += list(rng.choice(idx, size=cap, replace=False)) if len(idx) > cap else idx
    return [samples[i] for i in sorted(keep)]


class BalancedSampler:
    """Batches with every class equally likely (when `balance`), seeded and resumable."""

    def __init__(
        self, labels: np.ndarray, n_classes: int, balance: bool, seed: int, shares: np.ndarray | None = None
    ):
        self.labels = labels
        self.rng = np.random.default_rng(seed)
        self.by_class = [np.flatnonzero(labels == c) for c in range(n_classes)]
        self.present = [c for c in range(n_classes) if len(self.by_class[c])]
        self.balance = balance
        self.shares = None  # equal shares
        if shares is not None:
            w = np.asarray(shares, dtype=np.float64)[self.present]
            self.shares = w / w.sum()

    def batch(self, n: int) -> np.ndarray:
        if not self.balance:
            return self.rng.integers(0, len(self.labels), size=n)
        cls = self.rng.choice(self.present, size=n, p=self.shares)
        return np.array([self.by_class[c][self.rng.integers(len(self.by_class[c]))] for c in cls])

    def state(self) -> dict:
        return self.rng.bit_generator.state

    def set_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state


def lr_at(it: int, cfg: TrainConfig) -> float:
    lr = cfg.lr
    for step, value in sorted(cfg.lr_steps.items()):
        if it >= step:
            lr = value
    return lr


# A run may be resumed with a different length or later learning-rate steps: these keys may differ as
# long as the schedule of the iterations already run is unchanged (checked on the recorded history).
_SCHEDULE_KEYS = ("iterations", "lr_steps", "checkpoint_every")


def _resumable(state: dict, cfg: TrainConfig, n_train: int) -> bool:
    """Whether a checkpoint continues this run: same data and configuration up to the schedule's
    length, and the learning rate of every iteration it ran equal to this schedule's."""
    saved = dict(state.get("config") or {})
    now = cfg.model_dump(mode="json")
    for key in _SCHEDULE_KEYS:
        saved.pop(key, None)
        now.pop(key, None)
    if saved != now or state.get("n_train") != n_train or state.get("iteration", 0) > cfg.iterations:
        return False
    return all(abs(h["lr"] - lr_at(h["iteration"] - 1, cfg)) <= 1e-12 for h in state.get("history", []))


def _optimizer(params, cfg: TrainConfig) -> torch.optim.Optimizer:
    """SGD (momentum, weight decay) or Adam; the fused CPU kernels update FVGG's 124M trained weights
    ~3x faster than the per-tensor loop (same arithmetic)."""
    params = list(params)
    kind = torch.optim.Adam if cfg.optimizer == "adam" else torch.optim.SGD
    kw = {"lr": cfg.lr, "weight_decay": cfg.weight_decay}
    if cfg.optimizer == "sgd":
        kw["momentum"] = cfg.momentum
    try:
        return kind(params, fused=True, **kw)
    except (RuntimeError, TypeError, ValueError):
        return kind(params, **kw)


def _set_lr(opt: torch.optim.Optimizer, lr: float) -> None:
    for g in opt.param_groups:
        g["lr"] = lr


# ---------------------------------------------------------------------------------------- FVGG
def train_fvgg(data: TrainData, out: Path, cfg: TrainConfig, resume: bool = True) -> tuple[FVGG, ModelInfo]:
    torch.manual_seed(cfg.seed)
    if cfg.init_from is not None:
        model, _ = load_model(cfg.init_from)
        if not isinstance(model, FVGG):
            raise ValueError(f"{cfg.init_from}: not an FVGG model")
        init_desc = {"source": "model", "origin": str(cfg.init_from)}
    else:
        model = FVGG.from_init(cfg.init, frozen_layers=cfg.frozen_layers, seed=cfg.seed)
        init_desc = {"source": model.init_source, "origin": model.init_origin}
    model.eval()
    cache_dir = cfg.cache_dir or default_cache_dir()
    train_samples = cap_per_source(data.train, cfg.max_train_per_source_class, cfg.seed)
    y_train = np.array([s.class_id for s in train_samples])

    cache = FeatureCache(
        cache_dir,
        model,
        data.train + data.val + data.test,
        input_size=cfg.input_size,
        augment=cfg.augment,
        seed=cfg.seed,
        precision=cfg.trunk_precision,
        dtype=cfg.cache_dtype,
        tag="fvgg",
    )
    # variant 0 (clean) of every training patch; augmented variants of a seeded share of them
    arr, train_rows = cache.features(0, train_samples, "trunk features (train)")
    feats = [arr]
    pick = np.random.default_rng([cfg.seed, 3]).random(len(train_samples)) < cfg.augmented_fraction
    has_aug = np.flatnonzero(pick)
    for v in range(1, cfg.cache_variants):
        subset = [train_samples[i] for i in has_aug]
        arr, _ = cache.features(v, subset, f"trunk features (train, variant {v})")
        feats.append(arr)
    val_f = cache.features(0, data.val, "trunk features (val)") if data.val else None
    test_f = cache.features(0, data.test, "trunk features (test)") if data.test else None

    params = model.trainable_parameters()
    opt = _optimizer(params, cfg)
    sampler = BalancedSampler(
        y_train, model.n_classes, cfg.balance_classes, cfg.seed, _class_shares(cfg, _classes())
    )
    variant_rng = np.random.default_rng([cfg.seed, 7])
    history: list[dict] = []
    start = 0
    resume_path = out.with_name(out.name + ".resume.pt")
    if resume and resume_path.is_file():
        state = torch.load(resume_path, map_location="cpu", weights_only=False)
        if _resumable(state, cfg, len(train_samples)):
            model.load_state_dict(state["model"], strict=False)
            opt.load_state_dict(state["optimizer"])
            sampler.set_state(state["sampler"])
            variant_rng.bit_generator.state = state["variant_rng"]
            torch.set_rng_state(state["torch_rng"])
            history, start = state["history"], state["iteration"]
            log.info("resuming %s at iteration %d", out, start)
        else:
            log.warning("%s belongs to another configuration; starting afresh", resume_path)

    head_modules = [model.vgg.features[model.split_index :], model.vgg.classifier]
    for m in head_modules:
        m.train()
    head_bf16 = cfg.head_precision == "bf16" or (cfg.head_precision == "auto" and native_bf16())
    with progress_bar() as bar:
        task = bar.add_task("train FVGG", total=cfg.iterations, completed=start, info="")
        for it in range(start, cfg.iterations):
            _set_lr(opt, lr_at(it, cfg))
            idx = sampler.batch(cfg.batch_size)
            var = variant_rng.integers(0, cfg.cache_variants, size=len(idx)) * pick[idx]
            x = torch.from_numpy(
                np.stack([feats[v][train_rows[i]] for i, v in zip(idx, var, strict=True)]).astype(np.float32)
            )
            y = torch.from_numpy(y_train[idx])
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=head_bf16):
                logits = model.head(x)
                loss = F.cross_entropy(logits.float(), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            acc = float((logits.argmax(1) == y).float().mean())
            history.append(
                {"iteration": it + 1, "loss": loss.item(), "batch_accuracy": acc, "lr": lr_at(it, cfg)}
            )
            bar.update(task, completed=it + 1, info=f"loss {_recent(history, 'loss'):.3f}")
            if (it + 1) % cfg.checkpoint_every == 0 and it + 1 < cfg.iterations:
                torch.save(
                    {
                        "model": model.head_state_dict(),
                        "optimizer": opt.state_dict(),
                        "sampler": sampler.state(),
                        "variant_rng": variant_rng.bit_generator.state,
                        "torch_rng": torch.get_rng_state(),
                        "history": history,
                        "iteration": it + 1,
                        "config": cfg.model_dump(mode="json"),
                        "n_train": len(train_samples),
                    },
                    resume_path.with_name(resume_path.name + ".tmp"),
                )
                resume_path.with_name(resume_path.name + ".tmp").replace(resume_path)
    model.eval()

    def head_probs(f: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray | None:
        if f is None:
            return None
        arr, rows = f
        return _head_probs(model, arr, rows, cfg.eval_batch)

    info = ModelInfo("fvgg", _classes(), cfg.input_size)
    metrics, thresholds = _final_metrics(data, head_probs(val_f), head_probs(test_f), info.classes)
    info.metrics, info.thresholds = metrics, thresholds
    info.meta = _meta(data, cfg, init_desc, history, len(train_samples))
    model.input_size = cfg.input_size
    save_model(out, model, info)
    resume_path.unlink(missing_ok=True)
    return model, info


def _class_shares(cfg: TrainConfig, classes: tuple[str, ...]) -> np.ndarray | None:
    if cfg.class_shares is None:
        return None
    unknown = sorted(set(cfg.class_shares) - set(classes))
    if unknown:
        raise ValueError(f"class_shares: unknown class(es) {unknown}; classes are {list(classes)}")
    return np.array([float(cfg.class_shares.get(c, 0.0)) for c in classes])


def _classes() -> tuple[str, ...]:
    from flightlog import DEFECT_CLASSES

    return DEFECT_CLASSES


def _recent(history: list[dict], key: str, n: int = 20) -> float:
    vals = [h[key] for h in history[-n:]]
    return float(np.mean(vals)) if vals else float("nan")


def _final_metrics(
    data: TrainData, p_val: np.ndarray | None, p_test: np.ndarray | None, classes: tuple[str, ...]
) -> tuple[dict, dict[str, float]]:
    metrics: dict = {}
    thresholds: dict[str, float] = {}
    if p_val is not None and len(p_val):
        y_val = data.labels("val")
        thresholds = calibrate_thresholds(p_val, y_val, classes)
        metrics["val"] = classification_metrics(y_val, p_val.argmax(1), classes)
    if p_test is not None and len(p_test):
        y_test = data.labels("test")
        metrics["test"] = classification_metrics(y_test, p_test.argmax(1), classes)
        if thresholds:
            metrics["test_thresholded"] = classification_metrics(
                y_test, decide(p_test, classes, thresholds), classes
            )
    return metrics, thresholds


def _meta(data: TrainData, cfg: TrainConfig, init_desc: dict, history: list[dict], n_train: int) -> dict:
    loss = [h["loss"] for h in history]
    return {
        "init": init_desc,
        "manifests": data.manifests,
        "config": json.loads(cfg.model_dump_json()),
        "n_train_used": n_train,
        "loss_first_last": [float(np.mean(loss[:20])), float(np.mean(loss[-20:]))] if loss else [],
        "history": history[:: max(1, len(history) // 200)],
    }


# ------------------------------------------------------------------------------------- compact
def _load_pixels(samples: list[Sample], size: int, description: str) -> np.ndarray:
    """Clean patches as uint8 RGB (N, size, size, 3) in memory (64 px: 12 KB each)."""
    out = np.zeros((len(samples), size, size, 3), np.uint8)
    with progress_bar() as bar:
        task = bar.add_task(description, total=len(samples), info="")
        for i, s in enumerate(samples):
            out[i] = np.round(load_patch(s.path, size) * 255.0).astype(np.uint8)
            bar.advance(task)
    return out


def teacher_probs(
    teacher_path: Path, samples: list[Sample], cfg: TrainConfig, union: list[Sample] | None = None
) -> np.ndarray:
    """FVGG's probabilities for clean patches, through the shared feature cache of the data set `union`
    (the teacher's own training data: its trunk outputs are then cached already)."""
    teacher, tinfo = load_model(teacher_path)
    if not isinstance(teacher, FVGG):
        raise ValueError(f"{teacher_path}: the teacher must be an FVGG model")
    tcfg = (
        TrainConfig.model_validate(tinfo.meta.get("config", {}))
        if tinfo.meta.get("config")
        else TrainConfig()
    )
    teacher.init_origin = tinfo.meta.get("init", {}).get("origin", "?")
    cache = FeatureCache(
        cfg.cache_dir or default_cache_dir(),
        teacher,
        union or samples,
        input_size=tinfo.input_size,
        augment=tcfg.augment,
        seed=tcfg.seed,
        precision=cfg.trunk_precision,
        dtype=cfg.cache_dtype,
        tag="fvgg",
    )
    arr, rows = cache.features(0, samples, "teacher trunk features")
    return _head_probs(teacher, arr, rows, cfg.eval_batch)


def _head_probs(model: FVGG, arr: np.ndarray, rows: np.ndarray, batch: int) -> np.ndarray:
    """Softmax of the trained layers on cached trunk features (rows of `arr`)."""
    out = []
    with torch.no_grad():
        for lo in range(0, len(rows), batch):
            x = torch.from_numpy(np.asarray(arr[np.sort(rows[lo : lo + batch])], dtype=np.float32))
            order = np.argsort(np.argsort(rows[lo : lo + batch]))
            out.append(torch.softmax(model.head(x), 1).numpy()[order])
    return np.concatenate(out) if out else np.zeros((0, model.n_classes))


def _augment_batch(
    pixels: np.ndarray, idx: np.ndarray, aug: AugmentConfig, rng: np.random.Generator
) -> torch.Tensor:
    imgs = [augment(pixels[i].astype(np.float32) / 255.0, aug, rng) for i in idx]
    # NHWC memory is what oneDNN's convolutions run fastest on (channels-last), ~2.5x for this net
    return torch.from_numpy(np.stack(imgs)).permute(0, 3, 1, 2)


def train_compact(
    data: TrainData, out: Path, cfg: TrainConfig, spec: CompactSpec | None = None, resume: bool = True
) -> tuple[CompactNet, ModelInfo]:
    torch.manual_seed(cfg.seed)
    if cfg.init_from is not None:
        model, _ = load_model(cfg.init_from)
        if not isinstance(model, CompactNet):
            raise ValueError(f"{cfg.init_from}: not a compact model")
        init_desc = {"source": "model", "origin": str(cfg.init_from)}
    else:
        model = CompactNet(spec)
        init_desc = {"source": "scratch", "origin": "random"}
    size = model.window_px
    x_train = _load_pixels(data.train, size, "patches (train)")
    y_train = data.labels("train")
    soft = None
    if cfg.teacher is not None:
        soft = teacher_probs(cfg.teacher, data.train, cfg, data.train + data.val + data.test)
    opt = _optimizer(model.parameters(), cfg)
    sampler = BalancedSampler(
        y_train, model.n_classes, cfg.balance_classes, cfg.seed, _class_shares(cfg, _classes())
    )
    aug_rng = np.random.default_rng([cfg.seed, 11])
    history: list[dict] = []
    start = 0
    resume_path = out.with_name(out.name + ".resume.pt")
    if resume and resume_path.is_file():
        state = torch.load(resume_path, map_location="cpu", weights_only=False)
        if _resumable(state, cfg, len(y_train)):
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            sampler.set_state(state["sampler"])
            aug_rng.bit_generator.state = state["aug_rng"]
            torch.set_rng_state(state["torch_rng"])
            history, start = state["history"], state["iteration"]
            log.info("resuming %s at iteration %d", out, start)
        else:
            log.warning("%s belongs to another configuration; starting afresh", resume_path)
    T = cfg.distill_temperature
    model = model.to(memory_format=torch.channels_last)
    model.train()
    with progress_bar() as bar:
        task = bar.add_task("train compact", total=cfg.iterations, completed=start, info="")
        for it in range(start, cfg.iterations):
            _set_lr(opt, lr_at(it, cfg))
            idx = sampler.batch(cfg.batch_size)
            x = _augment_batch(x_train, idx, cfg.augment, aug_rng)
            y = torch.from_numpy(y_train[idx])
            logits = model(x)
            loss = F.cross_entropy(logits, y)
            if soft is not None:
                # soft targets at temperature T (Hinton et al.): teacher log-probs / T, renormalised
                t_logp = torch.log_softmax(torch.log(torch.from_numpy(soft[idx]).clamp_min(1e-6)) / T, 1)
                kd = F.kl_div(
                    torch.log_softmax(logits / T, 1), t_logp, log_target=True, reduction="batchmean"
                )
                loss = (1 - cfg.distill_weight) * loss + cfg.distill_weight * (T * T) * kd
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            acc = float((logits.argmax(1) == y).float().mean())
            history.append(
                {"iteration": it + 1, "loss": loss.item(), "batch_accuracy": acc, "lr": lr_at(it, cfg)}
            )
            bar.update(task, completed=it + 1, info=f"loss {_recent(history, 'loss'):.3f}")
            if (it + 1) % cfg.checkpoint_every == 0 and it + 1 < cfg.iterations:
                torch.save(
                    {
                        "model": model.state_dict(),
                        "optimizer": opt.state_dict(),
                        "sampler": sampler.state(),
                        "aug_rng": aug_rng.bit_generator.state,
                        "torch_rng": torch.get_rng_state(),
                        "history": history,
                        "iteration": it + 1,
                        "config": cfg.model_dump(mode="json"),
                        "n_train": len(y_train),
                    },
                    resume_path.with_name(resume_path.name + ".tmp"),
                )
                resume_path.with_name(resume_path.name + ".tmp").replace(resume_path)
    model.eval()
    p_val = predict_patches(model, data.val, size, cfg.eval_batch) if data.val else None
    p_test = predict_patches(model, data.test, size, cfg.eval_batch) if data.test else None
    info = ModelInfo("compact", _classes(), size)
    info.metrics, info.thresholds = _final_metrics(data, p_val, p_test, info.classes)
    info.meta = _meta(data, cfg, init_desc, history, len(y_train))
    if cfg.teacher is not None:
        info.meta["teacher"] = str(cfg.teacher)
    model.input_size = size
    save_model(out, model, info, half=False)
    resume_path.unlink(missing_ok=True)
    return model, info


def predict_patches(
    model: FVGG | CompactNet,
    samples: list[Sample],
    size: int,
    batch: int = 128,
    precision: str = "fp32",
    description: str = "predict",
) -> np.ndarray:
    """(N, C) probabilities of clean patches resized to `size`."""
    from deepinspect.features import trunk_forward

    out = []
    with progress_bar() as bar:
        task = bar.add_task(description, total=len(samples), info="")
        for lo in range(0, len(samples), batch):
            x = torch.from_numpy(np.stack([load_patch(s.path, size) for s in samples[lo : lo + batch]]))
            x = x.permute(0, 3, 1, 2).contiguous()
            with torch.no_grad():
                if isinstance(model, FVGG):
                    logits = model.head(trunk_forward(model, x, precision))
                else:
                    logits = model(x)
            out.append(torch.softmax(logits, 1).numpy())
            bar.advance(task, len(x))
    return np.concatenate(out) if out else np.zeros((0, model.n_classes))


def train(
    manifest_paths: list[Path],
    out: Path,
    cfg: TrainConfig,
    *,
    resplit: bool = False,
    resume: bool = True,
    spec: CompactSpec | None = None,
):
    """Train the configured architecture; returns (model, ModelInfo)."""
    torch.set_num_threads(cfg.threads)
    data = prepare_data([Path(p) for p in manifest_paths], cfg, resplit=resplit)
    out = Path(out)
    if cfg.arch == "fvgg":
        return train_fvgg(data, out, cfg, resume=resume)
    return train_compact(data, out, cfg, spec=spec, resume=resume)
