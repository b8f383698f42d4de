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


def sim_target_frames(
    n_frames: int = 30,
    seed: int = 0,
    scale: float = 0.5,
    distance_m: tuple[float, float] = (1.5, 4.0),
    incidence_deg: tuple[float, float] = (0.0, 50.0),
    progress=None,
):
    """Calibration frames rendered by sim/sensors: the head in front of the bridge's pier faces (flat
    concrete) at Latin-hypercube samples of distance, incidence and position on the face, with the
    simulator's auto-exposure adapting from frame to frame. Returns registration DepthFrames with the
    simulator's ground-truth depth. (registration/ must not import sim/, so this lives here.)"""
    import numpy as np
    from scipy.spatial.transform import Rotation
    from scipy.stats import qmc

    from registration.depth_error import DepthFrame
    from sim.sensors import StereoConfig, StereoRenderer
    from sim.world import BridgeWorld, WorldConfig

    world = BridgeWorld(WorldConfig.for_seed(seed))
    renderer = StereoRenderer(world, StereoConfig().scaled(scale), seed=seed)
    cam0, cam1 = renderer.calibrations["cam0"], renderer.calibrations["cam1"]
    faces = [f for f in world.faces if f.kind == "pier" and min(f.size_u_m, f.size_v_m) >= 2.0]
    if not faces:
        raise ValueError("the simulated world has no pier face of 2 m or more to calibrate on")
    samples = qmc.LatinHypercube(d=5, seed=seed).random(4 * n_frames)
    rng = np.random.default_rng(seed)
    frames = []
    try:
        for k, (a, b, c, d, e) in enumerate(samples):
            if len(frames) == n_frames:
                break
            face = faces[k % len(faces)]
            dist = distance_m[0] + a * (distance_m[1] - distance_m[0])
            inc = np.deg2rad(incidence_deg[0] + b * (incidence_deg[1] - incidence_deg[0]))
            azimuth = 2 * np.pi * c  # direction of the tilt: horizontal (yaw) and vertical (pitch) parts
            target = face.to_world(
                np.array(0.5 + d * (face.size_u_m - 1.0)), np.array(1.0 + e * (face.size_v_m - 2.0))
            )
            yaw0 = np.arctan2(-face.normal[1], -face.normal[0])
            yaw, pitch = yaw0 + inc * np.cos(azimuth), inc * np.sin(azimuth)
            R = Rotation.from_euler("ZY", [yaw, -pitch]).as_matrix()  # head x forward, earth-level
            p_head = target - dist * R[:, 0]
            if p_head[2] < 0.5 or any(el.contains(p_head, 0.4)[0] for el in world.elements):
                continue
            T_world_head = np.eye(4)
            T_world_head[:3, :3], T_world_head[:3, 3] = R, p_head
            views = renderer.render(T_world_head)
            depth = views["cam0"].depth_m
            if np.mean(depth > 0) < 0.5:
                continue
            frames.append(
                DepthFrame(
                    f"sim{seed}:{len(frames):03d}",
                    views["cam0"].image,
                    views["cam1"].image,
                    depth,
                    cam0,
                    cam1,
                    truth={
                        "distance_m": float(dist),
                        "incidence_deg": float(np.rad2deg(inc)),
                        "face": face.name,
                    },
                )
            )
            if progress is not None:
                progress()
    finally:
        renderer.close()
    rng.shuffle(frames)
    return frames


def register(app: typer.Typer) -> None:
    """Add this stage's commands to `app`."""
    app.add_typer(calibrate_app, name="calibrate")


