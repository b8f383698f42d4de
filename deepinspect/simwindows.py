"""Field data as the detector sees it: the dense pass's own windows on simulated logs.

`dataset from-sim` cuts random sub-images by the paper's rule, which gives few and easy negatives:
a model tuned on them flagged ~80% of the plain-concrete windows of a held-out simulated world.
Here every window of every `frame_step`-th frame is taken exactly as `Detector.detect` crops it
(the frame rescaled per depth band so a window covers `window_m` on the surface,
`deepinspect.detect.scaled_parts`), labelled by the rule on its frame box against the ground-truth
label image (`frame_eval.window_truth`; windows the rule drops are left out), and a random
`negative_fraction` of the no_defect windows (sky, ground, shadowed and over-exposed concrete
included) is kept with every defect window. Frames of one log within `segment_s` form one source.

Hard negatives (`hard_negative_model`): a model runs the dense pass on the same frame, and the
no_defect windows it calls crack or spalling with at least `hard_negative_min_p` are kept as well
(note `...:hard` in the manifest), so that fine-tuning sees what the model still confuses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deepinspect.build import BuildResult
from deepinspect.config import SimWindowsConfig
from deepinspect.detect import scaled_parts
from deepinspect.frame_eval import window_truth
from deepinspect.fromsim import labelled_frames
from deepinspect.manifest import Manifest, Sample
from deepinspect.progress import track
from deepinspect.scale import fill_depth
from flightlog import DEFECT_CLASSES, FlightLog


def _frame_windows(
    image: np.ndarray, depth_m: np.ndarray | None, focal_px: float, cfg: SimWindowsConfig
) -> tuple[list[np.ndarray], np.ndarray]:
    """Net-sized crops of the rescaled frame and their frame boxes (x, y, w, h)."""
    net, step = cfg.window_px, cfg.stride_px
    depth = fill_depth(depth_m, image.shape[:2], cfg.detect.standoff_m)
    crops, boxes = [], []
    for part in scaled_parts(image, depth, focal_px, net, cfg.detect):
        h, w = part.image.shape[:2]
        for y0 in range(0, h - net + 1, step):
            for x0 in range(0, w - net + 1, step):
                box = part.window_box(x0, y0, net)
                if box is not None:
                    crops.append(part.image[y0 : y0 + net, x0 : x0 + net])
                    boxes.append(box)
    return crops, np.array(boxes, dtype=np.int64).reshape(-1, 4)


def _at_scale(
    image: np.ndarray, ids: np.ndarray, depth_m: np.ndarray | None, scale: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The frame, its label image and depth as a camera of `scale` times the resolution sees them
    (a thin crack darkens the whole coarser pixel it crosses, so that pixel is labelled crack)."""
    import cv2

    if scale == 1.0:
        return image, ids, depth_m
    H, W = ids.shape
    size = (max(1, round(W * scale)), max(1, round(H * scale)))
    img = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    lab = np.zeros((size[1], size[0]), ids.dtype)
    for c in range(1, len(DEFECT_CLASSES)):  # a pixel holding any of a defect is that defect (spalling wins)
        lab[cv2.resize((ids == c).astype(np.uint8), size, interpolation=cv2.INTER_AREA) > 0] = c
    dep = None if depth_m is None else cv2.resize(depth_m, size, interpolation=cv2.INTER_NEAREST)
    return img, lab, dep


def _defect_scores(detector, image, depth_m, focal_px: float, boxes: np.ndarray) -> np.ndarray:
    """The model's highest defect-class probability of each frame box (the dense pass's windows)."""
    frame = detector.detect(image, 0, focal_px, depth_m)
    no_defect = list(frame.classes).index("no_defect")
    by_box = {}
    for b, p in zip(frame.boxes(), frame.probs(), strict=True):
        by_box[tuple(int(v) for v in b)] = float(np.delete(p, no_defect).max())
    try:
        return np.array([by_box[tuple(int(v) for v in b)] for b in boxes])
    except KeyError as exc:
        raise ValueError(
            f"hard negatives: the model's windows differ from the set's (window {detector.dense.window_px} "
            f"px, stride {detector.dense.stride_px} px): no score for box {exc.args[0]}"
        ) from None


def build_window_set(
    log_dirs: list[Path], out: Path | str, cfg: SimWindowsConfig | None = None
) -> BuildResult:
    """Window crops of every log under out/<class>/, and their manifest (not yet written)."""
    import cv2

    cfg = cfg or SimWindowsConfig()
    out = Path(out)
    rng = np.random.default_rng(cfg.seed)
    result = BuildResult(Manifest())
    tally = {"windows": 0, "positive": 0, "negative_kept": 0, "dropped_by_rule": 0, "hard_negative_kept": 0}
    scorer = None
    if cfg.hard_negative_model is not None:
        from deepinspect.detect import Detector

        scorer = Detector(cfg.hard_negative_model, cfg.detect)
    for d in log_dirs:
        log = FlightLog.open(d)
        focal_px = log.camera(cfg.camera).intrinsics[0]
        name = Path(log.root).resolve().name
        frames = labelled_frames(log, cfg.camera, cfg.frame_step, cfg.segment_s, result.skipped)
        total = int(np.ceil(len(log.images(cfg.camera)) / cfg.frame_step))
        for f in track(frames, f"windows {name}", total=total):
            depth_m = log.read_depth_m(cfg.camera, f.t_ns)
            for scale in cfg.frame_scales:
                img_s, ids_s, depth_s = _at_scale(f.image, f.ids, depth_m, scale)
                crops, boxes = _frame_windows(img_s, depth_s, focal_px * scale, cfg)
                truth = window_truth(ids_s, boxes, cfg.rule_k)
                negative = truth == 0
                keep = (truth > 0) | (negative & (rng.random(len(truth)) < cfg.negative_fraction))
                hard = np.zeros(len(truth), bool)
                if scorer is not None and negative.any():
                    score = _defect_scores(scorer, img_s, depth_s, focal_px * scale, boxes)
                    hard = negative & ~keep & (score >= cfg.hard_negative_min_p)
                    hard &= rng.random(len(truth)) < cfg.hard_negative_fraction
                    keep |= hard
                tally["windows"] += len(truth)
                tally["positive"] += int((truth > 0).sum())
                tally["negative_kept"] += int((negative & keep & ~hard).sum())
                tally["hard_negative_kept"] += int(hard.sum())
                tally["dropped_by_rule"] += int((truth < 0).sum())
                for k in np.flatnonzero(keep):
                    label = DEFECT_CLASSES[int(truth[k])]
                    x, y, w = (int(v) for v in boxes[k][:3])
                    path = out / label / f"{name}_{f.t_ns}_s{scale:g}_{x}_{y}_{w}.png"
                    path.parent.mkdir(parents=True, exist_ok=True)
                    crop = crops[k] if crops[k].ndim == 2 else cv2.cvtColor(crops[k], cv2.COLOR_RGB2BGR)
                    if not cv2.imwrite(str(path), crop):
                        raise OSError(f"{path}: could not write window")
                    result.manifest.samples.append(
                        Sample(
                            path.resolve(),
                            label,
                            f.source,
                            cfg.window_px,
                            cfg.window_px,
                            "",
                            f"window{w}@{scale:g}" + (":hard" if hard[k] else ""),
                        )
                    )
    result.counts = tally
    return result
