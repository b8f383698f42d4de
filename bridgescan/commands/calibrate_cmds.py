"""`bridgescan calibrate ...`: stereo calibration from chessboards and the learned depth-error model."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

calibrate_app = typer.Typer(
    help="Calibrate the stereo camera and learn its depth error.", no_args_is_help=True
)


def _fail(message: str) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code=1)


@calibrate_app.command("stereo")
def stereo(
    left_glob: Annotated[str, typer.Argument(help="left images, a quoted glob such as 'calib/left*.jpg'")],
    right_glob: Annotated[str, typer.Argument(help="right images, a quoted glob such as 'calib/right*.jpg'")],
    board: Annotated[str, typer.Option(help="inner corners, COLSxROWS")] = "9x6",
    square: Annotated[float, typer.Option(help="square side in metres")] = 0.025,
    out: Annotated[Path, typer.Option(help="output folder: cam0/, cam1/ sensor.yaml, report, plots")] = Path(
        "calibration"
    ),
    config: Annotated[Path | None, typer.Option(help="CalibrationConfig YAML")] = None,
    detector: Annotated[str | None, typer.Option(help="auto | sb | classic (overrides the config)")] = None,
    body_from: Annotated[
        Path | None, typer.Option(help="a cam0 sensor.yaml whose T_BS (IMU-camera extrinsic) is kept")
    ] = None,
    compare_sample: Annotated[bool, typer.Option(help="also run OpenCV's stereo_calib procedure")] = False,
) -> None:
    """Calibrate a stereo pair from chessboard image pairs and write EuRoC sensor.yaml files."""
    from rich.console import Console
    from rich.progress import Progress

    from flightlog import CameraCalibration, LogError
    from registration.calibration import (
        CalibrationConfig,
        CalibrationError,
        Chessboard,
        StereoCalibrator,
        expand_glob,
        opencv_sample_calibration,
        pair_images,
        write_sensor_yamls,
    )
    from registration.calibration.report import (
        plot_rectified_pair,
        plot_view_errors,
        summary_tables,
        write_report,
    )

    console = Console()
    try:
        cfg = CalibrationConfig.from_yaml(config) if config else CalibrationConfig()
        if detector:
            data = cfg.model_dump()
            data["detection"]["method"] = detector
            cfg = CalibrationConfig.model_validate(data)
        target = Chessboard.parse(board, square)
    except ValueError as exc:  # pydantic's ValidationError is a ValueError
        _fail(str(exc))
    T_body_cam0 = None
    if body_from is not None:
        try:
            T_body_cam0 = CameraCalibration.from_yaml(body_from).T_body_cam
        except LogError as exc:
            _fail(str(exc))
    left, right = expand_glob(left_glob), expand_glob(right_glob)
    if not left or not right:
        _fail(f"no images match {left_glob!r} ({len(left)}) / {right_glob!r} ({len(right)})")
    try:
        pairs, unpaired = pair_images(left, right)
    except ValueError as exc:
        _fail(str(exc))
    for msg in unpaired:
        console.print(f"[yellow]{msg}")

    calibrator = StereoCalibrator(target, cfg)
    with Progress(console=console, transient=True) as progress:
        task = progress.add_task("detecting chessboards", total=len(pairs))
        views = calibrator.detect(pairs, progress=lambda: progress.advance(task))
    for view in views:
        for msg in view.skipped:
            console.print(f"[yellow]{msg}")
    try:
        result = calibrator.calibrate_views(views)
    except CalibrationError as exc:
        _fail(str(exc))
    for msg in result.messages:
        if "dropped" in msg:
            console.print(f"[yellow]{msg}")

    for table in summary_tables(result):
        console.print(table)
    paths = write_sensor_yamls(result, out, T_body_cam0, cfg.rate_hz)
    write_report(result, out / "calibration_report.yaml")
    plot_view_errors(result, out / "view_errors.png")
    plot_rectified_pair(result, out / "rectified_check.png")
    if compare_sample:
        try:
            sample = opencv_sample_calibration(pairs, target)
        except ValueError as exc:
            console.print(f"[yellow]OpenCV sample procedure failed: {exc}")
        else:
            console.print(
                f"OpenCV stereo_calib procedure: {sample.n_pairs} pairs, RMS {sample.rms_px:.3f} px, "
                f"epipolar {sample.epipolar_error_px:.3f} px; bridgescan: RMS {result.rms_px:.3f} px, "
                f"epipolar {result.epipolar_error_px:.3f} px"
            )
    console.print(f"wrote {paths[0]}, {paths[1]} and the report in {out}")


def register(app: typer.Typer) -> None:
    """Add this stage's commands to `app`."""
    app.add_typer(calibrate_app, name="calibrate")
