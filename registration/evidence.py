"""Per-image defect evidence for the map vote, on the original (distorted) left image grid:
class probabilities per pixel (NaN where no window covers it) and a fine crack-pixel mask.

`DetectionEvidence` reads the classifier's windows (detections.jsonl); `OracleEvidence` (test and
benchmark mode only) makes the same evidence from a simulated log's ground-truth label images, so
registration and measurement can be evaluated apart from the classifier.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
from scipy import ndimage

from flightlog import CLASS_ID, DEFECT_CLASSES, FlightLog, LogError

CRACK = CLASS_ID["crack"]
SPALLING = CLASS_ID["spalling"]


@dataclass
class ImageEvidence:
    probs: np.ndarray  # (H, W, C) float32 in DEFECT_CLASSES order, NaN where nothing was classified
    crack_mask: np.ndarray  # (H, W) bool, pixels on a crack
    boxes: np.ndarray  # (K, 4) x, y, w, h of windows decided as a defect (for the review)
    box_class: np.ndarray  # (K,) class id of each box
    spall_mask: np.ndarray | None = None  # (H, W) bool, pixels in a spall's cavity (None: not known)
    spall_searched: np.ndarray | None = None  # (H, W) bool, where cavities were looked for (None: all)
    # (H, W) bool, the cavities grown over their whole openings (`cavity_openings`; None: not
    # looked for)
    spall_opening_mask: np.ndarray | None = None


class EvidenceSource(Protocol):
    name: str

    def evidence(
        self, t_ns: int, image: np.ndarray, gsd_m_per_px: float | None = None
    ) -> ImageEvidence | None: ...


def odd_px(size: float) -> int:
    """The odd pixel count nearest `size` (structuring elements are centred)."""
    return int(2 * round(size / 2) + 1)


def blackhat(image: np.ndarray, size_px: int, blur_px: int) -> np.ndarray:
    """Morphological black-hat (closing minus image) with an ellipse `size_px` wide, after a
    `blur_px` Gaussian: how much darker a pixel is than the surface around it, for dark structures
    narrower than the element."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size_px, size_px))
    blur = cv2.GaussianBlur(image, (blur_px, blur_px), 0)
    return cv2.morphologyEx(blur, cv2.MORPH_BLACKHAT, k).astype(np.float32)


def above_robust(values: np.ndarray, region: np.ndarray, k_sigma: float) -> np.ndarray:
    """Pixels of `region` whose value is above the region's median + k robust sigma (MAD)."""
    vals = values[region]
    med = float(np.median(vals))
    sigma = 1.4826 * float(np.median(np.abs(vals - med))) + 1e-3
    return (values > med + k_sigma * sigma) & region


