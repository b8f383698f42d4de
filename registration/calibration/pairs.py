"""Pairing left and right calibration images given as two globs or lists."""

from __future__ import annotations

import glob as _glob
import re
from dataclasses import dataclass
from pathlib import Path

_DIGITS = re.compile(r"\d+")


@dataclass(frozen=True)
class ImagePair:
    left: Path
    right: Path

    @property
    def name(self) -> str:
        return f"{self.left.name}|{self.right.name}"


def expand_glob(pattern: str | Path) -> list[Path]:
    """Files matching a glob pattern (sorted); a plain existing path is returned as is."""
    pattern = str(pattern)
    return sorted(Path(p) for p in _glob.glob(pattern) if Path(p).is_file())


def _number_key(path: Path) -> tuple[int, ...]:
    return tuple(int(d) for d in _DIGITS.findall(path.stem))


def pair_images(left: list[Path], right: list[Path]) -> tuple[list[ImagePair], list[str]]:
    """Pairs by the numbers in the file names (left07 with right07) when they identify every
    image, otherwise by sorted order. Returns the pairs and a message per unpaired image."""
    left, right = sorted(left), sorted(right)
    keys_l = [_number_key(p) for p in left]
    keys_r = [_number_key(p) for p in right]
    unique = len(set(keys_l)) == len(keys_l) and len(set(keys_r)) == len(keys_r)
    if unique and all(keys_l) and all(keys_r):
        by_key = dict(zip(keys_r, right, strict=True))
        pairs = [ImagePair(p, by_key[k]) for p, k in zip(left, keys_l, strict=True) if k in by_key]
        missing = [
            f"{p}: no right image with the same number; skipped"
            for p, k in zip(left, keys_l, strict=True)
            if k not in by_key
        ]
        left_keys = set(keys_l)
        missing += [
            f"{p}: no left image with the same number; skipped"
            for p, k in zip(right, keys_r, strict=True)
            if k not in left_keys
        ]
        return pairs, missing
    if len(left) != len(right):
        raise ValueError(
            f"cannot pair {len(left)} left with {len(right)} right images: "
            "their names carry no unique numbers and the counts differ"
        )
    return [ImagePair(a, b) for a, b in zip(left, right, strict=True)], []
