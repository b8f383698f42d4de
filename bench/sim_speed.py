"""SITL speed: simulated seconds per wall second for a ~5-minute inspection-like mission,
flown three ways in the same run:

1. physics only: the simulation without a MAVLink link, the mission loaded and started
   through the Python API (the baseline);
2. MAVLink link active: `python -m sim --lockstep` in its own process, a pymavlink ground
   station uploading the mission over UDP, arming, starting it and receiving every default
   telemetry stream until the vehicle has landed;
3. the same with the SITL in a thread of the client's process (as the tests run it).

    python bench/sim_speed.py [--minutes 5] [--seed 0]

Goal (issue 2): at least 10x real time with MAVLink on 2 cores. CPU times are printed too:
on a shared machine the wall-clock ratio depends on the load, the CPU ratio much less.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.mission import MissionItem, MissionType
from sim.autopilot.modes import CopterMode
from sim.autopilot.server import MavlinkConfig
from sim.clock import ClockConfig, ClockMode
from sim.config import SimConfig
from sim.simulation import Simulation
from sim.sitl import Sitl
from sim.testing import GroundStation, mission_item
from sim.vehicle.geodesy import GeodeticOrigin

GOAL_RTF = 10.0


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def process_cpu_s(pid: int) -> float:
    """CPU seconds a running process has used so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def survey_mission(origin: GeodeticOrigin, minutes: float) -> list[MissionItem]:
    """Take-off, a lawn-mower over a bridge-sized area at 5 m/s with gimbal and camera items,
    then RTL; sized to last about `minutes` of simulated time."""
    legs = max(2, round(minutes * 60 / 30))  # ~30 s per 80 m leg plus turn
    items = [mission_item(0, mav.MAV_CMD_NAV_WAYPOINT), mission_item(1, mav.MAV_CMD_NAV_TAKEOFF, alt_m=12)]
    items.append(mission_item(2, mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, params=(2.0, 0, 0, 0)))
    items.append(
        mission_item(3, mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, params=(-30.0, 0.0, math.nan, math.nan))
    )
    for k in range(legs):
        y = 8.0 * k
        for x in (0.0, 80.0) if k % 2 == 0 else (80.0, 0.0):
            lat, lon, _ = origin.to_geodetic(np.array([x, y, 0.0]))
            items.append(mission_item(len(items), mav.MAV_CMD_NAV_WAYPOINT, lat, lon, 12.0))
    items.append(mission_item(len(items), mav.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return items


def physics_only(cfg: SimConfig, items: list[MissionItem]) -> dict:
    sim = Simulation(cfg.model_copy(update={"mavlink": None}))
    ap = sim.autopilot
    sim.run_for(5.0)
    ap.missions.replace(MissionType.MISSION, items)
    ap.mission_uploaded(MissionType.MISSION)
    assert ap.set_mode(CopterMode.GUIDED)[0] and ap.arm()[0] and ap.start_mission()[0]
    c0, w0, t0 = cpu_s(), time.perf_counter(), sim.t_s
    sim.run_for(3600.0, until=lambda: not ap.armed)
    wall, cpu = time.perf_counter() - w0, cpu_s() - c0
    sim.close()
    return {"sim_s": sim.t_s - t0, "wall_s": wall, "cpu_s": cpu}


def with_mavlink(cfg: SimConfig, items: list[MissionItem], subprocess: bool) -> dict:
    with Sitl(cfg, subprocess=subprocess) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready(60)
        assert gcs.upload(items) == mav.MAV_MISSION_ACCEPTED
        assert gcs.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
        assert gcs.arm() == mav.MAV_RESULT_ACCEPTED
        gcs.wait_until(lambda: gcs.armed, 30, "armed")
        gcs.drain("ATTITUDE")
        pid = sitl._proc.pid if subprocess else None
        c0, w0 = cpu_s(), time.perf_counter()
        cc0 = process_cpu_s(pid) if pid else 0.0
        assert gcs.command(mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_ACCEPTED
        t_start = gcs.wait_msg("ATTITUDE", timeout=10).time_boot_ms
        gcs.wait_msg("HEARTBEAT", lambda m: m.custom_mode == CopterMode.AUTO, timeout=30)
        gcs.wait_disarmed(3600)
        wall = time.perf_counter() - w0
        gcs_cpu, sitl_cpu = cpu_s() - c0, (process_cpu_s(pid) - cc0 if pid else 0.0)
        t_end = gcs.latest("ATTITUDE").time_boot_ms
        received = sum(len(q) for q in gcs._queues.values())
    # In a subprocess the SITL's CPU is the child's; in a thread it is shared with the GCS.
    cpu = sitl_cpu if subprocess else gcs_cpu
    return {
        "sim_s": (t_end - t_start) / 1000.0,
        "wall_s": wall,
        "cpu_s": cpu,
        "gcs_cpu_s": gcs_cpu,
        "messages": received,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cfg = SimConfig(seed=args.seed, clock=ClockConfig(mode=ClockMode.LOCKSTEP), mavlink=MavlinkConfig(port=0))
    items = survey_mission(cfg.origin, args.minutes)
    rows = [("physics only (baseline: no link)", physics_only(cfg, items))]
    rows.append(("MAVLink: SITL process + pymavlink GCS", with_mavlink(cfg, items, subprocess=True)))
    rows.append(("MAVLink: SITL thread in the GCS process", with_mavlink(cfg, items, subprocess=False)))

    from rich.console import Console
    from rich.table import Table

    base = rows[0][1]
    t = Table(title=f"SITL speed: {len(items)}-item mission, lockstep, as fast as possible")
    for col in ("run", "sim s", "wall s", "sim/wall", "vs baseline", "SITL CPU s", "sim/CPU", "vs baseline"):
        t.add_column(col, justify="left" if col == "run" else "right")
    for name, r in rows:
        rtf = r["sim_s"] / r["wall_s"]
        t.add_row(
            name,
            f"{r['sim_s']:.0f}",
            f"{r['wall_s']:.1f}",
            f"{rtf:.1f}x",
            f"{rtf / (base['sim_s'] / base['wall_s']):.2f}",
            f"{r['cpu_s']:.1f}" + (" (+GCS)" if "thread" in name else ""),
            f"{r['sim_s'] / r['cpu_s']:.1f}x",
            f"{(r['sim_s'] / r['cpu_s']) / (base['sim_s'] / base['cpu_s']):.2f}",
        )
    console = Console(width=120)
    console.print(t)
    rtf_link = rows[1][1]["sim_s"] / rows[1][1]["wall_s"]
    load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    verdict = "meets" if rtf_link >= GOAL_RTF else "misses"
    console.print(
        "sim/CPU: simulated s per CPU s of the SITL (the wall-clock ratio it reaches on an idle core)"
    )
    console.print(
        f"MAVLink run {verdict} the goal of {GOAL_RTF:.0f}x real time ({rtf_link:.1f}x); "
        f"load average during the run: {load} on {os.cpu_count()} cores"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