@dataclass(frozen=True)
class CrackSegmentation:
    """Settings of `crack_pixels` (MeasureConfig.crack_seg_*)."""

    block_px: int  # black-hat element: dark lines narrower than this are found (the least)
    k_sigma: float  # threshold above the windows' median black-hat, in robust sigma
    valley_fraction: float  # a crack's dark valley is narrower than this share of the block ...
    valley_share: float  # ... so an element that narrow recovers at least this share of its darkening
    max_width_m: float | None = None  # the widest crack kept; with a view's GSD it sets the sizes

    def sizes(self, gsd_m_per_px: float | None = None) -> tuple[int, int]:
        """(block, valley) element sizes in px, odd: the configured block and its valley share (15
        and 5 px), grown at a fine GSD until the valley spans `max_width_m` (a 4 mm crack is 8 px
        wide at 0.5 mm/px)."""
        block = self.block_px
        if self.max_width_m and gsd_m_per_px and np.isfinite(gsd_m_per_px) and gsd_m_per_px > 0:
            block = max(block, int(np.ceil(self.max_width_m / gsd_m_per_px / self.valley_fraction)))
        block = int(2 * (block // 2) + 1)
        return block, max(3, odd_px(block * self.valley_fraction))


def crack_pixels(
    image: np.ndarray, region: np.ndarray, seg: CrackSegmentation, gsd_m_per_px: float | None = None
) -> np.ndarray:
    """Thin dark lines inside `region` (bool): the black-hat above median + k robust sigma, as
    elongated components whose darkening a narrow element mostly recovers (`seg.sizes` at the
    view's GSD). A crack is a sharp valley a few pixels wide; a weathering stain or streak is a
    broad shallow band, which only the wide element sees (median share of the narrow element's
    black-hat below `seg.valley_share`)."""
    if not region.any():
        return np.zeros_like(region)
    block_px, valley_px = seg.sizes(gsd_m_per_px)
    bh = blackhat(image, block_px, 3)
    mask = above_robust(bh, region, seg.k_sigma)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    if n > 1:
        # a crack is elongated: its bounding box is long compared with its pixel count's square root
        long_side = np.maximum(stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT])
        keep[1:] = (stats[1:, cv2.CC_STAT_AREA] >= 6) & (
            long_side >= 2.5 * np.sqrt(stats[1:, cv2.CC_STAT_AREA])
        )
    if keep.any():
        share = blackhat(image, valley_px, 3) / np.maximum(bh, 1.0)
        cand = np.flatnonzero(keep)
        keep[cand] = np.asarray(ndimage.median(share, lab, index=cand)) >= seg.valley_share
    return keep[lab]


MAX_CAVITY_ELONGATION = 3.0  # major / minor axis of a cavity blob (second moments)
# a cavity's opening reaches this share of its radius out from its dark core (its walls and rim)
OPENING_REACH_SHARE = 0.6
GRABCUT_MIN_SAMPLES = 10  # pixels per side: each side's model is a mixture of five Gaussians
GRABCUT_SEED = 0  # the same segmentation of the same image, run after run


def spall_pixels(
    image: np.ndarray,
    region: np.ndarray,
    window_px: float,
    block_windows: float,
    k_sigma: float,
    min_size: float,
    k_sigma_low: float | None = None,
) -> np.ndarray:
    """The cavities inside `region` (bool, the union of spalling windows): dark blobs, i.e. the
    morphological black-hat with an element `block_windows` windows wide (so a cavity up to that
    size is filled by the closing) above median + k robust sigma of the region, as compact
    components at least `min_size` windows across (a disc's area; tie holes and pores are smaller).
    A spall's cavity reads dark: its broken faces are rough and self-shadowed.

    `k_sigma_low` (hysteresis): each cavity found grows over the connected pixels above median +
    `k_sigma_low` sigma (its walls are less dark than its shadowed core) where it stays compact;
    no blob is found at that level that was not found above `k_sigma`."""
    if not region.any():
        return np.zeros_like(region)
    block = odd_px(block_windows * window_px)
    bh = blackhat(image, block, 5)
    min_area = np.pi / 4 * (min_size * window_px) ** 2
    cavities = _compact_blobs(above_robust(bh, region, k_sigma), min_area)
    if k_sigma_low is None or k_sigma_low >= k_sigma or not cavities.any():
        return cavities
    weak = _open(above_robust(bh, region, k_sigma_low))
    _, lab = cv2.connectedComponents((weak | cavities).astype(np.uint8), connectivity=8)
    grown = cavities.copy()
    for c in np.unique(lab[cavities]):
        blob = lab == c
        if _elongation(blob) <= MAX_CAVITY_ELONGATION:
            grown |= blob
    return grown


def cavity_openings(
    image: np.ndarray,
    region: np.ndarray,
    cavities: np.ndarray,
    reach_share: float = OPENING_REACH_SHARE,
    iterations: int = 3,
) -> np.ndarray:
    """The cavities grown over the rest of their openings by GrabCut (Rother et al. 2004, OpenCV's
    `grabCut`): per cavity, its dark core (eroded by a pixel) is sure foreground, the pixels within
    `reach_share` of its radius (of a disc of its area) probably foreground, a ring beyond them out
    to a radius probably background and the rest of its crop background; grey-level mixtures of
    both and a contrast-weighted smoothness term decide, and the foreground connected to the core
    is kept. The black-hat finds a spall's shadowed core only: the wall turned to the sun reads
    brighter than the face, the freshly broken rim lighter, and the walls between them span every
    grey level, which no threshold on one side of the face separates from it."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(cavities.astype(np.uint8), connectivity=8)
    out = cavities.copy()
    H, W = cavities.shape
    for c in range(1, n):
        radius = np.sqrt(stats[c, cv2.CC_STAT_AREA] / np.pi)
        reach = int(np.ceil(reach_share * radius))
        if reach < 1:
            continue
        pad = reach + 3 + int(np.ceil(radius))
        x, y, w, h = stats[c, :4]
        x0, y0, x1, y1 = max(x - pad, 0), max(y - pad, 0), min(x + w + pad, W), min(y + h + pad, H)
        blob = lab[y0:y1, x0:x1] == c
        dist = cv2.distanceTransform((~blob).astype(np.uint8), cv2.DIST_L2, 5)
        labels = np.full(blob.shape, cv2.GC_BGD, np.uint8)
        labels[dist <= pad] = cv2.GC_PR_BGD
        labels[dist <= reach] = cv2.GC_PR_FGD
        labels[cv2.erode(blob.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0] = cv2.GC_FGD
        fg_seed = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
        if fg_seed.sum() < GRABCUT_MIN_SAMPLES or (~fg_seed).sum() < GRABCUT_MIN_SAMPLES:
            continue  # too few pixels of either side to fit its mixture
        crop = cv2.cvtColor(np.ascontiguousarray(image[y0:y1, x0:x1], np.uint8), cv2.COLOR_GRAY2BGR)
        models = np.zeros((1, 65)), np.zeros((1, 65))
        cv2.setRNGSeed(GRABCUT_SEED)  # its mixtures start from k-means on the thread's RNG
        cv2.grabCut(crop, labels, None, *models, iterations, cv2.GC_INIT_WITH_MASK)
        fg = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
        _, parts = cv2.connectedComponents(fg.astype(np.uint8), connectivity=8)
        core = np.unique(parts[blob & fg])
        out[y0:y1, x0:x1] |= np.isin(parts, core[core > 0]) & region[y0:y1, x0:x1]
    return out


def _open(mask: np.ndarray) -> np.ndarray:
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0


def _elongation(blob: np.ndarray) -> float:
    """Major over minor axis of a blob (bool), from its second moments."""
    ys, xs = np.nonzero(blob)
    ev = np.linalg.eigvalsh(np.cov(np.stack([xs, ys]).astype(np.float64)))
    return float(np.sqrt(ev[1] / max(ev[0], 1e-9)))


def _compact_blobs(mask: np.ndarray, min_area: float) -> np.ndarray:
    """The components of `mask` (opened) of at least `min_area` px that are compact: a weathering
    streak or a crack is long and thin."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(_open(mask).astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    for c in range(1, n):
        if stats[c, cv2.CC_STAT_AREA] >= min_area:
            keep[c] = _elongation(lab == c) <= MAX_CAVITY_ELONGATION
    return keep[lab]


class DetectionEvidence:
    """Evidence from deepinspect's detections (docs/interfaces.md): each pixel takes the mean class
    probabilities of the windows covering it."""

    name = "detections"

    def __init__(
        self,
        path: Path | str,
        camera: str = "cam0",
        thresholds: dict[str, float] | None = None,
        *,
        crack_seg: CrackSegmentation,
        tolerance_ns: int = 1_000_000,
        spall_seg: tuple[float, float, float, float | None, bool] | None = None,
    ):
        from deepinspect.detections import read_detections

        self.path = Path(path)
        frames = [f for f in read_detections(self.path) if f.camera == camera]
        if not frames:
            raise LogError(self.path, f"no detections for camera '{camera}'")
        self.frames = sorted(frames, key=lambda f: f.t_ns)
        self.t_ns = np.array([f.t_ns for f in self.frames], dtype=np.int64)
        self.thresholds = thresholds or {"crack": 0.5, "spalling": 0.5}
        self.crack_seg = crack_seg
        self.tolerance_ns = tolerance_ns
        # (block_windows, k_sigma, min_size, k_sigma_low) of `spall_pixels` and whether the
        # cavities' openings are looked for (`cavity_openings`) (MeasureConfig.spall_seg_*); None: off
        self.spall_seg = spall_seg
        for f in self.frames:
            missing = set(DEFECT_CLASSES) - set(f.classes)
            if missing:
                raise LogError(self.path, f"frame t_ns={f.t_ns}: classes {sorted(missing)} missing")

    def __len__(self) -> int:
        return len(self.frames)

    def frame(self, t_ns: int):
        i = int(np.searchsorted(self.t_ns, t_ns))
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(self.t_ns) and abs(int(self.t_ns[j]) - t_ns) <= self.tolerance_ns:
                best = (
                    j
                    if best is None or abs(int(self.t_ns[j]) - t_ns) < abs(int(self.t_ns[best]) - t_ns)
                    else best
                )
        return None if best is None else self.frames[best]

    def evidence(
        self, t_ns: int, image: np.ndarray, gsd_m_per_px: float | None = None
    ) -> ImageEvidence | None:
        """The view's evidence; `gsd_m_per_px` (the surface's metres per pixel in it) sizes the crack
        pixels' elements (`CrackSegmentation.sizes`)."""
        fr = self.frame(t_ns)
        if fr is None:
            return None
        H, W = image.shape[:2]
        order = [fr.classes.index(c) for c in DEFECT_CLASSES]
        acc = np.zeros((H, W, len(DEFECT_CLASSES)), np.float32)
        n = np.zeros((H, W), np.float32)
        boxes, box_cls = [], []
        crack_region = np.zeros((H, W), bool)
        spall_region = np.zeros((H, W), bool)
        spall_w: list[int] = []
        for w in fr.windows:
            x0, y0, x1, y1 = max(w.x, 0), max(w.y, 0), min(w.x + w.w, W), min(w.y + w.h, H)
            if x1 <= x0 or y1 <= y0:
                continue
            p = np.asarray(w.p, np.float32)[order]
            acc[y0:y1, x0:x1] += p
            n[y0:y1, x0:x1] += 1
            cls = int(np.argmax(p))
            name = DEFECT_CLASSES[cls]
            if cls != 0 and p[cls] >= self.thresholds.get(name, 0.5):
                boxes.append((w.x, w.y, w.w, w.h))
                box_cls.append(cls)
                if cls == CRACK:
                    crack_region[y0:y1, x0:x1] = True
                elif cls == SPALLING:
                    spall_region[y0:y1, x0:x1] = True
                    spall_w.append(w.w)
        with np.errstate(invalid="ignore", divide="ignore"):
            probs = acc / n[..., None]
        mask = crack_pixels(image, crack_region, self.crack_seg, gsd_m_per_px)
        spall = opening = None
        if self.spall_seg is not None:
            *seg, openings = self.spall_seg
            spall = spall_pixels(image, spall_region, float(np.median(spall_w or [0])), *seg)
            if openings:
                opening = cavity_openings(image, spall_region, spall)
        return ImageEvidence(
            probs,
            mask,
            np.asarray(boxes, np.int64).reshape(-1, 4),
            np.asarray(box_cls, np.int64),
            spall,
            spall_region if spall is not None else None,
            opening,
        )


ORACLE_CRACK_ZONE = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (15, 15))  # 7 px around a crack


