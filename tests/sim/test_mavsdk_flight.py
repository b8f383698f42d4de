"""MAVSDK 4.x (the native binding, `mavsdk.Mavsdk`) flies the SITL: connects, sees a healthy
vehicle, arms, takes off, uploads a MissionRaw mission, starts it, follows its progress to the
end, returns to launch and lands. Both connection directions work:

- the SITL listens on its port and answers whoever talks to it: MAVSDK `udpout://HOST:PORT`;
- MAVSDK listens (`udpin://HOST:PORT`): the SITL pushes to it with `outs=["HOST:PORT"]`
  (`python -m sim --out HOST:PORT`).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

from sim.autopilot.server import MavlinkConfig  # noqa: E402
from sim.clock import ClockConfig, ClockMode  # noqa: E402
from sim.config import SimConfig  # noqa: E402
from sim.sitl import Sitl  # noqa: E402

pytestmark = pytest.mark.timeout(240)


def _config(port: int, outs: list[str] | None = None) -> SimConfig:
    return SimConfig(
        clock=ClockConfig(mode=ClockMode.LOCKSTEP, speedup=4.0),
        mavlink=MavlinkConfig(port=port, outs=outs or []),
    )


def _wait(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} not within {timeout:.0f} s")
        time.sleep(0.1)


class _Samples:
    """Collects a telemetry stream's callbacks (called from MAVSDK's thread)."""

    def __init__(self) -> None:
        self.items: list = []
        self.lock = threading.Lock()

    def __call__(self, value, _user_data=None) -> None:
        with self.lock:
            self.items.append(value)

    def snapshot(self) -> list:
        with self.lock:
            return list(self.items)


def _fly(url: str, sitl: Sitl) -> None:
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(sdk.add_any_connection(url)) == 0  # ConnectionResult.SUCCESS
        system = sdk.first_autopilot(20.0)
        assert system is not None and system.is_connected()
        tel, act, mission = Telemetry(system), Action(system), MissionRaw(system)
        positions, batteries, healths, progress = _Samples(), _Samples(), _Samples(), _Samples()
        tel.subscribe_position(positions)
        tel.subscribe_battery(batteries)
        tel.subscribe_health(healths)
        mission.subscribe_mission_progress(progress)
        _wait(lambda: tel.health().is_armable and tel.health_all_ok(), 30, "healthy and armable")
        h = tel.health()
        assert h.is_global_position_ok and h.is_local_position_ok and h.is_home_position_ok
        assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
        origin = sitl.config.origin
        home = tel.home()
        assert home.latitude_deg == pytest.approx(origin.lat_deg, abs=1e-4)
        assert home.longitude_deg == pytest.approx(origin.lon_deg, abs=1e-4)
        bat = tel.battery()
        assert 15.5 < bat.voltage_v < 16.9 and bat.remaining_percent == pytest.approx(100, abs=1)

        act.arm()
        _wait(tel.armed, 10, "armed")
        act.set_takeoff_altitude(10.0)
        act.takeoff()
        _wait(lambda: tel.position().relative_altitude_m > 9.0, 60, "take-off to 10 m")
        _wait(tel.in_air, 3, "in the air (EXTENDED_SYS_STATE)")

        lat0, lon0 = home.latitude_deg, home.longitude_deg
        items = [
            MissionItem(
                0,
                mav.MAV_FRAME_GLOBAL,
                mav.MAV_CMD_NAV_WAYPOINT,
                1,
                1,
                0,
                0,
                0,
                0,
                round(lat0 * 1e7),
                round(lon0 * 1e7),
                float(origin.alt_m),
                0,
            )
        ]
        for e, n in [(15.0, 0.0), (15.0, 15.0), (0.0, 15.0)]:
            lat, lon, _ = origin.to_geodetic(np.array([e, n, 0.0]))
            items.append(
                MissionItem(
                    len(items),
                    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    mav.MAV_CMD_NAV_WAYPOINT,
                    0,
                    1,
                    0,
                    0,
                    0,
                    0,
                    round(lat * 1e7),
                    round(lon * 1e7),
                    12.0,
                    0,
                )
            )
        mission.upload_mission(items)
        down = mission.download_mission()
        assert [it.command for it in down] == [it.command for it in items]
        mission.start_mission()
        _wait(lambda: tel.flight_mode().name == "MISSION", 10, "mission mode")
        _wait(lambda: mission.mission_progress().current == len(items), 120, "mission progress to the end")
        _wait(mission.is_mission_finished, 10, "mission finished (MISSION_CURRENT: complete)")
        # the getter above reads MAVSDK's state; the subscription's callbacks come on their own
        # thread, and the last one may still be on its way
        last = lambda: [(p.current, p.total) for p in progress.snapshot()][-1:]  # noqa: E731
        _wait(lambda: last() == [(len(items), len(items))], 5, "the progress stream's last update")
        seen = [(p.current, p.total) for p in progress.snapshot()]
        assert [c for c, _ in seen] == sorted(c for c, _ in seen) and seen[-1] == (len(items), len(items))

        act.return_to_launch()
        _wait(lambda: not tel.armed(), 180, "landed and disarmed")
        # HEARTBEAT (armed) and EXTENDED_SYS_STATE (in air) are separate 1 Hz streams, so the
        # landed state may reach MAVSDK up to a period after the disarm.
        _wait(lambda: not tel.in_air(), 3, "on the ground (EXTENDED_SYS_STATE)")
        sim = sitl.simulation
        assert np.hypot(*(sim.vehicle.p_world[:2] - sim.autopilot.home_world[:2])) < 2.0

        pos = positions.snapshot()
        assert len(pos) > 50
        assert max(p.relative_altitude_m for p in pos) == pytest.approx(15.0, abs=1.5)  # RTL_ALT
        assert all(abs(p.latitude_deg - lat0) < 5e-4 and abs(p.longitude_deg - lon0) < 5e-4 for p in pos)
        volts = [b.voltage_v for b in batteries.snapshot()]
        assert len(volts) > 10 and min(volts) < max(volts) and 14.0 < min(volts) < 16.9  # sag in flight
        assert all(hh.is_global_position_ok for hh in healths.snapshot()[-5:])
    finally:
        sdk.destroy()


def test_mavsdk_udpout_flies_a_mission(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl:
        _fly(f"udpout://{sitl.host}:{sitl.port}", sitl)


def test_mavsdk_udpin_with_sitl_pushing(udp_port_factory) -> None:
    listen = udp_port_factory()
    with Sitl(_config(udp_port_factory(), outs=[f"127.0.0.1:{listen}"])):
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{listen}")) == 0
            system = sdk.first_autopilot(20.0)
            assert system is not None and system.is_connected()
            tel, act = Telemetry(system), Action(system)
            _wait(lambda: tel.health().is_armable, 30, "armable")
            act.arm()  # commands go back the same way
            _wait(tel.armed, 10, "armed")
            act.disarm()
            _wait(lambda: not tel.armed(), 10, "disarmed")
        finally:
            sdk.destroy()
