"""Label masks of full images from three annotation formats, as one boolean mask per defect class:

- PNG masks: `<masks>/<class>/<stem>.png` (non-zero = labelled), or a class-id image `<masks>/<stem>.png`
  (0 no_defect, 1 crack, 2 spalling, as the simulator's label0);
- LabelMe JSON (one per image): polygons, rectangles, circles; line strips (crack traces) drawn
  `line_width_px` wide;
- COCO JSON (one per set): polygon or RLE segmentations, category names mapped to classes.

Label names map to classes by keyword ("crack" -> crack, "spall" -> spalling); others are ignored.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightlog import CLASS_ID, DEFECT_CLASSES

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
DEFECTS = DEFECT_CLASSES[1:]


class LabelError(ValueError):
    def __init__(self, path: Path | str, message: str):
        self.path = Path(path)
        super().__init__(f"{self.path}: {message}")


@dataclass
class LabelledImage:
    image_path: Path
    source: str
    masks: dict[str, np.ndarray]  # defect class -> (H, W) bool
    image: np.ndarray | None = None  # pixels when already in memory (simulated frames)
    k_of_size: dict[int, float] | None = None  # cut sizes (px) and rule k for this image; None: the config's


def class_of_label(name: str) -> str | None:
    n = name.lower()
    if "crack" in n:
        return "crack"
    if "spall" in n:
        return "spalling"
    return None


def masks_from_class_ids(ids: np.ndarray) -> dict[str, np.ndarray]:
    return {c: ids == CLASS_ID[c] for c in DEFECTS}


def _find_image(folder: Path, stem: str) -> Path | None:
    for ext in IMAGE_EXTENSIONS:
        p = folder / f"{stem}{ext}"
        if p.is_file():
            return p
    return None


def _read_mask(path: Path) -> np.ndarray:
    import cv2

    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise LabelError(path, "mask unreadable or corrupt")
    return m if m.ndim == 2 else m.max(axis=2)


def png_masks(images: Path, masks: Path) -> Iterator[LabelledImage]:
    """Images of `images` with masks from `masks` (per-class subfolders or class-id images)."""
    images, masks = Path(images), Path(masks)
    per_class = {c: masks / c for c in DEFECTS if (masks / c).is_dir()}
    for img in sorted(p for p in images.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS):
        if per_class:
            out = {}
            for c, folder in per_class.items():
                mp = _find_image(folder, img.stem)
                if mp is not None:
                    out[c] = _read_mask(mp) > 0
            if out:
                yield LabelledImage(img, img.stem, out)
        else:
            mp = _find_image(masks, img.stem)
            if mp is not None:
                yield LabelledImage(img, img.stem, masks_from_class_ids(_read_mask(mp)))


def _fill_shape(mask: np.ndarray, shape_type: str, pts: np.ndarray, line_width_px: int) -> None:
    import cv2

    p = np.round(pts).astype(np.int32)
    if shape_type in ("polygon", ""):
        cv2.fillPoly(mask, [p], 1)
    elif shape_type == "rectangle":
        (x0, y0), (x1, y1) = p[0], p[-1]
        cv2.rectangle(mask, (int(min(x0, x1)), int(min(y0, y1))), (int(max(x0, x1)), int(max(y0, y1))), 1, -1)
    elif shape_type == "circle":
        r = round(float(np.linalg.norm(pts[1] - pts[0])))
        cv2.circle(mask, (int(p[0][0]), int(p[0][1])), r, 1, -1)
    elif shape_type in ("linestrip", "line", "polyline"):
        cv2.polylines(mask, [p], False, 1, thickness=max(1, line_width_px))
    elif shape_type == "point":
        return
    else:
        raise ValueError(f"unsupported shape type '{shape_type}'")


def labelme(json_path: Path, line_width_px: int = 3) -> LabelledImage:
    """One LabelMe annotation file (its imagePath relative to the JSON)."""
    json_path = Path(json_path)
    try:
        data = json.loads(json_path.read_text())
        h, w = int(data["imageHeight"]), int(data["imageWidth"])
        image_path = (json_path.parent / data["imagePath"]).resolve()
        shapes = data.get("shapes", [])
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise LabelError(json_path, f"not a LabelMe file ({exc})") from exc
    masks = {c: np.zeros((h, w), np.uint8) for c in DEFECTS}
    for k, s in enumerate(shapes):
        cls = class_of_label(str(s.get("label", "")))
        if cls is None:
            continue
        try:
            _fill_shape(
                masks[cls],
                str(s.get("shape_type") or "polygon"),
                np.asarray(s["points"], float),
                line_width_px,
            )
        except (KeyError, ValueError, IndexError) as exc:
            raise LabelError(json_path, f"shape {k}: {exc}") from exc
    return LabelledImage(image_path, image_path.stem, {c: m > 0 for c, m in masks.items() if m.any()})


def labelme_folder(folder: Path, line_width_px: int = 3) -> Iterator[LabelledImage]:
    for p in sorted(Path(folder).glob("*.json")):
        yield labelme(p, line_width_px)


def rle_decode(rle: dict, h: int, w: int) -> np.ndarray:
    """COCO run-length encoding (uncompressed list or compressed string), column-major -> (h, w) bool."""
    counts = rle["counts"]
    if isinstance(counts, str):
        counts = _rle_string_counts(counts)
    flat = np.zeros(h * w, bool)
    pos, val = 0, False
    for c in counts:
        if val:
            flat[pos : pos + c] = True
        pos += c
        val = not val
    return flat.reshape(w, h).T


def _rle_string_counts(s: str) -> list[int]:
    """The counts of COCO's compressed RLE string (pycocotools' LEB128-like code with deltas)."""
    counts: list[int] = []
    i = 0
    while i < len(s):
        x, k, more = 0, 0, True
        while more:
            c = ord(s[i]) - 48
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            i += 1
            k += 1
            if not more and (c & 0x10):
                x |= -1 << (5 * k)
        if len(counts) > 2:
            x += counts[-2]
        counts.append(x)
    return counts


def coco(json_path: Path, images: Path | None = None) -> Iterator[LabelledImage]:
    """Every image of a COCO instances file that has crack/spalling annotations."""
    import cv2

    json_path = Path(json_path)
    try:
        data = json.loads(json_path.read_text())
        cats = {int(c["id"]): class_of_label(str(c["name"])) for c in data["categories"]}
        imgs = {int(i["id"]): i for i in data["images"]}
        anns = data["annotations"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise LabelError(json_path, f"not a COCO file ({exc})") from exc
    folder = Path(images) if images is not None else json_path.parent
    by_image: dict[int, list[dict]] = {}
    for a in anns:
        by_image.setdefault(int(a["image_id"]), []).append(a)
    for img_id in sorted(by_image):
        meta = imgs.get(img_id)
        if meta is None:
            raise LabelError(json_path, f"annotation refers to unknown image id {img_id}")
        h, w = int(meta["height"]), int(meta["width"])
        masks = {c: np.zeros((h, w), np.uint8) for c in DEFECTS}
        for a in by_image[img_id]:
            cls = cats.get(int(a["category_id"]))
            if cls is None:
                continue
            seg = a.get("segmentation")
            if isinstance(seg, list):
                for poly in seg:
                    cv2.fillPoly(
                        masks[cls], [np.round(np.asarray(poly, float).reshape(-1, 2)).astype(np.int32)], 1
                    )
            elif isinstance(seg, dict):
                masks[cls] |= rle_decode(seg, h, w).astype(np.uint8)
        path = (folder / meta["file_name"]).resolve()
        yield LabelledImage(path, path.stem, {c: m > 0 for c, m in masks.items() if m.any()})
