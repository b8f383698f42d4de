"""`bridgescan demo`: the whole inspection on the built-in simulator, mission to report."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from bridgescan.commands.pipeline_cmds import ConfigOption, ForceOption, ModelOption, load_config_or_exit


def register(app: typer.Typer) -> None:
    """Add this stage's commands to `app`."""
    app.command("demo")(demo_cmd)


def demo_cmd(
    out: Annotated[Path, typer.Option("--out", "-o", help="output folder")] = Path("demo_out"),
    seed: Annotated[int, typer.Option(help="world and simulator seed (0: the default bridge)")] = 0,
    preset: Annotated[str, typer.Option(help="planner preset (flight/config.py)")] = "demo",
    camera_scale: Annotated[
        float,
        typer.Option(
            help="camera resolution factor: 0.5 (376x240) keeps the demo within 10 minutes on 2 cores; "
            "1.0 is the full 752x480 camera (about twice as long)"
        ),
    ] = 0.5,
    elements: Annotated[
        list[str] | None, typer.Option("--elements", help="inspect only these elements (e.g. pier1)")
    ] = None,
    faces: Annotated[
        list[str] | None, typer.Option("--faces", help="only these faces (walls, underside, east, ...)")
    ] = None,
    config: ConfigOption = None,
    model: ModelOption = None,
    force: ForceOption = None,
) -> None:
    """Fly a simulated bridge inspection and process it: the SITL with the default bridge and its
    defects, the planned inspection flown over MAVLink while recording, then VIO, loop closure,
    detection, registration and measurement, the Rerun recording and the report.

    Needs nothing but the repository (no ../shared, no download). Writes OUT/log (the flight log
    and OUT/log/plan: mission, coverage) and, in OUT, everything `bridgescan process` writes.
    Resumable: a second run reuses every stage whose inputs are unchanged."""
    from rich.console import Console

    from bridgescan.pipeline.demo import DEMO_TIME_BUDGET_S, DemoSettings, run_demo
    from bridgescan.pipeline.logs import resumable_run
    from bridgescan.pipeline.process import Outputs
    from bridgescan.pipeline.summary import demo_table, results_table, stage_table

    console = Console()
    cfg = load_config_or_exit(console, config, model)
    settings = DemoSettings(seed, preset, camera_scale, tuple(elements or ()), tuple(faces or ()))
    outputs = Outputs(out)
    t0 = time.perf_counter()
    with resumable_run(outputs.log_file, console, out):
        result = run_demo(
            out,
            settings,
            cfg,
            force=tuple(force or ()),
            on_event=lambda m: console.print(m, markup=False, highlight=False),
            console=console,
        )
    wall_s = time.perf_counter() - t0
    console.print(stage_table(result.stages))
    console.print(demo_table(result))
    table = results_table(outputs.evaluation, outputs.registration)
    if table is not None:
        console.print(table)
    console.print(f"demo finished in {wall_s / 60:.1f} min")
    if wall_s > DEMO_TIME_BUDGET_S and any(r.status == "ran" for r in result.stages):
        console.print(f"[yellow]note:[/] over the {DEMO_TIME_BUDGET_S / 60:.0f} min budget of the demo")
    console.print(f"flight log:  {result.log_dir}")
    console.print(f"report:      {outputs.report}")
    console.print(f"3D review:   {outputs.recording}  (bridgescan review {out})")
    console.print(f"defects:     {outputs.geojson}, {outputs.defects_csv}")
