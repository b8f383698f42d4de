"""`bridgescan plan` and `bridgescan fly`: plan an inspection from a structure description,
and fly a plan over MAVLink (ArduPilot, PX4, or the simulator)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

EXIT_BAD_INPUT = 2
EXIT_FLIGHT_FAILED = 1


def register(app: typer.Typer) -> None:
    """Add this stage's commands to `app`."""
    app.command("plan")(plan_cmd)
    app.command("fly")(fly_cmd)


def _fail(console, message: str, code: int = EXIT_BAD_INPUT) -> None:
    console.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(code)


def plan_cmd(
    structure: Annotated[Path, typer.Option("--structure", help="structure.yaml (docs/interfaces.md)")],
    gsd: Annotated[float | None, typer.Option("--gsd", help="target ground sample distance, mm/px")] = None,
    out: Annotated[Path, typer.Option("--out", help="QGroundControl plan to write (sortie 1)")] = Path(
        "mission.plan"
    ),
    camera: Annotated[str, typer.Option(help="'sim', 'inspection-20mp', or a camera sensor.yaml")] = "sim",
    standoff: Annotated[float | None, typer.Option(help="fixed distance to the surfaces, m")] = None,
    clearance: Annotated[float | None, typer.Option(help="minimum clearance from the structure, m")] = None,
    front_overlap: Annotated[float | None, typer.Option(help="0..1")] = None,
    side_overlap: Annotated[float | None, typer.Option(help="0..1")] = None,
    speed: Annotated[float | None, typer.Option(help="inspection speed, m/s")] = None,
    start_from_top: Annotated[
        bool, typer.Option("--start-from-top", help="structure scans top down")
    ] = False,
    firmware: Annotated[str | None, typer.Option(help="ardupilot | px4")] = None,
    config: Annotated[Path | None, typer.Option(help="YAML with planner/vehicle/link sections")] = None,
    preset: Annotated[
        str | None,
        typer.Option(
            help="planner preset (flight/config.py): full, or demo (a short flight); "
            "replaces --config's planner section"
        ),
    ] = None,
    elements: Annotated[
        list[str] | None,
        typer.Option("--elements", help="inspect only these elements: names, patterns ('pier*') or kinds"),
    ] = None,
    faces: Annotated[
        list[str] | None,
        typer.Option(
            "--faces", help="only these faces: walls, underside, north..west, +x..-y, or 'pier1.wall*'"
        ),
    ] = None,
) -> None:
    """Plan an inspection: structure scans, underside and girder passes, safe transits, sorties;
    writes the .plan (one per sortie), .waypoints, and the coverage PNG and CSV beside it.
    `--elements`/`--faces` plan part of the structure (the rest is still avoided)."""
    from rich.console import Console

    from flight import (
        FlightConfig,
        PlannerConfig,
        PlanningError,
        StructureError,
        camera_from_name,
        load_structure,
        plan_inspection,
    )

    console = Console()
    try:
        s = load_structure(structure)
        cam = camera_from_name(camera)
        cfg = FlightConfig.from_yaml(config) if config is not None else FlightConfig()
        if preset is not None:
            cfg.planner = PlannerConfig.from_preset(preset)
        updates = {
            "gsd_mm": gsd,
            "standoff_m": standoff,
            "min_clearance_m": clearance,
            "front_overlap": front_overlap,
            "side_overlap": side_overlap,
            "inspection_speed_m_s": speed,
            "firmware": firmware,
            "elements": elements or None,
            "faces": faces or None,
        }
        pc = cfg.planner.model_dump()
        pc.update({k: v for k, v in updates.items() if v is not None})
        if start_from_top:
            pc["start_from_top"] = True
        if clearance is not None and pc["transit_clearance_m"] < clearance:
            pc["transit_clearance_m"] = clearance
        cfg = FlightConfig.model_validate({**cfg.model_dump(), "planner": pc})
    except (StructureError, ValueError) as exc:
        _fail(console, str(exc))
    with console.status("planning") as status:
        try:
            plan = plan_inspection(s, cam, cfg, on_step=lambda step: status.update(f"planning: {step}"))
        except PlanningError as exc:
            _fail(console, f"{structure}: {exc}")
    console.print(plan.coverage.table())
    summ = plan.summary()
    console.print(
        f"[bold]{summ['sorties']} sortie(s)[/], {summ['passes']} passes, {summ['images']} images, "
        f"{summ['path_length_m']:.0f} m, {summ['flight_time_s'] / 60:.1f} min, {summ['energy_wh']:.1f} Wh "
        f"(usable per battery {summ['usable_energy_per_sortie_wh']:.1f} Wh); GSD {summ['gsd_mm']} mm/px at "
        f"{summ['standoff_m']:.2f} m; closest approach {summ['min_clearance_found_m']:.2f} m "
        f"(rule {summ['min_clearance_rule_m']:.2f} m)"
    )
    for w in plan.warnings:
        console.print(f"[yellow]warning:[/] {w}")
    for f in plan.save(out):
        console.print(f"  wrote {f}")


