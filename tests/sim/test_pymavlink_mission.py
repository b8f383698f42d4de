"""A pymavlink ground station flies the SITL through modes, MISSION_START and mission items;
the mission protocol with its error codes, the legacy float items, download, clear, set
current, and an upload through 20 % packet loss both ways."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.server import MavlinkConfig
from sim.clock import ClockConfig, ClockMode
from sim.config import FaultConfig, SimConfig
from sim.sitl import Sitl
from sim.testing import GroundStation, mission_item

pytestmark = pytest.mark.timeout(240)


def _config(port: int, speedup: float = 10.0, **faults) -> SimConfig:
    return SimConfig(
        clock=ClockConfig(mode=ClockMode.LOCKSTEP, speedup=speedup),
        mavlink=MavlinkConfig(port=port),
        faults=FaultConfig(**faults),
    )


def _latlon(sitl: Sitl, e: float, n: float) -> tuple[float, float]:
    lat, lon, _ = sitl.config.origin.to_geodetic(np.array([e, n, 0.0]))
    return lat, lon


def _survey(sitl: Sitl) -> list:
    wps = [(15, 0), (15, 15), (0, 15)]
    items = [
        mission_item(0, mav.MAV_CMD_NAV_WAYPOINT, *_latlon(sitl, 0, 0), 0, frame=mav.MAV_FRAME_GLOBAL),
        mission_item(1, mav.MAV_CMD_NAV_TAKEOFF, alt_m=8),
    ]
    for e, n in wps:
        items.append(mission_item(len(items), mav.MAV_CMD_NAV_WAYPOINT, *_latlon(sitl, e, n), 10))
    items.append(mission_item(len(items), mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, params=(2.0, 0, 0, 0)))
    items.append(mission_item(len(items), mav.MAV_CMD_NAV_RETURN_TO_LAUNCH))
    return items


def test_fly_a_mission_through_modes_and_mission_start(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready()
        items = _survey(sitl)
        assert gcs.upload(items) == mav.MAV_MISSION_ACCEPTED
        assert gcs.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
        assert gcs.arm() == mav.MAV_RESULT_ACCEPTED
        assert gcs.command(mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_ACCEPTED
        gcs.wait_msg("HEARTBEAT", lambda m: m.custom_mode == 3, timeout=5)  # AUTO
        gcs.wait_disarmed(180)
        reached = [m.seq for m in gcs.drain("MISSION_ITEM_REACHED")]
        assert reached == [1, 2, 3, 4, 6]
        current = [m.seq for m in list(gcs._queues["MISSION_CURRENT"])]
        assert current == sorted(current) and {1, 2, 3, 4, 6} <= set(current)
        gcs.wait_msg("MISSION_CURRENT", lambda m: m.mission_state == mav.MISSION_STATE_COMPLETE, timeout=5)
        home = sitl.simulation.autopilot.home_world
        assert np.hypot(*(sitl.simulation.vehicle.p_world[:2] - home[:2])) < 1.5
        assert sitl.simulation.autopilot.cam_trigg_dist_m == 2.0


def test_mission_protocol_download_clear_current_and_errors(udp_port: int) -> None:
    with Sitl(_config(udp_port)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready()
        items = _survey(sitl)
        assert gcs.upload(items, legacy=True) == mav.MAV_MISSION_ACCEPTED  # float MISSION_ITEM
        down = gcs.download()
        assert len(down) == len(items)
        lat, lon, _ = sitl.simulation.autopilot.home_geodetic()
        assert down[0].x == round(lat * 1e7) and down[0].y == round(lon * 1e7)  # item 0 is home
        for a, b in zip(down[1:], items[1:], strict=True):
            assert (a.command, a.frame, a.param1) == (b.command, b.frame, b.param1)
            # float32 degrees in MISSION_ITEM carry ~0.5 m of rounding (why MISSION_ITEM_INT exists)
            assert abs(a.x - b.x) <= 50 and abs(a.y - b.y) <= 50 and a.z == pytest.approx(b.z)
        gcs.send(gcs.conn.mav.mission_set_current_encode(1, 1, 3))
        gcs.wait_msg("MISSION_CURRENT", lambda m: m.seq == 3, timeout=5)
        assert gcs.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 2) == mav.MAV_RESULT_ACCEPTED
        assert gcs.command(mav.MAV_CMD_DO_SET_MISSION_CURRENT, 99) == mav.MAV_RESULT_DENIED
        # refused uploads keep the stored mission
        bad_cmd = [*items[:2], mission_item(2, 31000)]
        assert gcs.upload(bad_cmd) == mav.MAV_MISSION_UNSUPPORTED
        bad_frame = [*items[:2], mission_item(2, mav.MAV_CMD_NAV_WAYPOINT, frame=mav.MAV_FRAME_BODY_FRD)]
        assert gcs.upload(bad_frame) == mav.MAV_MISSION_UNSUPPORTED_FRAME
        nan_alt = [*items[:2], mission_item(2, mav.MAV_CMD_NAV_WAYPOINT, *_latlon(sitl, 5, 5), float("nan"))]
        assert gcs.upload(nan_alt) == mav.MAV_MISSION_INVALID_PARAM7
        assert gcs.upload([], timeout=5) == mav.MAV_MISSION_ACCEPTED  # a count of 0 clears
        assert len(gcs.download()) == 1  # only home
        assert gcs.upload(items) == mav.MAV_MISSION_ACCEPTED
        # an upload abandoned half way is cancelled by the vehicle; the old mission stays
        gcs.send(gcs.conn.mav.mission_count_encode(1, 1, 4, mav.MAV_MISSION_TYPE_MISSION))
        gcs.wait_msg("MISSION_ACK", lambda m: m.type == mav.MAV_MISSION_OPERATION_CANCELLED, timeout=30)
        assert len(gcs.download()) == len(items)
        gcs.send(gcs.conn.mav.mission_count_encode(1, 1, 100000 % 65536, mav.MAV_MISSION_TYPE_MISSION))
        gcs.wait_msg("MISSION_ACK", lambda m: m.type == mav.MAV_MISSION_NO_SPACE, timeout=5)
        gcs.send(gcs.conn.mav.mission_clear_all_encode(1, 1, mav.MAV_MISSION_TYPE_MISSION))
        gcs.wait_msg("MISSION_ACK", lambda m: m.type == mav.MAV_MISSION_ACCEPTED, timeout=5)
        assert len(gcs.download()) == 1
        # fence and rally lists are separate
        fence = [
            mission_item(
                i,
                mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                *_latlon(sitl, e, n),
                params=(4, 0, 0, 0),
                mission_type=mav.MAV_MISSION_TYPE_FENCE,
            )
            for i, (e, n) in enumerate([(-50, -50), (50, -50), (50, 50), (-50, 50)])
        ]
        assert gcs.upload(fence, mav.MAV_MISSION_TYPE_FENCE) == mav.MAV_MISSION_ACCEPTED
        assert len(gcs.download(mav.MAV_MISSION_TYPE_FENCE)) == 4
        rally = [
            mission_item(
                0,
                mav.MAV_CMD_NAV_RALLY_POINT,
                *_latlon(sitl, 10, 0),
                10,
                mission_type=mav.MAV_MISSION_TYPE_RALLY,
            )
        ]
        assert gcs.upload(rally, mav.MAV_MISSION_TYPE_RALLY) == mav.MAV_MISSION_ACCEPTED
        assert gcs.upload(fence[:1], mav.MAV_MISSION_TYPE_RALLY) == mav.MAV_MISSION_UNSUPPORTED


def test_upload_through_20_percent_packet_loss(udp_port: int) -> None:
    with Sitl(_config(udp_port, packet_loss_pct=20.0)) as sitl, GroundStation(sitl.host, sitl.port) as gcs:
        gcs.wait_ready(60)
        items = [
            mission_item(0, mav.MAV_CMD_NAV_WAYPOINT),
            mission_item(1, mav.MAV_CMD_NAV_TAKEOFF, alt_m=10),
        ]
        for k in range(40):
            items.append(
                mission_item(
                    len(items),
                    mav.MAV_CMD_NAV_WAYPOINT,
                    *_latlon(sitl, 10 * np.cos(k / 3), 10 * np.sin(k / 3)),
                    10 + k % 5,
                )
            )
        t0 = time.monotonic()
        assert gcs.upload(items, timeout=120) == mav.MAV_MISSION_ACCEPTED
        stats = sitl.simulation.server.link.stats
        # the loss was real both ways: the upload's ~70 datagrams in lose 14 +- 3.4 (a CI run saw
        # 5), the ~2,600 out (telemetry too) 20 +- 0.8%
        assert stats.dropped_in >= 1
        assert 0.15 < stats.dropped_out / (stats.datagrams_out + stats.dropped_out) < 0.25
        stored = sitl.simulation.autopilot.mission_items()
        assert [(it.x, it.y, it.z, it.command) for it in stored] == [
            (it.x, it.y, it.z, it.command) for it in items
        ]
        assert time.monotonic() - t0 < 120
        # the vehicle stays consistent: a second lossy upload replaces it completely
        assert gcs.upload(items[:10], timeout=120) == mav.MAV_MISSION_ACCEPTED
        assert len(sitl.simulation.autopilot.mission_items()) == 10
