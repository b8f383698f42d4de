"""The SITL (sim/) as a child process for the flight tests, controlled through stdin/stdout
(one JSON object a line), for what a test does to the world around the vehicle: inject
faults, swap the battery.

    python tests/flight/sitl_harness.py --speedup 6 [--log DIR] [--param NAME=VALUE ...]
    -> {"ready": PORT}
    <- {"cmd": "inject", "faults": {"packet_loss_pct": 20}}     (sim.config.FaultConfig fields)
    <- {"cmd": "swap_battery"}
    <- {"cmd": "stop"}

The simulator runs paced at `speedup` x real time, so the link's wall-clock timeouts behave
as they would with a real vehicle; only the flight goes faster.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--speedup", type=float, default=6.0)
    ap.add_argument("--log", default=None)
    ap.add_argument("--param", action="append", default=[])
    args = ap.parse_args()

    from sim.autopilot.core import AutopilotConfig
    from sim.autopilot.server import MavlinkConfig
    from sim.clock import ClockConfig, ClockMode
    from sim.config import FaultConfig, SimConfig
    from sim.simulation import Simulation

    params = {k: float(v) for k, v in (p.split("=", 1) for p in args.param)}
    cfg = SimConfig(
        clock=ClockConfig(mode=ClockMode.WALL, speedup=args.speedup),
        mavlink=MavlinkConfig(port=args.port),
        autopilot=AutopilotConfig(params=params),
    )
    sim = Simulation(cfg)
    recorder = None
    if args.log:
        from sim.recording import FlightRecorder, RecorderConfig
        from sim.world import BridgeWorld

        recorder = FlightRecorder(BridgeWorld(), args.log, RecorderConfig(record_images=False))
        sim.add_listener(recorder)
    stop = threading.Event()

    def reply(obj: dict) -> None:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()

    def control() -> None:
        for line in sys.stdin:
            msg = json.loads(line)
            cmd = msg.get("cmd")
            if cmd == "stop":
                break
            if cmd == "inject":
                faults = FaultConfig(**msg["faults"])
                sim.call_soon(lambda f=faults: sim.inject(f))
            elif cmd == "swap_battery":
                sim.call_soon(lambda: setattr(sim.vehicle.battery, "consumed_mah", 0.0))
            reply({"ok": cmd})
        stop.set()

    threading.Thread(target=control, daemon=True).start()
    reply({"ready": sim.address[1]})
    try:
        sim.run(stop)
    finally:
        if recorder is not None:
            recorder.close()
        sim.close()
        reply({"stopped": True})


if __name__ == "__main__":
    main()