def fly_cmd(
    plan: Annotated[
        Path, typer.Argument(help="mission.plan written by `bridgescan plan` (or QGroundControl)")
    ],
    connect: Annotated[
        str, typer.Option("--connect", help="pymavlink URL: udpin:0.0.0.0:14550, tcp:HOST:PORT")
    ],
    structure: Annotated[Path | None, typer.Option(help="structure.yaml (default: the plan's own)")] = None,
    log: Annotated[
        Path | None, typer.Option(help="flight log folder for telemetry (default: beside the plan)")
    ] = None,
    sortie: Annotated[int | None, typer.Option(help="fly only this sortie")] = None,
    config: Annotated[Path | None, typer.Option(help="YAML with planner/vehicle/link sections")] = None,
    yes: Annotated[bool, typer.Option("--yes", help="do not wait for Enter between sorties")] = False,
    live: Annotated[bool, typer.Option("--live/--no-live", help="live display")] = True,
) -> None:
    """Fly a plan: upload and verify fence, rally points and mission; preflight checks; arm; start;
    watch it live (Ctrl-C returns to launch); a report at the end. Several sorties fly one after the
    other, with a battery change in between."""
    from rich.console import Console

    from flight import FlightConfig, PlanFileError, StructureError, load_structure, structure_from_dict
    from flight.link import LinkError, MissionRunner, PreflightError, VehicleLink, load_sorties

    console = Console()
    try:
        sorties = load_sorties(plan, only=sortie)
        first = sorties[0][1]
        if structure is not None:
            s = load_structure(structure)
        elif first.extra.get("structure"):
            s = structure_from_dict(first.extra["structure"], f"{plan} (bridgescan.structure)")
        else:
            s = None
        if config is not None:
            cfg = FlightConfig.from_yaml(config)
        elif first.extra.get("config"):
            cfg = FlightConfig.model_validate(first.extra["config"])
        else:
            cfg = FlightConfig()
    except (PlanFileError, StructureError, LinkError, ValueError) as exc:
        _fail(console, str(exc))
    log_dir = log if log is not None else plan.with_name(plan.name.removesuffix(".plan") + ".flight")

    def between(k: int) -> bool:
        if yes:
            return True
        answer = console.input(
            f"Sortie {k} done. Replace the battery, then press Enter to fly sortie {k + 1} (q to stop): "
        )
        return answer.strip().lower() != "q"

    try:
        link = VehicleLink.connect(connect, cfg.link)
    except LinkError as exc:
        _fail(console, str(exc), EXIT_FLIGHT_FAILED)
    kind = "ArduPilot" if link.state.is_ardupilot else "PX4" if link.state.is_px4 else "autopilot"
    console.print(f"connected to system {link.target_system} ({kind}), mode {link.state.mode}")
    runner = MissionRunner(
        link, sorties, s, cfg, log_dir=log_dir, console=console, live=live, between_sorties=between
    )
    try:
        report = runner.run()
    except PreflightError as exc:
        console.print("[bold red]not flown:[/] preflight checks failed")
        for f in exc.failures:
            console.print(f"  - {f}")
        raise typer.Exit(EXIT_FLIGHT_FAILED) from None
    except LinkError as exc:
        _fail(console, f"not flown: {exc}", EXIT_FLIGHT_FAILED)
    finally:
        link.close()
    console.print(report.table())
    console.print(f"telemetry: {report.telemetry}; report: {log_dir / 'flight_report.yaml'}")
    if not report.ok:
        raise typer.Exit(EXIT_FLIGHT_FAILED)