@calibrate_app.command("depth-error")
def depth_error(
    out: Annotated[Path, typer.Option(help="output folder: model, Table-1 report, plots")] = Path(
        "depth_error"
    ),
    log: Annotated[
        list[Path] | None,
        typer.Option(help="flight log(s) with ground-truth depth (repeatable); default: synthetic"),
    ] = None,
    every_nth: Annotated[int, typer.Option(help="use every n-th stereo frame of the logs")] = 5,
    frames: Annotated[int, typer.Option(help="calibration frames to render (when no --log)")] = 40,
    sim: Annotated[
        bool, typer.Option(help="render the frames with sim/sensors (pier faces) instead")
    ] = False,
    scale: Annotated[float, typer.Option(help="synthetic image scale (1 = 752x480)")] = 1.0,
    seed: Annotated[int, typer.Option(help="seed of the synthetic sweep")] = 0,
    config: Annotated[Path | None, typer.Option(help="DepthErrorConfig YAML")] = None,
    recess: Annotated[bool, typer.Option(help="measure synthetic recesses raw vs corrected")] = True,
) -> None:
    """Learn the stereo depth error from frames with ground truth, compare models (Table 1) and
    save the chosen model (depth_error_model.joblib)."""
    import numpy as np
    from rich.console import Console
    from rich.progress import Progress

    from flightlog import LogError
    from registration.depth_error import (
        DepthErrorConfig,
        DepthErrorModel,
        FlatTargetSweep,
        RigConfig,
        TargetPose,
        build_dataset,
        flat_target_frames,
        frames_from_log,
        recess_trials,
        run_study,
    )
    from registration.depth_error.report import (
        importance_table,
        plot_study,
        recess_table,
        study_table,
        write_results,
    )
    from registration.depth_error.study import fit_model, holdout_split

    console = Console()
    try:
        cfg = DepthErrorConfig.from_yaml(config) if config else DepthErrorConfig()
    except ValueError as exc:
        _fail(str(exc))
    sweep = FlatTargetSweep(n_frames=frames, seed=seed, rig=RigConfig(scale=scale))
    with Progress(console=console) as progress:
        if log:
            task = progress.add_task("measuring log frames", total=None)
            try:
                source = [f for p in log for f in frames_from_log(p, every_nth=every_nth)]
            except LogError as exc:
                _fail(str(exc))
        elif sim:
            task = progress.add_task("rendering simulator frames", total=frames)
            source = sim_target_frames(frames, seed, scale, progress=lambda: progress.advance(task))
            task = progress.add_task("measuring frames", total=len(source))
        else:
            task = progress.add_task("rendering calibration frames", total=frames)
            source = flat_target_frames(sweep, progress=lambda: progress.advance(task))
            task = progress.add_task("measuring frames", total=len(source))
        try:
            ds = build_dataset(source, cfg, progress=lambda: progress.advance(task))
        except ValueError as exc:
            _fail(str(exc))
        del source
        task = progress.add_task("comparing models", total=None)
        try:
            result = run_study(ds, cfg, progress=lambda msg: progress.update(task, description=msg))
        except ValueError as exc:
            _fail(str(exc))
        progress.update(task, description="fitting the chosen model on all frames")
        chosen = result.chosen
        base = chosen.name.removesuffix("_selected")
        model = DepthErrorModel.fit(
            ds,
            base,
            chosen.features,
            cfg,
            info={"holdout_mae_m": chosen.holdout_mae_m, "cv_mae_m": chosen.cv_mean_m, "label": chosen.label},
        )
        train, test = holdout_split(ds, cfg.study.holdout_test_fraction, cfg.study.seed)
        held = fit_model(ds, train, base, chosen.features, cfg)
        corrected_test = ds.corrected_depth_m(
            held.predict(ds.columns(chosen.features)[test]), cfg.model.target, test
        )
        trials = []
        if recess and not log and not sim:
            poses = [
                TargetPose(d, np.deg2rad(a), 0.3 * i)
                for i, (d, a) in enumerate([(1.5, 10), (2.0, 25), (2.5, 5), (3.0, 35), (3.5, 15), (4.0, 30)])
            ]
            task = progress.add_task("measuring recesses", total=len(poses))
            trials = recess_trials(model, sweep, poses, progress=lambda: progress.advance(task))

    console.print(study_table(result))
    if result.importance:
        console.print(importance_table(result))
    if trials:
        console.print(recess_table(trials))
    model_path = model.save(out / "depth_error_model.joblib")
    ds.save(out / "depth_error_dataset.npz")
    write_results(result, out, trials)
    plot_study(result, ds.subset(test), corrected_test, out / "depth_error_study.png")
    console.print(f"chosen: {chosen.label}; model saved to {model_path}")
