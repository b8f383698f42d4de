"""Patch loading and the augmentations for what the paper saw fail: blur, low contrast, brightness
(plus flips, quarter turns, sensor noise and mono cameras). Deterministic per (seed, sample, variant)."""

from __future__ import annotations

import numpy as np

from deepinspect.config import AugmentConfig
from deepinspect.images import read_rgb


def load_patch(path, size: int) -> np.ndarray:
    """RGB float32 [0, 1] (size, size, 3); patches of another size are resized (area filter)."""
    import cv2

    rgb = read_rgb(path)
    if rgb.shape[0] != size or rgb.shape[1] != size:
        interp = cv2.INTER_AREA if rgb.shape[0] > size else cv2.INTER_LINEAR
        rgb = cv2.resize(rgb, (size, size), interpolation=interp)
    return rgb.astype(np.float32) / 255.0


def augment(img: np.ndarray, cfg: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """A randomly altered copy of an RGB float [0, 1] patch."""
    import cv2

    x = img
    lo, hi = cfg.crop_scale
    if hi < 1.0 or lo < 1.0:
        n = img.shape[0]
        side = max(8, round(n * float(rng.uniform(lo, hi))))
        if side < n:
            y0, x0 = (int(v) for v in rng.integers(0, n - side + 1, size=2))
            x = cv2.resize(img[y0 : y0 + side, x0 : x0 + side], (n, n), interpolation=cv2.INTER_LINEAR)
    if rng.random() < cfg.flip_p:
        x = x[:, ::-1]
    if rng.random() < cfg.rot90_p:
        x = np.rot90(x, k=int(rng.integers(1, 4)))
    x = np.ascontiguousarray(x)
    if rng.random() < cfg.gray_p:
        g = cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)
        x = np.repeat(g[..., None], 3, axis=2)
    if rng.random() < cfg.blur_p:
        sigma = float(rng.uniform(*cfg.blur_sigma_px))
        x = cv2.GaussianBlur(x, (0, 0), sigmaX=sigma)
    if rng.random() < cfg.contrast_p:
        c = float(rng.uniform(*cfg.contrast_range))
        x = (x - x.mean()) * c + x.mean()
    if rng.random() < cfg.brightness_p:
        x = x + float(rng.uniform(*cfg.brightness_range))
    if rng.random() < cfg.noise_p:
        x = x + rng.normal(0.0, cfg.noise_sigma, size=x.shape).astype(np.float32)
    return np.clip(x, 0.0, 1.0).astype(np.float32)


def variant_rng(seed: int, index: int, variant: int) -> np.random.Generator:
    return np.random.default_rng([seed, index, variant])


def make_variant(path, size: int, cfg: AugmentConfig, seed: int, index: int, variant: int) -> np.ndarray:
    """Variant 0 is the clean patch; variant v > 0 an augmentation fixed by (seed, index, v)."""
    img = load_patch(path, size)
    return img if variant == 0 else augment(img, cfg, variant_rng(seed, index, variant))
