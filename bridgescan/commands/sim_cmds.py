"""`bridgescan simulate`: plan the default inspection of a simulated bridge, fly it in the SITL over
MAVLink, and record the flight log (stereo, IMU, ground truth, telemetry, defects)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate)


def simulate(
    out: Annotated[Path, typer.Option("--out", help="log folder to create (mav0/ inside, plan/ beside it)")],
    seed: Annotated[int, typer.Option(help="world and simulator seed (0: the default bridge)")] = 0,
    world_file: Annotated[Path | None, typer.Option("--world", help="world YAML (WorldConfig)")] = None,
    sortie: Annotated[int | None, typer.Option(help="fly only this sortie of the plan (1-based)")] = None,
    speedup: Annotated[float, typer.Option(help="simulated seconds per wall second (physics pacing)")] = 1.0,
    images: Annotated[bool, typer.Option("--images/--no-images", help="render the stereo camera")] = True,
    sensors: Annotated[Path | None, typer.Option(help="recorder YAML (sim.recording.RecorderConfig)")] = None,
    camera_scale: Annotated[
        float, typer.Option(help="camera resolution factor (0.5: 376x240, a quarter of the rays)")
    ] = 1.0,
) -> None:
    """Plan a default inspection, fly it in the SITL over MAVLink, and write the flight log."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console()
    if (out / "mav0" / "imu0" / "data.csv").exists():
        console.print(f"[red]error:[/] {out} already holds a flight log")
        raise typer.Exit(2)
    with console.status("building the bridge world"):
        from sim.world import BridgeWorld, WorldConfig

        try:
            cfg = WorldConfig.from_yaml(world_file) if world_file else WorldConfig.for_seed(seed)
        except ValueError as exc:
            console.print(f"[red]error:[/] {exc}")
            raise typer.Exit(2) from exc
        world = BridgeWorld(cfg)
    truth = world.defects_truth()
    console.print(
        f"world '{cfg.name}' seed {cfg.seed}: {len(world.elements)} elements, "
        f"{len(truth.of_kind('crack'))} cracks, {len(truth.of_kind('spalling'))} spalls, "
        f"{len(truth.distractors)} distractors"
    )

    from flight import FlightConfig, PlanningError, plan_inspection, sim_stereo_camera, structure_from_dict
    from flight.link import MissionRunner, VehicleLink, load_sorties
    from flight.link.errors import LinkError

    plan_dir = out / "plan"
    with console.status("planning the inspection"):
        structure = structure_from_dict(world.structure())
        flight_cfg = FlightConfig()
        try:
            plan = plan_inspection(structure, sim_stereo_camera(), flight_cfg)
        except PlanningError as exc:
            console.print(f"[red]error:[/] planning failed: {exc}")
            raise typer.Exit(1) from exc
        plan.save(plan_dir / "mission.plan")
    for w in plan.warnings:
        console.print(f"[yellow]planner:[/] {w}")
    try:
        sorties = load_sorties(plan_dir / "mission.plan", only=sortie)
    except LinkError as exc:
        console.print(f"[red]error:[/] {exc}")
        raise typer.Exit(2) from exc
    console.print(
        f"plan: {len(plan.sorties)} sortie(s), {plan.time_s / 60:.1f} min in all; flying "
        f"{'sortie ' + str(sortie) if sortie else 'all'}"
    )

    from sim.clock import ClockConfig, ClockMode
    from sim.config import SimConfig
    from sim.recording import FlightRecorder, RecorderConfig
    from sim.sitl import Sitl

    a = cfg.anchor
    sim_cfg = SimConfig(seed=cfg.seed)
    sim_cfg = sim_cfg.model_copy(
        update={
            "origin": sim_cfg.origin.model_copy(
                update={"lat_deg": a.lat_deg, "lon_deg": a.lon_deg, "alt_m": a.alt_m}
            ),
            "clock": ClockConfig(mode=ClockMode.LOCKSTEP, speedup=speedup),
            "mavlink": sim_cfg.mavlink.model_copy(update={"port": 0}),
        }
    )
    try:
        rec_cfg = RecorderConfig.from_yaml(sensors) if sensors else RecorderConfig(seed=cfg.seed)
    except ValueError as exc:
        console.print(f"[red]error:[/] {exc}")
        raise typer.Exit(2) from exc
    recorder = FlightRecorder(
        world,
        out,
        rec_cfg.model_copy(
            update={
                "record_images": images and rec_cfg.record_images,
                "stereo": rec_cfg.stereo.scaled(camera_scale),
            }
        ),
        mission_plan=Path(sorties[0][0]),
        meta={
            "sim_seed": sim_cfg.seed,
            "clock": "lockstep",
            "planned_sorties": len(plan.sorties),
            "flown_sorties": [Path(p).name for p, _ in sorties],
        },
    )
    report = None
    try:
        with Sitl(sim_cfg, listeners=(recorder,), sky_visibility=world.sky_visibility) as sitl:
            link = VehicleLink.connect(f"udpout:{sitl.host}:{sitl.port}", flight_cfg.link)
            try:
                report = MissionRunner(
                    link,
                    sorties,
                    structure,
                    flight_cfg,
                    log_dir=plan_dir / "flight",
                    console=console,
                    live=False,
                ).run()
            finally:
                link.close()
    finally:
        with Progress(
            TextColumn("rendering frames"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total}"),
            TimeRemainingColumn(),
            console=console,
            transient=True,
        ) as prog:
            task = prog.add_task("render", total=None)
            recorder.close(lambda done, total: prog.update(task, completed=done, total=total))
    if report is not None:
        console.print(report.table())
    console.print(
        f"flight log: {out} ({recorder.frames} stereo frames, {recorder.imu_samples} IMU samples, "
        f"{recorder.duration_s:.0f} s)"
    )
    if report is None or not report.ok:
        raise typer.Exit(1)
