"""The dataset manifest: one CSV row per patch (path, class, source photo, size, optional split).

Paths are stored relative to the manifest's folder when they lie below it, else absolute, so a
manifest and its patches can be moved together. `source` names the photo (or flight segment) a
patch was cut from; every split is made by source so alike patches never fall on two sides.
"""

from __future__ import annotations

import csv
import hashlib
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

from flightlog import DEFECT_CLASSES

COLUMNS = ("path", "class", "source", "width", "height", "split", "note")
REQUIRED = ("path", "class", "source", "width", "height")
SPLITS = ("train", "val", "test")


class ManifestError(ValueError):
    """A manifest cannot be used; the message names the file (and line)."""

    def __init__(self, path: Path | str, message: str):
        self.path = Path(path)
        super().__init__(f"{self.path}: {message}")


@dataclass(frozen=True)
class Sample:
    path: Path  # absolute
    label: str  # one of DEFECT_CLASSES
    source: str  # source photo / flight segment id
    width: int
    height: int
    split: str = ""  # train | val | test | "" (unassigned)
    note: str = ""  # how the name was interpreted when it deviates from the pattern

    @property
    def class_id(self) -> int:
        return DEFECT_CLASSES.index(self.label)


@dataclass
class Manifest:
    samples: list[Sample] = field(default_factory=list)
    classes: tuple[str, ...] = DEFECT_CLASSES

    def __len__(self) -> int:
        return len(self.samples)

    def of_split(self, split: str) -> Manifest:
        return Manifest([s for s in self.samples if s.split == split], self.classes)

    @property
    def has_split(self) -> bool:
        return any(s.split for s in self.samples)

    def counts(self) -> Counter:
        return Counter(s.label for s in self.samples)

    def sources(self) -> set[str]:
        return {s.source for s in self.samples}

    def with_splits(self, split_of_sample: list[str]) -> Manifest:
        return Manifest(
            [replace(s, split=sp) for s, sp in zip(self.samples, split_of_sample, strict=True)], self.classes
        )

    def check_classes(self, where: Path | str = "manifest") -> None:
        """Every class must have samples (an empty class is an error)."""
        counts = self.counts()
        empty = [c for c in self.classes if counts.get(c, 0) == 0]
        if empty:
            raise ManifestError(where, f"class(es) {empty} have no samples (counts: {dict(counts)})")

    # ------------------------------------------------------------------ files
    def write(self, path: Path | str) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        root = path.parent.resolve()
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(COLUMNS)
            for s in self.samples:
                w.writerow([_rel(s.path, root), s.label, s.source, s.width, s.height, s.split, s.note])
        tmp.replace(path)
        return path

    @classmethod
    def read(cls, path: Path | str) -> Manifest:
        path = Path(path)
        if not path.is_file():
            raise ManifestError(path, "manifest file not found")
        root = path.parent.resolve()
        samples = []
        try:
            with path.open(newline="") as f:
                reader = csv.DictReader(f)
                missing = [c for c in REQUIRED if c not in (reader.fieldnames or [])]
                if missing:
                    raise ManifestError(path, f"missing column(s) {missing}; expected {list(REQUIRED)}")
                for lineno, row in enumerate(reader, start=2):
                    samples.append(_parse_row(path, lineno, row, root))
        except UnicodeDecodeError as exc:
            raise ManifestError(path, f"not a text CSV ({exc})") from exc
        except csv.Error as exc:
            raise ManifestError(path, f"malformed CSV: {exc}") from exc
        if not samples:
            raise ManifestError(path, "manifest has no samples")
        return cls(samples)


def _parse_row(path: Path, lineno: int, row: dict, root: Path) -> Sample:
    label = (row.get("class") or "").strip()
    if label not in DEFECT_CLASSES:
        raise ManifestError(path, f"line {lineno}: class '{label}' is not one of {list(DEFECT_CLASSES)}")
    try:
        width, height = int(row["width"]), int(row["height"])
    except (TypeError, ValueError) as exc:
        raise ManifestError(path, f"line {lineno}: width/height must be integers") from exc
    p = Path((row.get("path") or "").strip())
    if not str(p):
        raise ManifestError(path, f"line {lineno}: empty path")
    split = (row.get("split") or "").strip()
    if split and split not in SPLITS:
        raise ManifestError(path, f"line {lineno}: split '{split}' is not one of {list(SPLITS)}")
    source = (row.get("source") or "").strip()
    if not source:
        raise ManifestError(path, f"line {lineno}: empty source")
    return Sample(
        p if p.is_absolute() else root / p,
        label,
        source,
        width,
        height,
        split,
        (row.get("note") or "").strip(),
    )


def _rel(p: Path, root: Path) -> str:
    try:
        return str(p.resolve().relative_to(root))
    except ValueError:
        return str(p.resolve())


def sample_key(s: Sample) -> str:
    """A sample's identity independent of where the data set lies: class folder / file name."""
    return f"{s.path.parent.name}/{s.path.name}"


def manifest_hash(manifest: Manifest) -> str:
    """sha256 (16 hex) of the samples' identity (folder/name, class, source), wherever they lie."""
    h = hashlib.sha256()
    for key in sorted(f"{sample_key(s)}|{s.label}|{s.source}" for s in manifest.samples):
        h.update(key.encode() + b"\n")
    return h.hexdigest()[:16]