class OracleEvidence:
    """Ground-truth label images as evidence (simulated logs; a test and benchmark mode): what a
    perfect classifier and segmentation would give."""

    name = "oracle"

    def __init__(self, flight: FlightLog, camera: str = "cam0"):
        if flight.label_stream(camera) is None:
            raise LogError(
                flight.mav0 / ("label" + camera.removeprefix("cam")),
                "oracle evidence needs ground-truth label images (simulated logs only)",
            )
        self.log, self.camera = flight, camera

    def evidence(
        self, t_ns: int, image: np.ndarray, gsd_m_per_px: float | None = None
    ) -> ImageEvidence | None:
        labels = self.log.read_labels(self.camera, t_ns)
        if labels is None:
            return None
        if labels.shape != image.shape[:2]:
            raise LogError(
                self.log.mav0, f"label image at t_ns={t_ns} is {labels.shape}, image {image.shape}"
            )
        lab = np.clip(labels.astype(np.int64), 0, len(DEFECT_CLASSES) - 1)
        # a perfect window classifier calls crack the windows around a crack, not only its pixels
        # (the crack mask below stays the exact line)
        zone = cv2.dilate((lab == CRACK).astype(np.uint8), ORACLE_CRACK_ZONE) > 0
        probs = np.eye(len(DEFECT_CLASSES), dtype=np.float32)[np.where(zone & (lab == 0), CRACK, lab)]
        boxes, cls = [], []
        for c in (CRACK, SPALLING):
            _, _, stats, _ = cv2.connectedComponentsWithStats((lab == c).astype(np.uint8), connectivity=8)
            for s in stats[1:]:
                boxes.append(s[:4])
                cls.append(c)
        return ImageEvidence(
            probs,
            lab == CRACK,
            np.asarray(boxes, np.int64).reshape(-1, 4),
            np.asarray(cls, np.int64),
            lab == SPALLING,
        )
