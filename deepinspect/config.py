"""Typed configuration of every step (pydantic), with defaults that work and a YAML loader.

A YAML file may hold any subset of the fields, e.g. for `bridgescan train --config train.yaml`:

    iterations: 1200
    augment: {blur_p: 0.3}
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

M = TypeVar("M", bound=BaseModel)

CSSC_CLASS_OF_FOLDER = {
    "crack": "crack",
    "crack_negative": "no_defect",
    "spalling": "spalling",
    "spalling_negative": "no_defect",
    # a plain folder-per-class set named by the classes themselves
    "no_defect": "no_defect",
}
# CSSC numbers crack photos and spalling photos separately: the family makes the source id unique.
CSSC_FAMILY_OF_FOLDER = {
    "crack": "crack",
    "crack_negative": "crack",
    "spalling": "spalling",
    "spalling_negative": "spalling",
}


class _Config(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ImportConfig(_Config):
    class_of_folder: dict[str, str] = Field(default_factory=lambda: dict(CSSC_CLASS_OF_FOLDER))
    family_of_folder: dict[str, str] = Field(default_factory=lambda: dict(CSSC_FAMILY_OF_FOLDER))
    # CSSC's five-digit names (`nonAccept00001.jpg`, background images without a photo number) are
    # grouped into pseudo-sources of this many consecutive numbers (neighbours come from one image).
    unnumbered_block: int = Field(50, ge=1)
    # 'accept' names in a negative folder / 'nonAccept' in a positive one: the folder is the label;
    # 'drop' leaves them out instead.
    mismatched_prefix: Literal["keep", "drop"] = "keep"
    # For other sets: a regex whose group 'source' gives the source photo from the file stem;
    # without it every file is its own source.
    source_regex: str | None = None
    extensions: tuple[str, ...] = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
    verify_images: bool = True  # decode every image so corrupt ones are found and listed now


class BuildConfig(_Config):
    """The CSSC paper's sub-image rule (section III): a cut with at least k*N labelled pixels of a class
    (N = that class's labelled pixels in the image) is positive, one with none is negative, else dropped."""

    k_of_size: dict[int, float] = Field(default_factory=lambda: {100: 0.04, 130: 0.06})
    cuts_per_image: int = Field(400, ge=1)  # random cuts tried per image and size
    max_negatives_per_image: int | None = 60  # None keeps every negative cut
    # Large defects: k*N can exceed what a cut can hold (then nothing would be positive); the threshold is
    # capped at this fraction of the cut's area (no change while k*N is below it). None: the bare rule.
    max_threshold_fraction: float | None = Field(0.5, gt=0.0, le=1.0)
    seed: int = 0
    image_format: Literal["png", "jpg"] = "png"


class FromSimConfig(_Config):
    build: BuildConfig = Field(default_factory=BuildConfig)
    # Cuts covering a fixed size on the surface (m -> rule k), at the frame's median ground-truth depth:
    # the sizes the detector's distance-dependent window sees (0.25 m, and 0.325 m as 130/100 of it).
    # None cuts the paper's fixed 100x100 and 130x130 pixels (build.k_of_size).
    k_of_size_m: dict[float, float] | None = Field(default_factory=lambda: {0.25: 0.04, 0.325: 0.06})
    min_cut_px: int = 24
    camera: str = "cam0"
    frame_step: int = Field(5, ge=1)  # use every n-th frame (neighbouring frames are near duplicates)
    segment_s: float = Field(10.0, gt=0.0)  # frames of one log within this time form one source
    min_defect_pixels: int = 20  # frames with fewer labelled pixels give only negatives


class SplitConfig(_Config):
    fractions: tuple[float, float, float] = (0.7, 0.1, 0.2)  # train, val, test
    seed: int = 0
    by: Literal["source", "file"] = "source"


class AugmentConfig(_Config):
    """What the paper saw fail (blur, low contrast, brightness) plus flips; applied per cached variant."""

    flip_p: float = 0.5
    rot90_p: float = 0.5
    blur_p: float = 0.3
    blur_sigma_px: tuple[float, float] = (0.5, 2.0)
    contrast_p: float = 0.4
    contrast_range: tuple[float, float] = (0.4, 1.0)
    brightness_p: float = 0.4
    brightness_range: tuple[float, float] = (-0.25, 0.25)  # added to [0, 1] intensities
    gray_p: float = 0.3  # mono cameras: luminance in all three channels
    noise_p: float = 0.2
    noise_sigma: float = 0.02
    crop_scale: tuple[float, float] = (1.0, 1.0)  # random square crop of this fraction, resized back


class TrainConfig(_Config):
    arch: Literal["fvgg", "compact"] = "fvgg"
    init: Literal["auto", "imagenet", "hed", "scratch"] = "auto"
    frozen_layers: int = Field(11, ge=0, le=13)
    input_size: int = 100
    # the paper's schedule: 400 iterations of batch 40, lr 1e-3, then 5e-4 after 200, cross-entropy
    iterations: int = Field(400, ge=1)
    batch_size: int = Field(40, ge=1)
    lr: float = 1e-3
    lr_steps: dict[int, float] = Field(default_factory=lambda: {200: 5e-4})
    momentum: float = 0.9
    weight_decay: float = 5e-4
    optimizer: Literal["sgd", "adam"] = "sgd"
    balance_classes: bool = True
    # with balance_classes: each class's share of a batch (None: equal shares)
    class_shares: dict[str, float] | None = None
    seed: int = 0
    split: SplitConfig = Field(default_factory=SplitConfig)
    augment: AugmentConfig = Field(default_factory=AugmentConfig)
    # Feature cache of the frozen trunk: variant 0 is the clean patch, the others are augmented.
    cache_variants: int = Field(2, ge=1)
    augmented_fraction: float = Field(0.5, gt=0.0, le=1.0)  # training patches that get augmented variants
    cache_dir: Path | None = None  # default: $XDG_CACHE_HOME/bridgescan/features (shared by runs)
    cache_dtype: Literal["float16", "float32"] = "float16"
    trunk_precision: Literal["bf16", "fp32"] = "bf16"  # bf16 runs the frozen trunk ~4x faster on AVX512/AMX
    # autocast of the trained layers (fp32 weights); "auto": bf16 where the CPU has bf16 arithmetic
    # (AVX512-BF16 or AMX), else fp32: emulated, its backward pass took 24 s a step on an AVX2 CPU
    head_precision: Literal["auto", "bf16", "fp32"] = "auto"
    max_train_per_source_class: int | None = None  # cap redundant patches of one photo
    checkpoint_every: int = 100
    threads: int = 2
    eval_batch: int = 128
    init_from: Path | None = None  # continue from a model file (fine-tuning, e.g. on simulated field data)
    # Distillation (compact model): weight of the teacher's soft targets and their temperature.
    teacher: Path | None = None
    distill_weight: float = 0.5
    distill_temperature: float = 2.0


class DetectConfig(_Config):
    window_m: float = Field(0.25, gt=0.0)  # physical size a window covers on the surface
    stride_fraction: float = Field(0.32, gt=0.0, le=1.0)  # informational: the model's stride / window
    depth: Literal["auto", "groundtruth", "stereo", "standoff"] = "auto"
    standoff_m: float = Field(3.0, gt=0.0)  # planned distance when no depth is known
    scale_step: float = Field(1.25, gt=1.0)  # ratio between neighbouring scale bands of the frame
    min_scale: float = 0.25
    max_scale: float = 4.0
    thresholds: dict[str, float] | None = None  # per class; None uses the model's calibrated ones
    frame_step: int = Field(1, ge=1)
    camera: str = "cam0"
    threads: int = 2
    precision: Literal["fp32", "bf16"] = "fp32"


class SimWindowsConfig(_Config):
    """The detector's own windows on simulated logs (`dataset from-sim --windows`): every window
    the dense pass sees at its depth-dependent scale, labelled by the rule on its frame box. Plain
    concrete, sky and ground are ~95% of the windows of a flight; only a share of them is kept."""

    camera: str = "cam0"
    frame_step: int = Field(4, ge=1)
    segment_s: float = Field(10.0, gt=0.0)  # frames of one log within this time form one source
    rule_k: float = Field(0.04, gt=0.0, lt=1.0)  # the 100x100 value: a window is one sub-image
    negative_fraction: float = Field(0.05, gt=0.0, le=1.0)  # no_defect windows kept, at random
    window_px: int = Field(64, ge=8)  # the compact net's window
    stride_px: int = Field(16, ge=1)
    # each frame also as a camera of this fraction of the resolution would see it (area-downscaled
    # image, a coarse pixel labelled by any defect it holds, nearest depth, focal length scaled):
    # 0.5 is the demo's camera
    frame_scales: tuple[float, ...] = (1.0, 0.5)
    # hard negatives: a model scores every no_defect window, and those it calls a defect with at
    # least `hard_negative_min_p` are kept too (`hard_negative_fraction` of them, at random): the
    # tie holes, stains and edges a model trained on random negatives still flags
    hard_negative_model: Path | None = None
    hard_negative_min_p: float = Field(0.3, gt=0.0, lt=1.0)
    hard_negative_fraction: float = Field(1.0, gt=0.0, le=1.0)
    seed: int = 0
    detect: DetectConfig = Field(default_factory=DetectConfig)


def load_config(cls: type[M], path: Path | str | None = None, **overrides) -> M:
    """`cls` from a YAML file (any subset of its fields) with keyword overrides on top."""
    data: dict = {}
    if path is not None:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except OSError as exc:
            raise ValueError(f"{path}: cannot read config ({exc.strerror})") from exc
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML: {exc}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping of {cls.__name__} fields")
    data.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        where = f"{path}: " if path is not None else ""
        raise ValueError(f"{where}invalid {cls.__name__}: {exc}") from exc
