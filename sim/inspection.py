"""A simulated inspection flight, end to end: build the bridge world, plan its inspection
(flight.plan_inspection: a preset, elements, faces), fly every sortie in the SITL over MAVLink
(flight.link.MissionRunner) with a battery swap between sorties, and record one flight log
(stereo, IMU, ground truth, telemetry, mission, defects) that flightlog.FlightLog reads.

    from sim.inspection import simulate_inspection
    log_dir = simulate_inspection("runs/demo", seed=0, preset="demo", camera_scale=0.5)

`bridgescan simulate` and `bridgescan demo` call it. Layout of `out_dir`: the log itself
(mav0/, meta.yaml, ...) and plan/ (the .plan per sortie, coverage, flight/flight_report.yaml).

All sorties go into the same log: between two sorties the vehicle stands disarmed on the ground
while its battery is swapped (the recorder keeps recording; meta.yaml lists the sorties flown,
`battery_swaps` when the battery was changed). The vehicle collides with the structure
(sim/collision.py): a crash is announced by the autopilot, ends the flight and is listed in
meta.yaml (`collisions`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:
    from rich.console import Console

    from flight import FlightConfig
    from sim.recording import RecorderConfig

log = logging.getLogger(__name__)

Navigation = Literal["inspection", "gnss"]
# Navigation of an inspection drone that flies 1 m from concrete: RTK GNSS in the open (a few cm)
# and structure-aided visual-inertial dead reckoning where the deck hides the sky. The SITL's
# default (a plain GNSS receiver, 0.4 m error wandering over a minute and growing as the bridge
# hides satellites) takes the vehicle into the piers at that clearance: nav="gnss" flies it.
INSPECTION_NAV = {
    "gps": {"horizontal_sigma_m": 0.03, "vertical_sigma_m": 0.05, "rtk": True},
    "estimator": {
        "baro_sigma_m": 0.05,
        "dead_reckoning_drift_xy_m_s_per_sqrt_s": 0.0002,
        "dead_reckoning_drift_z_m_s_per_sqrt_s": 0.0001,
    },
}


class SimulateError(RuntimeError):
    """The simulated inspection did not run or did not complete. `bad_input`: the inputs were at
    fault (nothing was flown); `log_dir`: the flight log recorded so far (complete and readable),
    None when nothing was recorded."""

    def __init__(self, message: str, *, bad_input: bool = False, log_dir: Path | None = None):
        super().__init__(message)
        self.bad_input = bad_input
        self.log_dir = log_dir


def flight_config(
    config: FlightConfig | Path | str | None = None,
    preset: str | None = None,
    elements: Sequence[str] | None = None,
    faces: Sequence[str] | None = None,
    heights_m: tuple[float, float] | None = None,
) -> FlightConfig:
    """The flight configuration: the given one (a FlightConfig or its YAML; the defaults if None),
    its planner section replaced by `preset` when one is given, the element, face and height
    selection on top. ValueError names what is wrong."""
    from flight import FlightConfig, PlannerConfig

    if config is None:
        cfg = FlightConfig()
    elif isinstance(config, FlightConfig):
        cfg = config
    else:
        cfg = FlightConfig.from_yaml(config)
    planner = cfg.planner.model_dump() if preset is None else {"preset": preset}
    selection = {"elements": elements, "faces": faces, "heights_m": heights_m}
    planner.update({k: (list(v) if k != "heights_m" else tuple(v)) for k, v in selection.items() if v})
    return cfg.model_copy(update={"planner": PlannerConfig.model_validate(planner)})


def simulate_inspection(
    out_dir: Path | str,
    *,
    seed: int = 0,
    preset: str | None = "demo",
    camera_scale: float = 1.0,
    progress: bool = True,
    world_file: Path | str | None = None,
    config: FlightConfig | Path | str | None = None,
    elements: Sequence[str] | None = None,
    faces: Sequence[str] | None = None,
    heights_m: tuple[float, float] | None = None,
    sortie: int | None = None,
    speedup: float = 1.0,
    images: bool = True,
    sensors: RecorderConfig | Path | str | None = None,
    collisions: bool = True,
    nav: Navigation = "inspection",
    console: Console | None = None,
) -> Path:
    """Plan, fly (every sortie, or only `sortie`) and record a simulated inspection into
    `out_dir`; returns the log folder (`out_dir`). See the module docstring.

    seed: world and simulator seed (0: the default bridge), unless `world_file` gives the world.
    preset: the planner preset (flight/config.py PLANNER_PRESETS; None: `config`'s planner).
    camera_scale: stereo resolution factor (0.5: 376x240). speedup: simulated s per wall s of
    physics pacing (rendering runs beside it and may be the slower). images=False records no
    stereo. progress=False prints nothing (warnings go to logging).

    Raises SimulateError: bad inputs (`bad_input`, nothing flown), or a flight that did not
    complete (a crash, an aborted sortie, a lost link: `log_dir` holds the closed log)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    out = Path(out_dir)
    console = console or Console(quiet=not progress)
    if (out / "mav0" / "imu0" / "data.csv").exists():
        raise SimulateError(f"{out} already holds a flight log", bad_input=True)
    if nav not in ("inspection", "gnss"):
        raise SimulateError(f"nav: '{nav}' is not inspection or gnss", bad_input=True)
    if not camera_scale > 0:
        raise SimulateError(f"camera_scale: {camera_scale} is not positive", bad_input=True)
    try:
        flight_cfg = flight_config(config, preset, elements, faces, heights_m)
    except ValueError as exc:
        raise SimulateError(str(exc), bad_input=True) from exc

    from sim.world import BridgeWorld, WorldConfig

    with console.status("building the bridge world"):
        try:
            cfg = WorldConfig.from_yaml(world_file) if world_file else WorldConfig.for_seed(seed)
            world = BridgeWorld(cfg)
        except ValueError as exc:
            raise SimulateError(str(exc), bad_input=True) from exc
    truth = world.defects_truth()
    console.print(
        f"world '{cfg.name}' seed {cfg.seed}: {len(world.elements)} elements, "
        f"{len(truth.of_kind('crack'))} cracks, {len(truth.of_kind('spalling'))} spalls, "
        f"{len(truth.distractors)} distractors"
    )

    from flight import PlanningError, plan_inspection, sim_stereo_camera, structure_from_dict
    from flight.link import MissionRunner, VehicleLink, load_sorties
    from flight.link.errors import LinkError

    plan_dir = out / "plan"
    with console.status("planning the inspection") as status:
        structure = structure_from_dict(world.structure())
        try:
            plan = plan_inspection(
                structure, sim_stereo_camera(), flight_cfg, on_step=lambda s: status.update(f"planning: {s}")
            )
        except PlanningError as exc:
            raise SimulateError(f"planning failed: {exc}", bad_input="matches no" in str(exc)) from exc
        plan.save(plan_dir / "mission.plan")
    console.print(plan.coverage.table())
    for w in plan.warnings:
        console.print(f"[yellow]planner:[/] {w}")
        log.warning("planner: %s", w)
    try:
        sorties = load_sorties(plan_dir / "mission.plan", only=sortie)
    except LinkError as exc:
        raise SimulateError(str(exc), bad_input=True) from exc
    console.print(
        f"plan ({flight_cfg.planner.preset}): {len(plan.sorties)} sortie(s), "
        f"{plan.time_s / 60:.1f} min in all; flying {'sortie ' + str(sortie) if sortie else 'all'}"
    )

    from sim.collision import CollisionDetector
    from sim.recording import FlightRecorder, RecorderConfig
    from sim.sitl import Sitl

    try:
        if sensors is None:
            rec_cfg = RecorderConfig(seed=cfg.seed)
        elif isinstance(sensors, RecorderConfig):
            rec_cfg = sensors
        else:
            rec_cfg = RecorderConfig.from_yaml(sensors)
    except ValueError as exc:
        raise SimulateError(str(exc), bad_input=True) from exc
    sim_cfg = _sim_config(cfg, flight_cfg, nav, speedup)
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
            "planner_preset": flight_cfg.planner.preset,
            "navigation": nav,
            "planned_sorties": len(plan.sorties),
            "flown_sorties": [Path(p).name for p, _ in sorties],
            "collision_detection": collisions,
            "collisions": [],
        },
    )
    detector = CollisionDetector(world) if collisions else None
    crashes: list[dict] = []
    battery_swaps: list[dict] = []
    report = None
    failure = None
    try:
        with Sitl(sim_cfg, listeners=(recorder,), sky_visibility=world.sky_visibility) as sitl:
            sim = sitl.simulation

            def on_crash(c) -> None:
                crashes.append(c.to_dict())
                recorder.writer.update_meta(collisions=list(crashes))

            sim.add_collision_listener(on_crash)
            sim.call_soon(lambda: sim.attach_collisions(detector))

            def swap_battery(k: int) -> bool:
                """Between sorties: a fresh battery, as the pilot would fit (in the simulation thread)."""
                if crashes:
                    return False
                sim.call_soon(lambda: setattr(sim.vehicle.battery, "consumed_mah", 0.0))
                battery_swaps.append({"after_sortie": k, "t_ns": int(sim.t_ns)})
                recorder.writer.update_meta(battery_swaps=list(battery_swaps))
                console.print(f"sortie {k} landed: battery swapped, flying sortie {k + 1}")
                return True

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
                    between_sorties=swap_battery,
                ).run()
            finally:
                link.close()
    except LinkError as exc:
        failure = f"link: {exc}"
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
    for c in crashes:
        console.print(f"[bold red]crash:[/] the vehicle hit {c['face']} at {c['speed_m_s']:.1f} m/s")
    console.print(
        f"flight log: {out} ({recorder.frames} stereo frames, {recorder.imu_samples} IMU samples, "
        f"{recorder.duration_s:.0f} s)"
    )
    if crashes:
        failure = f"crash: the vehicle hit {crashes[0]['face']}"
    elif failure is None and (report is None or not report.ok):
        failure = "the mission did not complete (see plan/flight/flight_report.yaml)"
    if failure is not None:
        raise SimulateError(failure, log_dir=out)
    return out


