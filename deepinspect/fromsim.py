"""Field data from simulated flight logs: every `frame_step`-th camera frame with its ground-truth
label image (mav0/label0: 0 no_defect, 1 crack, 2 spalling) is cut by the paper's rule, like the
paper's field images (its Table II: +11-14 points after tuning with them).

Cuts cover a fixed size on the surface (0.25 m and 0.325 m by default, at the frame's median
ground-truth depth), the sizes the distance-dependent window sees; `k_of_size_m: null` cuts the
paper's fixed 100x100 and 130x130 pixels instead. Frames of one log within `segment_s` seconds show
the same surface, so they form one source (the split keeps them together); different logs are
different sources.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from deepinspect.build import BuildResult, build_subimages
from deepinspect.config import FromSimConfig
from deepinspect.labels import LabelledImage, masks_from_class_ids
from flightlog import FlightLog, LogError


def sim_frames(
    log_dir: Path | str, cfg: FromSimConfig, issues: list[tuple[Path, str]]
) -> Iterator[LabelledImage]:
    """Labelled frames of one log (a frame whose image or label image is unreadable is skipped and listed)."""
    log = FlightLog.open(log_dir)
    labels = log.label_stream(cfg.camera)
    if labels is None:
        raise LogError(log.mav0 / ("label" + cfg.camera.removeprefix("cam")), "this log has no label images")
    cams = log.images(cfg.camera)
    focal_px = log.camera(cfg.camera).intrinsics[0]
    name = Path(log.root).resolve().name
    t0 = int(cams.t_ns[0]) if len(cams) else 0
    for i in range(0, len(cams), cfg.frame_step):
        t = int(cams.t_ns[i])
        j = labels.index_of(t)
        if j is None:
            continue
        try:
            img = cams.read(i)
            ids = log.read_labels(cfg.camera, t)
        except LogError as exc:
            issues.append((exc.path, str(exc)))
            continue
        if ids is None or ids.shape != img.shape[:2]:
            issues.append((labels.path(j), "label image missing or of another size than the frame"))
            continue
        masks = masks_from_class_ids(ids)
        if sum(int(m.sum()) for m in masks.values()) < cfg.min_defect_pixels:
            masks = {}
        segment = (t - t0) // int(cfg.segment_s * 1e9)
        yield LabelledImage(
            cams.path(i),
            f"sim:{name}:{segment:04d}",
            masks,
            image=img,
            k_of_size=_sizes_px(log, cfg, t, focal_px),
        )


def _sizes_px(log: FlightLog, cfg: FromSimConfig, t_ns: int, focal_px: float) -> dict[int, float] | None:
    """Cut sizes in pixels for `k_of_size_m` at the frame's median depth (None: the config's pixel sizes)."""
    if cfg.k_of_size_m is None:
        return None
    depth = log.read_depth_m(cfg.camera, t_ns)
    valid = depth[depth > 0] if depth is not None else np.zeros(0)
    if not len(valid):
        return None
    z = float(np.median(valid))
    out: dict[int, float] = {}
    for size_m, k in cfg.k_of_size_m.items():
        px = round(focal_px * size_m / z)
        if px >= cfg.min_cut_px:
            out[px] = k
    return out or None


def build_from_sim(log_dirs: list[Path], out: Path | str, cfg: FromSimConfig | None = None) -> BuildResult:
    """Sub-images of every log, one manifest."""
    cfg = cfg or FromSimConfig()
    issues: list[tuple[Path, str]] = []

    def items() -> Iterator[LabelledImage]:
        for d in log_dirs:
            yield from sim_frames(d, cfg, issues)

    total = 0
    for d in log_dirs:
        total += int(np.ceil(len(FlightLog.open(d).images(cfg.camera)) / cfg.frame_step))
    result = build_subimages(items(), out, cfg.build, total=total)
    result.skipped = issues + result.skipped
    return result
