"""Reading patch images strictly: a truncated or corrupt file is an `ImageError` naming it (Pillow
refuses truncated JPEG/PNG data, which OpenCV would half-decode with a warning)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np


class ImageError(ValueError):
    """An image cannot be used; the message names the file."""

    def __init__(self, path: Path | str, message: str):
        self.path = Path(path)
        self.reason = message
        super().__init__(f"{self.path}: {message}")


def read_rgb(path: Path | str) -> np.ndarray:
    """(H, W, 3) uint8 RGB; grayscale and palette images are converted, truncated or corrupt ones raise."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                im.load()
                arr = np.asarray(im.convert("RGB"))
    except FileNotFoundError as exc:
        raise ImageError(path, "file not found") from exc
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError, Image.DecompressionBombWarning) as exc:
        raise ImageError(path, f"unreadable or corrupt image ({exc})") from exc
    if arr.ndim != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ImageError(path, f"unexpected image shape {arr.shape}")
    return arr


def image_size(path: Path | str) -> tuple[int, int]:
    """(width, height) after a full decode (so corrupt data is found now, not in training)."""
    arr = read_rgb(path)
    return int(arr.shape[1]), int(arr.shape[0])


def image_header_size(path: Path | str) -> tuple[int, int]:
    """(width, height) from the file header only (fast; does not find corrupt pixel data)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except FileNotFoundError as exc:
        raise ImageError(path, "file not found") from exc
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise ImageError(path, f"unreadable image header ({exc})") from exc


def to_gray3(rgb: np.ndarray) -> np.ndarray:
    """Luminance replicated into three channels (what a mono camera gives an RGB network)."""
    import cv2

    g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    return np.repeat(g[..., None], 3, axis=2)
