"""`bridgescan process` (every perception stage on a flight log, resumable) and `bridgescan config`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

config_app = typer.Typer(help="The pipeline configuration (one YAML for every stage).", no_args_is_help=True)

# options shared by `process` and `demo`
ConfigOption = Annotated[Path | None, typer.Option(help="pipeline YAML (see `bridgescan config show`)")]
ModelOption = Annotated[
    Path | None, typer.Option(help="classifier model file (default: the compact model shipped)")
]
ForceOption = Annotated[
    list[str] | None, typer.Option(help="rerun this stage even if its inputs are unchanged (repeatable)")
]


def load_config_or_exit(console, config: Path | None, model: Path | None):
    """The pipeline configuration from CONFIG (defaults without it), with MODEL over its `model`;
    a bad file is printed and ends the command with exit code 2."""
    from bridgescan.pipeline.config import PipelineConfig

    try:
        cfg = PipelineConfig.from_yaml(config)
    except ValueError as exc:
        console.print(f"[red]error:[/red] {exc}")
        raise typer.Exit(2) from exc
    if model is not None:
        cfg.model = model
    return cfg


def register(app: typer.Typer) -> None:
    """Add this stage's commands to `app`."""
    app.command("process")(process_cmd)
    app.add_typer(config_app, name="config")


def process_cmd(
    logdir: Annotated[
        Path, typer.Argument(help="flight log folder (EuRoC/ASL layout: ours or a real dataset)")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="output folder")],
    config: ConfigOption = None,
    model: ModelOption = None,
    force: ForceOption = None,
) -> None:
    """Run VIO, loop closure, detection, registration, the review recording and the report on LOGDIR.

    Reads LOGDIR (mav0/cam0, cam1, imu0; ground truth and defects_gt.json when simulated).
    Writes into OUT: traj_vio.tum (+ .vio.npz), traj_slam.tum (+ key frames, g2o, loops, plot),
    detections.jsonl, map.ply, defects.geojson, defects.csv, registration.json, inspection.rrd,
    report.html, evaluation.json (with ground truth), pipeline.yaml and bridgescan.log.
    A stage whose inputs and options are unchanged is skipped, so a stopped run resumes."""
    from rich.console import Console

    from bridgescan.pipeline.logs import resumable_run
    from bridgescan.pipeline.process import Outputs, process
    from bridgescan.pipeline.summary import results_table, stage_table

    console = Console()
    cfg = load_config_or_exit(console, config, model)
    outputs = Outputs(out)
    with resumable_run(outputs.log_file, console, out):
        results = process(
            logdir,
            out,
            cfg,
            force=tuple(force or ()),
            on_event=lambda m: console.print(m, markup=False, highlight=False),
        )
    console.print(stage_table(results))
    table = results_table(outputs.evaluation, outputs.registration)
    if table is not None:
        console.print(table)
    console.print(f"outputs in {out} (report: {outputs.report}, review: bridgescan review {out})")


@config_app.command("show")
def config_show(
    config: Annotated[Path | None, typer.Argument(help="pipeline YAML to merge over the defaults")] = None,
) -> None:
    """Print the whole pipeline configuration as YAML (defaults, or CONFIG merged over them)."""
    from bridgescan.pipeline.config import PipelineConfig

    try:
        cfg = PipelineConfig.from_yaml(config)
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from exc
    typer.echo(cfg.to_yaml())
