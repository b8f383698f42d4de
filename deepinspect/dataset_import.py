"""Import folder-per-class patch sets (the CSSC patches first) into a manifest.

CSSC names are `<prefix><SSS><PPP>.jpg`: SSS the source photo, PPP the patch. Crack and spalling
photos are numbered separately, so the source id is `<family>:<SSS>` with family crack (crack/,
crack_negative/) or spalling (spalling/, spalling_negative/). Names that deviate are handled so:

- five-digit names (`nonAccept00001.jpg`, ~4,500 background images in spalling_negative/) carry no
  photo number; neighbouring numbers come from one image, so runs of `unnumbered_block` consecutive
  numbers form one pseudo-source `<family>:u<block>` (note `five_digit`);
- a prefix that disagrees with the folder (`accept*` in a negative folder, `nonAccept*` in a
  positive one): the folder is the label; the photo number still gives the source (note
  `prefix_mismatch`); `mismatched_prefix: drop` leaves them out;
- anything else: the `source_regex` of the config, or the file itself as its own source (note
  `own_source`).

Corrupt or unreadable images are skipped and listed; an empty class is an error.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from deepinspect.config import ImportConfig
from deepinspect.images import ImageError, image_header_size, image_size
from deepinspect.manifest import Manifest, ManifestError, Sample
from deepinspect.progress import track

CSSC_NAME = re.compile(r"^(?P<prefix>accept|nonAccept)(?P<photo>\d{3})(?P<patch>\d{3})$")
CSSC_UNNUMBERED = re.compile(r"^(?P<prefix>accept|nonAccept)(?P<number>\d{5})$")
POSITIVE_PREFIX = "accept"


@dataclass
class ImportResult:
    manifest: Manifest
    skipped: list[tuple[Path, str]] = field(default_factory=list)  # (file, reason)
    notes: dict[str, int] = field(default_factory=dict)  # how many names were read each deviating way


def source_of(folder: str, stem: str, label: str, cfg: ImportConfig) -> tuple[str | None, str]:
    """(source id, note) of one file; source None means: leave the file out (note says why)."""
    family = cfg.family_of_folder.get(folder, folder)
    m = CSSC_NAME.match(stem)
    if m:
        expected = POSITIVE_PREFIX if label != "no_defect" else "nonAccept"
        note = "" if m["prefix"] == expected else "prefix_mismatch"
        if note and cfg.mismatched_prefix == "drop":
            return None, note
        return f"{family}:{m['photo']}", note
    m = CSSC_UNNUMBERED.match(stem)
    if m:
        block = int(m["number"]) // cfg.unnumbered_block
        return f"{family}:u{block:04d}", "five_digit"
    if cfg.source_regex:
        m2 = re.search(cfg.source_regex, stem)
        if m2 and m2.groupdict().get("source"):
            return f"{family}:{m2['source']}", ""
    return f"{family}:{stem}", "own_source"


def import_folders(root: Path | str, cfg: ImportConfig | None = None) -> ImportResult:
    """A manifest of every image under root/<class folder>/ (see the module docstring)."""
    cfg = cfg or ImportConfig()
    root = Path(root)
    if not root.is_dir():
        raise ManifestError(root, "dataset folder not found")
    folders = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    unknown = [p.name for p in folders if p.name not in cfg.class_of_folder]
    known = [p for p in folders if p.name in cfg.class_of_folder]
    if not known:
        raise ManifestError(
            root, f"no class folders found (expected some of {sorted(cfg.class_of_folder)}; found {unknown})"
        )
    files: list[tuple[Path, str]] = []
    for folder in known:
        files += [
            (p, folder.name)
            for p in sorted(folder.rglob("*"))
            if p.is_file() and p.suffix.lower() in cfg.extensions
        ]
    result = ImportResult(Manifest())
    for path, folder in track(files, "import"):
        label = cfg.class_of_folder[folder]
        source, note = source_of(folder, path.stem, label, cfg)
        if note:
            result.notes[note] = result.notes.get(note, 0) + 1
        if source is None:
            result.skipped.append((path, f"dropped by policy ({note})"))
            continue
        try:
            w, h = image_size(path) if cfg.verify_images else image_header_size(path)
        except ImageError as exc:
            result.skipped.append((path, exc.reason))
            continue
        result.manifest.samples.append(Sample(path.resolve(), label, source, w, h, "", note))
    if unknown:
        result.notes["ignored_folders:" + ",".join(unknown)] = len(unknown)
    result.manifest.check_classes(root)
    return result
