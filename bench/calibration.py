"""Benchmark: bridgescan's stereo calibration against OpenCV's stereo_calib sample procedure
on the same real images (OpenCV's sample set, 9x6, 25 mm), in the same run.

    python bench/calibration.py [FOLDER]

Prints RMS reprojection error, epipolar error (the sample's own check), rectified row error
and wall time for the sample's procedure (the baseline) and for bridgescan with each detector.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

# bench/registration.py would shadow the registration package when run as `python bench/...`.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from registration.calibration import (  # noqa: E402
    CalibrationConfig,
    Chessboard,
    DetectionConfig,
    StereoCalibrator,
    expand_glob,
    opencv_sample_calibration,
    pair_images,
)

DEFAULT = Path(__file__).resolve().parents[2] / "shared" / "data" / "opencv_stereo_chessboard"


def main(folder: Path) -> int:
    console = Console(width=170)
    if not folder.is_dir():
        console.print(f"[yellow]{folder} not found; nothing to benchmark")
        return 0
    board = Chessboard(9, 6, 0.025)
    pairs, _ = pair_images(expand_glob(folder / "left*.jpg"), expand_glob(folder / "right*.jpg"))
    rows = []
    t0 = time.perf_counter()
    sample = opencv_sample_calibration(pairs, board)
    t_sample = time.perf_counter() - t0
    rows.append(
        (
            "OpenCV stereo_calib (baseline)",
            sample.n_pairs,
            sample.rms_px,
            None,
            sample.epipolar_error_px,
            sample.rectified_row_error_px,
            1e3 * float((sample.t_cam1_cam0_m**2).sum() ** 0.5),
            t_sample,
        )
    )
    for method in ("classic", "sb", "auto"):
        cfg = CalibrationConfig(detection=DetectionConfig(method=method))
        t0 = time.perf_counter()
        res = StereoCalibrator(board, cfg).calibrate(pairs)
        dt = time.perf_counter() - t0
        rows.append(
            (
                f"bridgescan, detector {method}",
                res.n_stereo_views,
                res.rms_px,
                (res.mono[0].rms_px, res.mono[1].rms_px),
                res.epipolar_error_px,
                res.rectified_row_error_px,
                1e3 * res.baseline_m,
                dt,
            )
        )

    table = Table(title=f"Stereo calibration on {len(pairs)} real pairs ({folder.name})")
    for col in (
        "procedure",
        "pairs used",
        "RMS stereo px",
        "x baseline",
        "RMS mono L/R px",
        "epipolar px",
        "x baseline",
        "rect. rows mean/max px",
        "baseline mm",
        "time s",
    ):
        table.add_column(col, justify="right")
    for name, n, rms, mono, epi, rect, base_mm, dt in rows:
        table.add_row(
            name,
            str(n),
            f"{rms:.3f}",
            f"{rms / sample.rms_px:.2f}",
            "-" if mono is None else f"{mono[0]:.3f}/{mono[1]:.3f}",
            f"{epi:.3f}",
            f"{epi / sample.epipolar_error_px:.2f}",
            f"{rect[0]:.3f}/{rect[1]:.3f}",
            f"{base_mm:.2f}",
            f"{dt:.2f}",
        )
    console.print(table)
    console.print(
        "The sample fits the rational model (k1, k2, k6) with equal focal lengths; bridgescan fits "
        "radial-tangential (k1, k2, p1, p2) per camera, the model EuRoC sensor.yaml can hold. "
        "Times are on a shared machine: compare the ratios within one run."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT))
