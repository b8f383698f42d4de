"""Summaries of a stereo calibration: a rich table, a YAML report and PNG plots."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from registration.calibration.stereo_calib import StereoCalibrationResult, ViewRecord


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def _status(view: ViewRecord) -> str:
    if view.used_in_stereo:
        return "used"
    if view.dropped:
        return "dropped (outlier)"
    if view.skipped:
        return "skipped"
    return "mono only"


def summary_tables(result: StereoCalibrationResult):
    """(per-view table, summary table) as rich Tables."""
    from rich.table import Table

    views = Table(title="Calibration views (RMS reprojection error, px)")
    for col in ("pair", "detector L/R", "mono L", "mono R", "stereo L", "stereo R", "status"):
        views.add_column(col)
    for v in result.views:
        det = "/".join(d.method if d is not None else "-" for d in (v.left, v.right))
        views.add_row(
            v.pair.name,
            det,
            _fmt(v.mono_rms_px[0]),
            _fmt(v.mono_rms_px[1]),
            _fmt(v.stereo_rms_px[0]),
            _fmt(v.stereo_rms_px[1]),
            _status(v),
        )

    summary = Table(title="Stereo calibration")
    summary.add_column("quantity")
    summary.add_column("value", justify="right")
    K0, K1 = result.K
    rows = [
        ("views used (stereo)", f"{result.n_stereo_views} of {len(result.views)}"),
        ("RMS left / right (mono), px", f"{result.mono[0].rms_px:.3f} / {result.mono[1].rms_px:.3f}"),
        ("RMS stereo, px", f"{result.rms_px:.3f}"),
        ("epipolar error (sum of both images), px", f"{result.epipolar_error_px:.3f}"),
        (
            "rectified row error mean / max, px",
            f"{result.rectified_row_error_px[0]:.3f} / {result.rectified_row_error_px[1]:.3f}",
        ),
        ("baseline, mm", f"{1e3 * result.baseline_m:.2f}"),
        ("left fu fv cu cv, px", " ".join(f"{v:.1f}" for v in (K0[0, 0], K0[1, 1], K0[0, 2], K0[1, 2]))),
        ("right fu fv cu cv, px", " ".join(f"{v:.1f}" for v in (K1[0, 0], K1[1, 1], K1[0, 2], K1[1, 2]))),
        ("left k1 k2 p1 p2", " ".join(f"{v:.4f}" for v in result.dist[0][:4])),
        ("right k1 k2 p1 p2", " ".join(f"{v:.4f}" for v in result.dist[1][:4])),
    ]
    for name, val in rows:
        summary.add_row(name, val)
    return views, summary


def report_dict(result: StereoCalibrationResult) -> dict:
    """Everything worth keeping about the calibration, as plain YAML-safe values."""
    return {
        "board": {"cols": result.board.cols, "rows": result.board.rows, "square_m": result.board.square_m},
        "image_size": list(result.image_size),
        "rms_stereo_px": result.rms_px,
        "rms_mono_px": [result.mono[0].rms_px, result.mono[1].rms_px],
        "epipolar_error_px": result.epipolar_error_px,
        "rectified_row_error_px": {
            "mean": result.rectified_row_error_px[0],
            "max": result.rectified_row_error_px[1],
        },
        "baseline_m": result.baseline_m,
        "T_cam1_cam0": result.T_cam1_cam0.tolist(),
        "views": [
            {
                "left": str(v.pair.left),
                "right": str(v.pair.right),
                "detector": [d.method if d is not None else None for d in (v.left, v.right)],
                "mono_rms_px": v.mono_rms_px,
                "stereo_rms_px": v.stereo_rms_px,
                "status": _status(v),
                "messages": v.skipped + v.dropped,
            }
            for v in result.views
        ],
        "messages": result.messages,
    }


def write_report(result: StereoCalibrationResult, path: Path | str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(report_dict(result), sort_keys=False, width=110))
    return path


def plot_view_errors(result: StereoCalibrationResult, path: Path | str) -> Path:
    """Bar chart of the per-view RMS errors (mono and stereo, left and right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    names = [v.pair.left.stem for v in result.views]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(names) + 2), 3.5))
    series = [
        ("mono L", [v.mono_rms_px[0] for v in result.views]),
        ("mono R", [v.mono_rms_px[1] for v in result.views]),
        ("stereo L", [v.stereo_rms_px[0] for v in result.views]),
        ("stereo R", [v.stereo_rms_px[1] for v in result.views]),
    ]
    w = 0.2
    for k, (label, vals) in enumerate(series):
        ax.bar(x + (k - 1.5) * w, [np.nan if v is None else v for v in vals], w, label=label)
    for i, v in enumerate(result.views):
        if not v.used_in_stereo:
            ax.annotate(
                "dropped" if v.dropped else "skipped",
                (i, 0),
                rotation=90,
                ha="center",
                va="bottom",
                fontsize=7,
                color="red",
            )
    ax.set_xticks(x, names, rotation=60, fontsize=7)
    ax.set_ylabel("RMS reprojection error (px)")
    ax.set_title(f"stereo RMS {result.rms_px:.3f} px, epipolar {result.epipolar_error_px:.3f} px")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_rectified_pair(result: StereoCalibrationResult, path: Path | str) -> Path | None:
    """The first used pair rectified side by side with horizontal lines (rows should line up)."""
    import cv2

    from flightlog import read_gray
    from registration.stereo import StereoRectifier

    used = [v for v in result.views if v.used_in_stereo]
    if not used:
        return None
    cam0, cam1 = result.camera_calibrations()
    rect = StereoRectifier.from_calibrations(cam0, cam1)
    left, right = rect.rectify(read_gray(used[0].pair.left), read_gray(used[0].pair.right))
    both = cv2.cvtColor(np.hstack([left, right]), cv2.COLOR_GRAY2BGR)
    for y in range(20, both.shape[0], 32):
        cv2.line(both, (0, y), (both.shape[1] - 1, y), (0, 200, 0), 1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), both)
    return path
