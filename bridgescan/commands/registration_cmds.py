"""`bridgescan register`, `bridgescan review`, `bridgescan report`: defects onto the 3D map,
the Rerun review and the HTML report. Heavy imports stay inside the commands."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add this stage's commands to `app`."""
    app.command("register")(register_cmd)
    app.command("review")(review_cmd)
    app.command("report")(report_cmd)


def register_cmd(
    logdir: Annotated[Path, typer.Argument(help="flight log folder (EuRoC/ASL, with mav0)")],
    traj: Annotated[Path, typer.Option("--traj", help="optimised trajectory (TUM) of the body/IMU frame")],
    detections: Annotated[
        str,
        typer.Option(
            "--detections", help="detections.jsonl, or 'oracle' (simulated logs: ground-truth labels)"
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="output folder")],
    config: Annotated[Path | None, typer.Option("--config", help="registration settings (YAML)")] = None,
    depth: Annotated[str | None, typer.Option("--depth", help="depth source: stereo | groundtruth")] = None,
    align: Annotated[
        str | None,
        typer.Option(
            "--align",
            help="world frame: auto (telemetry if the log has it, else the trajectory's frame) | "
            "telemetry (required) | trajectory (TRAJ is already in world ENU)",
        ),
    ] = None,
    no_review: Annotated[bool, typer.Option("--no-review", help="skip the Rerun recording")] = False,
    no_report: Annotated[bool, typer.Option("--no-report", help="skip the HTML report")] = False,
) -> None:
    """Fuse the map, register and measure the defects; write map.ply, defects.geojson, defects.csv,
    registration.json, inspection.rrd and report.html into OUT."""
    from rich.console import Console
    from rich.table import Table

    from flightlog import LogError
    from registration import RegistrationConfig, register, write_outputs

    console = Console()
    try:
        cfg = RegistrationConfig.from_yaml(config) if config else RegistrationConfig()
        if depth:
            cfg.depth.source = depth  # type: ignore[assignment]
        if align:
            cfg.align.mode = align  # type: ignore[assignment]
        cfg = RegistrationConfig.model_validate(cfg.model_dump())
        result = register(logdir, traj, detections, cfg, progress=True)
        files = write_outputs(out, result, {"trajectory": str(traj.resolve())})
    except (LogError, ValueError) as exc:
        console.print(f"[red]error:[/red] {exc}")
        raise typer.Exit(2) from exc
    if not no_review:
        from bridgescan.review import load_outputs, write_recording

        files["review"] = write_recording(load_outputs(out))
    if not no_report:
        from bridgescan.report import write_report
        from bridgescan.review import load_outputs

        files["report"] = write_report(load_outputs(out))
    table = Table(title=f"{len(result.defects)} defects")
    for col in ("id", "class", "area cm²", "depth mm", "length m", "width mm", "views", "coverage"):
        table.add_column(col)
    for d in result.defects:
        table.add_row(
            d.id,
            d.kind,
            f"{d.area_m2 * 1e4:.1f}",
            "" if d.max_depth_m is None else f"{d.max_depth_m * 1e3:.1f}",
            "" if d.length_m is None else f"{d.length_m:.2f}",
            "" if d.max_width_m is None else f"{d.max_width_m * 1e3:.1f}",
            str(d.views),
            "[yellow]at its edge: lower bounds[/yellow]" if d.at_coverage_edge else "whole",
        )
    console.print(table)
    a = result.alignment
    if a is not None:
        sig = "" if a.sigma_yaw_rad is None else f", yaw sigma {a.sigma_yaw_rad * 57.2958:.2f} deg"
        console.print(f"world frame: {a.source}{sig}; {a.note}")
    for k, p in files.items():
        console.print(f"{k}: {p}")


def review_cmd(
    out: Annotated[Path, typer.Argument(help="output folder of `bridgescan register`")],
    web: Annotated[
        bool, typer.Option("--web", help="serve the web viewer locally, not a native window")
    ] = False,
    port: Annotated[int, typer.Option("--port", help="web viewer port")] = 9090,
    rebuild: Annotated[
        bool, typer.Option("--rebuild", help="write inspection.rrd again from the outputs")
    ] = False,
) -> None:
    """Open OUT/inspection.rrd in the Rerun viewer (headless: prints how to open it instead)."""
    import os
    import shutil
    import subprocess
    import sys

    from rich.console import Console

    from bridgescan.review import load_outputs, write_recording

    console = Console()
    rrd = out / "inspection.rrd"
    if rebuild or not rrd.is_file():
        rrd = write_recording(load_outputs(out))
    headless = (
        not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) and sys.platform == "linux"
    )
    if web:
        cmd = [sys.executable, "-m", "rerun", "--web-viewer", "--web-viewer-port", str(port), str(rrd)]
        console.print(f"serving the web viewer on http://localhost:{port} (Ctrl-C stops it)")
        raise typer.Exit(subprocess.call(cmd))
    if headless or (not sys.stdin.isatty() and not shutil.which("rerun")):
        console.print(
            f"no display: open {rrd} with `rerun {rrd}` on a desktop, "
            f"or run `bridgescan review {out} --web` to serve the web viewer"
        )
        return
    raise typer.Exit(subprocess.call([sys.executable, "-m", "rerun", str(rrd)]))


def report_cmd(out: Annotated[Path, typer.Argument(help="output folder of `bridgescan register`")]) -> None:
    """Write OUT/report.html from the registration outputs."""
    from bridgescan.report import write_report
    from bridgescan.review import load_outputs

    typer.echo(write_report(load_outputs(out)))
