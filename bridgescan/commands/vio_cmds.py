"""`bridgescan vio` (stereo MSCKF over a flight log) and `bridgescan eval-traj` (evo APE/RPE)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add this stage's commands to `app`."""
    app.command("vio")(vio_command)
    app.command("eval-traj")(eval_traj_command)


def vio_command(
    logdir: Annotated[Path, typer.Argument(help="flight log folder (EuRoC/ASL layout, holding mav0)")],
    out: Annotated[Path, typer.Option("--out", "-o", help="TUM trajectory to write")] = Path("traj.tum"),
    config: Annotated[
        Path | None, typer.Option(help="VIO options YAML (vio.VioOptions; partial is fine)")
    ] = None,
    no_zupt: Annotated[bool, typer.Option("--no-zupt", help="switch the zero-velocity update off")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar or summary")] = False,
    print_options: Annotated[
        bool, typer.Option("--print-options", help="print the options (YAML) that would be used, and exit")
    ] = False,
) -> None:
    """Estimate the trajectory of LOGDIR with the stereo MSCKF.

    Writes OUT (TUM, image timestamps), OUT's stem + `.vio.npz` (per-frame pose and
    relative-motion covariances, velocities, biases, flags; see vio/result.py) and
    `.timings.csv`. Warnings about the input are printed with their timestamps."""
    from threadpoolctl import threadpool_limits

    import vio
    from flightlog import FlightLog, LogError

    try:
        options = vio.VioOptions.from_yaml(config) if config else vio.VioOptions()
        if no_zupt:
            options.zupt.enabled = False
        if print_options:
            import yaml

            typer.echo(yaml.safe_dump(options.model_dump(), sort_keys=False))
            return
        log = FlightLog.open(logdir)
        with threadpool_limits(limits=1, user_api="blas"):
            result = vio.run(log, options, progress=not quiet)
    except (LogError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    if not result.estimates:
        typer.echo(f"error: {logdir}: the VIO produced no estimate (could not initialise)", err=True)
        raise typer.Exit(1)
    paths = result.write(out)
    if quiet:
        return
    from rich.console import Console

    con = Console()
    t = result.timing_summary()
    con.print(
        f"[bold]{len(result)}[/] estimates from {result.frames_in} stereo frames "
        f"({result.duration_s:.1f} s); {sum(e.still for e in result.estimates)} still, "
        f"{result.warnings.count_kind('filter_reset')} resets"
    )
    con.print(
        f"ms/frame: io {t['io_ms']:.1f}, front end {t['frontend_ms']:.1f}, propagation "
        f"{t['propagation_ms']:.1f}, update {t['update_ms']:.1f}, total {t['total_ms']:.1f}; "
        f"real-time factor {t['realtime_factor']:.2f}"
    )
    if result.warnings:
        kinds: dict[str, int] = {}
        for w in result.warnings:
            kinds[w.kind] = kinds.get(w.kind, 0) + 1
        con.print("warnings: " + ", ".join(f"{k} x{n}" for k, n in sorted(kinds.items())))
    for name, p in paths.items():
        con.print(f"{name}: {p}")


def eval_traj_command(
    estimate: Annotated[Path, typer.Argument(help="estimated trajectory (TUM)")],
    groundtruth: Annotated[Path, typer.Argument(help="ground truth: a TUM file or a flight log folder")],
    as_json: Annotated[bool, typer.Option("--json", help="print the errors as JSON")] = False,
    rpe_delta: Annotated[float, typer.Option(help="RPE pose distance")] = 1.0,
    rpe_unit: Annotated[str, typer.Option(help="unit of --rpe-delta: m, s or frames")] = "m",
    max_diff_s: Annotated[float, typer.Option(help="largest time difference of associated poses")] = 0.01,
    no_align: Annotated[bool, typer.Option("--no-align", help="APE without SE(3) alignment")] = False,
) -> None:
    """APE (after SE(3) Umeyama alignment) and RPE of ESTIMATE against GROUNDTRUTH, with evo."""
    import vio
    from flightlog import FlightLog, LogError, read_tum

    try:
        est = read_tum(estimate)
        gt = (
            FlightLog.open(groundtruth).groundtruth.trajectory
            if groundtruth.is_dir()
            else read_tum(groundtruth)
        )
        errors = vio.evaluate_trajectory(
            est, gt, rpe_delta=rpe_delta, rpe_unit=rpe_unit, max_time_diff_s=max_diff_s, align=not no_align
        )
    except (LogError, ValueError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    if as_json:
        typer.echo(json.dumps(errors.to_dict(), indent=2))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{estimate.name} vs {groundtruth.name}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    d = errors.to_dict()
    rows = [
        ("APE RMSE", f"{d['ape_rmse_m']:.4f} m ({d['ape_rmse_pct']:.3f} % of {d['distance_m']:.1f} m)"),
        (
            "APE mean / median / max",
            f"{d['ape_mean_m']:.4f} / {d['ape_median_m']:.4f} / {d['ape_max_m']:.4f} m",
        ),
        (f"RPE trans. RMSE (per {d['rpe_delta']:g} {d['rpe_unit']})", f"{d['rpe_trans_rmse_m']:.4f} m"),
        (f"RPE rot. RMSE (per {d['rpe_delta']:g} {d['rpe_unit']})", f"{d['rpe_rot_rmse_deg']:.3f} deg"),
        ("matched poses / duration", f"{d['matched_poses']} / {d['duration_s']:.1f} s"),
    ]
    for k, v in rows:
        table.add_row(k, v)
    Console().print(table)
