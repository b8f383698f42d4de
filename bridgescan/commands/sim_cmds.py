"""`bridgescan simulate`: plan an inspection of a simulated bridge, fly every sortie in the SITL over
MAVLink (the battery swapped between sorties), and record one flight log (stereo, IMU, ground
truth, telemetry, mission, defects). The work is sim.inspection.simulate_inspection (which
`bridgescan demo` calls too); see there for the log's layout, sorties and collisions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

EXIT_BAD_INPUT = 2
EXIT_FLIGHT_FAILED = 1


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate)


def simulate(
    out: Annotated[Path, typer.Option("--out", help="log folder to create (mav0/ inside, plan/ beside it)")],
    seed: Annotated[int, typer.Option(help="world and simulator seed (0: the default bridge)")] = 0,
    world_file: Annotated[Path | None, typer.Option("--world", help="world YAML (WorldConfig)")] = None,
    config: Annotated[
        Path | None, typer.Option(help="flight YAML (flight.FlightConfig: planner, vehicle, link sections)")
    ] = None,
    preset: Annotated[
        str | None,
        typer.Option(
            help="planner preset (flight/config.py): full (every surface) or demo (a short flight); "
            "replaces --config's planner section"
        ),
    ] = None,
    elements: Annotated[
        list[str] | None,
        typer.Option("--elements", help="inspect only these elements (name, pattern like 'pier*' or kind)"),
    ] = None,
    faces: Annotated[
        list[str] | None,
        typer.Option(
            "--faces", help="only these faces: walls, underside, north..west, or names (pier1.wall*)"
        ),
    ] = None,
    heights: Annotated[
        tuple[float, float] | None,
        typer.Option("--heights", help="only what lies between these heights (world z, m): LO HI"),
    ] = None,
    sortie: Annotated[int | None, typer.Option(help="fly only this sortie of the plan (1-based)")] = None,
    speedup: Annotated[float, typer.Option(help="simulated seconds per wall second (physics pacing)")] = 1.0,
    images: Annotated[bool, typer.Option("--images/--no-images", help="render the stereo camera")] = True,
    sensors: Annotated[Path | None, typer.Option(help="recorder YAML (sim.recording.RecorderConfig)")] = None,
    camera_scale: Annotated[
        float, typer.Option(help="camera resolution factor (0.5: 376x240, a quarter of the rays)")
    ] = 1.0,
    collisions: Annotated[
        bool, typer.Option("--collisions/--no-collisions", help="the vehicle crashes into the structure")
    ] = True,
    nav: Annotated[
        str, typer.Option(help="vehicle navigation: inspection (RTK + visual-inertial) or gnss (plain GNSS)")
    ] = "inspection",
) -> None:
    """Plan an inspection of the simulated bridge, fly all its sorties in the SITL over MAVLink
    (the battery swapped between them), and write one flight log."""
    from rich.console import Console

    from sim.inspection import SimulateError, simulate_inspection

    console = Console()
    try:
        simulate_inspection(
            out,
            seed=seed,
            preset=preset,
            camera_scale=camera_scale,
            world_file=world_file,
            config=config,
            elements=elements,
            faces=faces,
            heights_m=heights,
            sortie=sortie,
            speedup=speedup,
            images=images,
            sensors=sensors,
            collisions=collisions,
            nav=nav,  # type: ignore[arg-type]  (checked there)
            console=console,
        )
    except SimulateError as exc:
        console.print(f"[red]error:[/] {exc}")
        raise typer.Exit(EXIT_BAD_INPUT if exc.bad_input else EXIT_FLIGHT_FAILED) from exc