def _sim_config(world_cfg, flight_cfg: FlightConfig, nav: Navigation, speedup: float):
    """The SITL's configuration: the world's seed and anchor, the battery the plan was sized for,
    the navigation accuracy, lockstep at `speedup`, any free UDP port."""
    from sim.clock import ClockConfig, ClockMode
    from sim.config import SimConfig

    a = world_cfg.anchor
    sim_cfg = SimConfig(seed=world_cfg.seed)
    v = sim_cfg.vehicle
    update = {
        "battery": v.battery.model_copy(update={"capacity_mah": flight_cfg.vehicle.battery_capacity_mah})
    }
    if nav == "inspection":
        update["gps"] = v.gps.model_copy(update=INSPECTION_NAV["gps"])
        update["estimator"] = v.estimator.model_copy(update=INSPECTION_NAV["estimator"])
    params = {**sim_cfg.autopilot.params, "BATT_CAPACITY": flight_cfg.vehicle.battery_capacity_mah}
    return sim_cfg.model_copy(
        update={
            "vehicle": v.model_copy(update=update),
            "autopilot": sim_cfg.autopilot.model_copy(update={"params": params}),
            "origin": sim_cfg.origin.model_copy(
                update={"lat_deg": a.lat_deg, "lon_deg": a.lon_deg, "alt_m": a.alt_m}
            ),
            "clock": ClockConfig(mode=ClockMode.LOCKSTEP, speedup=speedup),
            "mavlink": sim_cfg.mavlink.model_copy(update={"port": 0}),
        }
    )
