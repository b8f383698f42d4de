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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deepinspect.build import BuildResult, build_subimages
from deepinspect.config import FromSimConfig
from deepinspect.labels import LabelledImage, masks_from_class_ids
from flightlog import FlightLog, LogError


@dataclass
class SimFrame:
    """One labelled frame of a simulated log."""

    index: int  # in the camera stream
    t_ns: int
    image_path: Path
    image: np.ndarray
    ids: np.ndarray  # (H, W) class ids (0 no_defect, 1 crack, 2 spalling)
    source: str  # sim:<log>:<segment>: frames within `segment_s` show the same surface


def labelled_frames(
    log: FlightLog, camera: str, frame_step: int, segment_s: float, issues: list[tuple[Path, str]]
) -> Iterator[SimFrame]:
    """Every `frame_step`-th frame of `log` that has a label image (an unreadable image or label
    image, or one of another size than the frame, is skipped and listed in `issues`)."""
    labels = log.label_stream(camera)
    if labels is None:
        raise LogError(log.mav0 / ("label" + camera.removeprefix("cam")), "this log has no label images")
    cams = log.images(camera)
    name = Path(log.root).resolve().name
    t0 = int(cams.t_ns[0]) if len(cams) else 0
    for i in range(0, len(cams), frame_step):
        t = int(cams.t_ns[i])
        j = labels.index_of(t)
        if j is None:
            continue
        try:
            img = cams.read(i)
            ids = log.read_labels(camera, t)
        except LogError as exc:
            issues.append((exc.path, str(exc)))
            continue
        if ids is None or ids.shape != img.shape[:2]:
            issues.append((labels.path(j), "label image missing or of another size than the frame"))
            continue
        segment = (t - t0) // int(segment_s * 1e9)
        yield SimFrame(i, t, cams.path(i), img, ids, f"sim:{name}:{segment:04d}")


def sim_frames(
    log_dir: Path | str, cfg: FromSimConfig, issues: list[tuple[Path, str]]
) -> Iterator[LabelledImage]:
    """Labelled frames of one log (a frame whose image or label image is unreadable is skipped and listed)."""
    log = FlightLog.open(log_dir)
    focal_px = log.camera(cfg.camera).intrinsics[0]
    for f in labelled_frames(log, cfg.camera, cfg.frame_step, cfg.segment_s, issues):
        masks = masks_from_class_ids(f.ids)
        if sum(int(m.sum()) for m in masks.values()) < cfg.min_defect_pixels:
            masks = {}
        yield LabelledImage(
            f.image_path, f.source, masks, image=f.image, k_of_size=_sizes_px(log, cfg, f.t_ns, focal_px)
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
