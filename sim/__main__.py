"""`python -m sim`: run the SITL quadrotor on a UDP port until stopped (Ctrl-C exits cleanly).

    python -m sim --port 14555 [--speedup K | --lockstep] [--seed S] [--world FILE] [--log DIR]
                  [--out HOST:PORT] [--loss PCT] [--latency-ms MS] [--gps-loss]
                  [--battery-drain K] [--wind SPEED] [--wind-from DEG] [--turbulence SIGMA]
                  [--signing-passphrase TEXT] [--config FILE] [--log-no-images]

Clients: pymavlink `mavutil.mavlink_connection("udpout:127.0.0.1:PORT")`, MAVSDK
`add_any_connection("udpout://127.0.0.1:PORT")` (the SITL listens; it answers whoever talks
to it). Clients that listen instead (`udpin:`) need `--out HOST:PORT`.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from sim.clock import ClockMode
from sim.config import SimConfig


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", type=Path, help="simulator YAML (sim.config.SimConfig); flags override it")
    p.add_argument(
        "--print-config", action="store_true", help="print the effective configuration as YAML and exit"
    )
    p.add_argument("--host", help="bind address (default 127.0.0.1; 0.0.0.0 for remote stations)")
    p.add_argument("--port", type=int, help="UDP port to listen on (default 14555; 0 = any free port)")
    p.add_argument(
        "--out",
        action="append",
        default=[],
        metavar="HOST:PORT",
        help="also send telemetry to this address (for clients that listen)",
    )
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--speedup", type=float, help="wall-clock mode, K times real time (default 1)")
    clock.add_argument(
        "--lockstep",
        action="store_true",
        help="deterministic time from SIM_EPOCH_NS, as fast as possible (use --max-speedup to bound it)",
    )
    p.add_argument("--max-speedup", type=float, help="upper bound of the lockstep speed")
    p.add_argument("--seed", type=int)
    p.add_argument(
        "--world",
        type=Path,
        help="bridge world YAML (sim.world.WorldConfig): GPS sky visibility and the geodetic anchor",
    )
    p.add_argument(
        "--log",
        type=Path,
        metavar="DIR",
        help="record a flight log (sim.recording.FlightRecorder) "
        "of the world (the seed's default world without --world)",
    )
    p.add_argument("--log-no-images", action="store_true", help="record IMU, ground truth and telemetry only")
    f = p.add_argument_group("fault injection")
    f.add_argument("--loss", type=float, metavar="PCT", help="packet loss %% each way")
    f.add_argument("--latency-ms", type=float, help="link latency each way")
    f.add_argument("--gps-loss", action="store_true", help="no GPS fix")
    f.add_argument("--battery-drain", type=float, metavar="K", help="battery drains K times faster")
    f.add_argument("--wind", type=float, metavar="M_S", help="mean wind speed")
    f.add_argument("--wind-from", type=float, metavar="DEG", help="direction the wind blows from")
    f.add_argument(
        "--turbulence", type=float, metavar="M_S", help="gust standard deviation (Dryden length scales)"
    )
    p.add_argument("--signing-passphrase", help="MAVLink 2 signing: key = sha256(passphrase)")
    return p


def config_from_args(args: argparse.Namespace) -> SimConfig:
    cfg = SimConfig.from_yaml(args.config) if args.config else SimConfig()
    updates: dict = {}
    mav = cfg.mavlink.model_copy() if cfg.mavlink is not None else SimConfig().mavlink
    assert mav is not None
    mav_upd = {
        k: v
        for k, v in (
            ("host", args.host),
            ("port", args.port),
            ("signing_passphrase", args.signing_passphrase),
        )
        if v is not None
    }
    if args.out:
        mav_upd["outs"] = list(mav.outs) + args.out
    updates["mavlink"] = type(mav).model_validate(mav.model_dump() | mav_upd)
    clock = cfg.clock.model_dump()
    if args.lockstep:
        clock.update(mode=ClockMode.LOCKSTEP, speedup=args.max_speedup)
    elif args.speedup is not None:
        clock.update(mode=ClockMode.WALL, speedup=args.speedup)
    updates["clock"] = type(cfg.clock).model_validate(clock)
    if args.seed is not None:
        updates["seed"] = args.seed
    faults = cfg.faults.model_dump()
    for key, value in (
        ("packet_loss_pct", args.loss),
        ("latency_ms", args.latency_ms),
        ("battery_drain_factor", args.battery_drain),
        ("wind_speed_m_s", args.wind),
        ("wind_from_deg", args.wind_from),
        ("wind_turbulence_m_s", args.turbulence),
    ):
        if value is not None:
            faults[key] = value
    if args.gps_loss:
        faults["gps_loss"] = True
    updates["faults"] = type(cfg.faults).model_validate(faults)
    return cfg.model_copy(update=updates)


def _load_world(path: Path | None, seed: int):
    """The bridge world from a file, or the default world for the seed."""
    from sim.world import BridgeWorld, WorldConfig

    return BridgeWorld(WorldConfig.from_yaml(path) if path is not None else WorldConfig.for_seed(seed))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.print_config:
        import yaml

        print(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False), end="")
        return 0
    from sim.simulation import Simulation

    world = None
    if args.world is not None or args.log is not None:
        try:
            world = _load_world(args.world, cfg.seed)
        except (ImportError, ValueError) as exc:
            print(f"error: --world: {exc}", file=sys.stderr)
            return 2
        a = world.config.anchor
        cfg = cfg.model_copy(
            update={
                "origin": cfg.origin.model_copy(
                    update={"lat_deg": a.lat_deg, "lon_deg": a.lon_deg, "alt_m": a.alt_m}
                )
            }
        )
    try:
        collisions = None
        if world is not None:  # the vehicle crashes into the structure it flies around
            from sim.collision import CollisionDetector

            collisions = CollisionDetector(world)
        sim = Simulation(
            cfg, sky_visibility=None if world is None else world.sky_visibility, collisions=collisions
        )
    except OSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    recorder = None
    if args.log is not None:
        try:
            from sim.recording import FlightRecorder, RecorderConfig
        except ImportError as exc:
            print(f"error: --log: recording not available ({exc})", file=sys.stderr)
            sim.close()
            return 2
        rec_cfg = RecorderConfig(seed=cfg.seed, record_images=not args.log_no_images)
        recorder = FlightRecorder(
            world, args.log, rec_cfg, meta={"sim_seed": cfg.seed, "clock": cfg.clock.mode.value}
        )
        sim.add_listener(recorder)
    host, port = sim.address
    print(
        f"bridgescan SITL (ArduCopter-like, system {cfg.mavlink.system_id}) listening on udp {host}:{port}; "
        f"clock {cfg.clock.mode.value}, seed {cfg.seed}",
        flush=True,
    )
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    def status(s: Simulation) -> None:
        ap = s.autopilot
        print(
            f"t={s.t_s:8.1f}s  rtf={s.stats.real_time_factor:5.1f}x  {ap.mode.name:9s} "
            f"{'ARMED' if ap.armed else 'disarmed'}  alt={ap.p_est[2] - ap.home_world[2]:6.1f}m  "
            f"batt={s.vehicle.battery.voltage_v:5.2f}V",
            flush=True,
        )

    try:
        sim.run(stop, on_status=status)
    finally:
        sim.close()
        if recorder is not None:
            recorder.close()
    print("SITL stopped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
