"""A disk cache of the frozen trunk's outputs, one file per (sample set, augmentation variant).

The first `frozen_layers` weight layers of FVGG never change in training, so their output for a
patch (and for each augmented variant of it) is computed once and the trained layers learn from the
cached maps: a training iteration then costs the head only. Files are .npy memory maps filled in
chunks with a progress marker, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import copy
import hashlib
import json
import weakref
from pathlib import Path

import numpy as np
import torch

from deepinspect.augment import make_variant
from deepinspect.config import AugmentConfig
from deepinspect.manifest import Sample
from deepinspect.model import FVGG
from deepinspect.progress import progress_bar

_BF16_TRUNKS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def native_bf16() -> bool:
    """Whether this CPU does bf16 arithmetic itself (AVX512-BF16 or AMX); elsewhere torch emulates
    it, and a bf16 backward pass is many times slower than fp32."""
    probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in probes)


def bf16_trunk(model: FVGG) -> torch.nn.Sequential:
    """A bf16, channels-last copy of the frozen trunk (made once per model)."""
    if model not in _BF16_TRUNKS:
        seq = torch.nn.Sequential(
            copy.deepcopy(model.norm), *copy.deepcopy(model.vgg.features[: model.split_index])
        )
        _BF16_TRUNKS[model] = seq.to(torch.bfloat16).to(memory_format=torch.channels_last).eval()
    return _BF16_TRUNKS[model]


def trunk_forward(model: FVGG, x: torch.Tensor, precision: str = "fp32") -> torch.Tensor:
    """The frozen trunk on a batch of RGB [0, 1] patches, in fp32 or bf16 (channels-last, oneDNN)."""
    with torch.no_grad():
        if precision == "bf16":
            x = x.to(memory_format=torch.channels_last).to(torch.bfloat16)
            return bf16_trunk(model)(x).float().contiguous()
        return model.trunk(x)


class FeatureCache:
    """Trunk outputs of a set of samples under one model/augmentation setting, stored below `folder`.

    One cache covers every sample of a data set (sorted by path), so the source split and the random
    file split of it share it; `features(variant, samples)` computes what is missing for those samples
    and returns the memory map with their row indices. Variant v of sample i is fixed by (seed, i, v).
    """

    def __init__(
        self,
        folder: Path | str,
        model: FVGG,
        samples: list[Sample],
        *,
        input_size: int,
        augment: AugmentConfig,
        seed: int,
        precision: str = "bf16",
        dtype: str = "float16",
        tag: str = "set",
        batch: int = 64,
    ):
        self.model = model
        self.samples = sorted({str(s.path): s for s in samples}.values(), key=lambda s: str(s.path))
        self.row = {str(s.path): i for i, s in enumerate(self.samples)}
        self.input_size = input_size
        self.augment = augment
        self.seed = seed
        self.precision = precision
        self.dtype = np.dtype(dtype)
        self.batch = batch
        ident = {
            "samples": hashlib.sha256(
                "\n".join(f"{s.path}|{s.label}" for s in self.samples).encode()
            ).hexdigest(),
            "n": len(self.samples),
            "init": getattr(model, "init_origin", "?"),
            "trunk": _trunk_digest(model),
            "input_size": input_size,
            "seed": seed,
            "precision": precision,
            "dtype": dtype,
        }
        self.key = hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:12]
        self.folder = Path(folder) / f"{tag}-{self.key}"
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / "ident.json").write_text(json.dumps(ident, indent=1, sort_keys=True))
        self._shape: tuple[int, ...] | None = None

    @property
    def feature_shape(self) -> tuple[int, ...]:
        if self._shape is None:
            with torch.no_grad():
                f = self.model.trunk(torch.zeros(1, 3, self.input_size, self.input_size))
            self._shape = tuple(f.shape[1:])
        return self._shape

    def rows(self, samples: list[Sample]) -> np.ndarray:
        try:
            return np.array([self.row[str(s.path)] for s in samples], dtype=np.int64)
        except KeyError as exc:
            raise ValueError(f"{exc.args[0]} is not in this feature cache") from exc

    def _paths(self, variant: int) -> tuple[Path, Path]:
        """Variant 0 (clean) is shared by every augmentation setting; the others are named by theirs."""
        tag = "v0" if variant == 0 else f"v{variant}-{self._augment_digest}"
        return self.folder / f"{tag}.npy", self.folder / f"{tag}.done.npy"

    @property
    def _augment_digest(self) -> str:
        return hashlib.sha256(json.dumps(self.augment.model_dump(), sort_keys=True).encode()).hexdigest()[:8]

    def done_mask(self, variant: int) -> np.ndarray:
        _, marker = self._paths(variant)
        return np.load(marker) if marker.is_file() else np.zeros(len(self.samples), bool)

    def features(self, variant: int, samples: list[Sample], description: str = "trunk features"):
        """(memory map (N_all, C, h, w), row of each of `samples`), computing missing rows first."""
        path, marker = self._paths(variant)
        rows = self.rows(samples)
        done = self.done_mask(variant)
        todo = np.unique(rows[~done[rows]])
        if len(todo) == 0 and path.is_file():
            return np.load(path, mmap_mode="r"), rows
        shape = (len(self.samples), *self.feature_shape)
        mode = "r+" if path.is_file() else "w+"
        arr = np.lib.format.open_memmap(path, mode=mode, dtype=self.dtype, shape=shape)
        with progress_bar() as bar:
            task = bar.add_task(f"{description} v{variant}", total=len(todo), info="")
            for lo in range(0, len(todo), self.batch):
                idx = todo[lo : lo + self.batch]
                x = np.stack(
                    [
                        make_variant(
                            self.samples[i].path, self.input_size, self.augment, self.seed, int(i), variant
                        )
                        for i in idx
                    ]
                )
                f = trunk_forward(self.model, torch.from_numpy(x).permute(0, 3, 1, 2), self.precision)
                arr[idx] = f.numpy().astype(self.dtype)
                arr.flush()
                done[idx] = True
                np.save(marker.with_name(marker.name + ".tmp.npy"), done)
                marker.with_name(marker.name + ".tmp.npy").replace(marker)
                bar.advance(task, len(idx))
        del arr
        return np.load(path, mmap_mode="r"), rows


def _trunk_digest(model: FVGG) -> str:
    h = hashlib.sha256()
    for name, t in model.state_dict().items():
        if name.startswith("vgg.features.") and int(name.split(".")[2]) < model.split_index:
            h.update(name.encode())
            h.update(t.detach().float().numpy().tobytes()[:4096])
    h.update(str(model.split_index).encode())
    h.update(model.norm.convention_name.encode())
    return h.hexdigest()[:16]
