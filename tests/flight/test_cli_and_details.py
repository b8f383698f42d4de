"""`bridgescan plan` / `bridgescan fly` on bad and good input, and smaller pieces: QGC's
entrance altitude, connection strings, the energy model, mission item semantics."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink
from typer.testing import CliRunner

from bridgescan.cli import app
from flight import FlightConfig, plan_inspection, read_plan, sim_stereo_camera
from flight.config import VehicleConfig
from flight.link.connection import _device_and_baud
from flight.planner.energy import path_cost

runner = CliRunner()


def test_plan_command_writes_the_plan_files(tmp_path, one_pier):
    structure = tmp_path / "pier.yaml"
    one_pier.to_yaml(structure)
    out = tmp_path / "out" / "mission.plan"
    r = runner.invoke(
        app, ["plan", "--structure", str(structure), "--gsd", "6", "--side-overlap", "0.3", "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    assert "Coverage at <= 6.00 mm/px" in r.output and "sortie(s)" in r.output
    for name in ("mission.plan", "mission.waypoints", "mission.coverage.png", "mission.coverage.csv"):
        assert (out.parent / name).is_file()
    b = read_plan(out)
    assert b.extra["summary"]["gsd_mm"] == 6.0 and b.extra["structure"]["elements"][0]["name"] == "pier1"


def test_plan_command_bad_input_exits_2_with_the_reason(tmp_path, one_pier):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nelements: []\n")
    r = runner.invoke(app, ["plan", "--structure", str(bad), "--gsd", "3", "--out", str(tmp_path / "m.plan")])
    assert r.exit_code == 2
    assert "bad.yaml" in r.output and "anchor" in r.output
    good = tmp_path / "pier.yaml"
    one_pier.to_yaml(good)
    r = runner.invoke(
        app, ["plan", "--structure", str(good), "--gsd", "1", "--out", str(tmp_path / "m.plan")]
    )
    assert r.exit_code == 2 and "unreachable GSD" in r.output


def test_fly_command_refuses_a_missing_plan_and_a_dead_link(tmp_path, planned_one_pier, udp_port):
    r = runner.invoke(app, ["fly", str(tmp_path / "none.plan"), "--connect", f"udpout:127.0.0.1:{udp_port}"])
    assert r.exit_code == 2 and "none.plan" in r.output
    plan = planned_one_pier.save(tmp_path / "mission.plan")[0]
    cfg = FlightConfig()
    cfg.link.connect_timeout_s = 1.0
    cfg_path = tmp_path / "cfg.yaml"
    cfg.to_yaml(cfg_path)
    r = runner.invoke(
        app,
        [
            "fly",
            str(plan),
            "--connect",
            f"udpout:127.0.0.1:{udp_port}",
            "--config",
            str(cfg_path),
            "--no-live",
        ],
    )
    assert r.exit_code == 1 and "no heartbeat" in r.output


def test_entrance_altitude_enters_and_leaves_scans_from_above(one_pier):
    cfg = FlightConfig()
    cfg.planner.gsd_mm = 6.0
    cfg.planner.entrance_altitude_m = 8.0
    plan = plan_inspection(one_pier, sim_stereo_camera(), cfg)
    sortie = plan.sorties[0]
    path = sortie.path()
    scan = [p for p in sortie.passes if p.group.startswith("scan:")]
    first, last = scan[0], scan[-1]
    for p in (first.start, last.end):
        above = np.array([p[0], p[1], 8.0])
        assert np.min(np.linalg.norm(path - above, axis=1)) < 1e-6  # enters and leaves the scan from above


@pytest.mark.parametrize(
    ("url", "device", "baud"),
    [
        ("udpin:0.0.0.0:14550", "udpin:0.0.0.0:14550", 57600),
        ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760", 57600),
        ("serial:/dev/ttyUSB0:921600", "/dev/ttyUSB0", 921600),
        ("/dev/ttyACM0,115200", "/dev/ttyACM0", 115200),
    ],
)
def test_connection_strings(url, device, baud):
    assert _device_and_baud(url) == (device, baud)


def test_energy_model():
    v = VehicleConfig()
    straight = path_cost(np.array([[0, 0, 2.0], [10, 0, 2.0]]), 1.0, v)
    assert straight.length_m == pytest.approx(10.0)
    assert straight.time_s == pytest.approx(10.0 + 1.0 / v.accel_m_s2)  # one stop at the end
    hover_wh = v.hover_power_w * straight.time_s / 3600
    assert hover_wh < straight.energy_wh < 1.05 * hover_wh
    climb = path_cost(np.array([[0, 0, 2.0], [0, 0, 12.0]]), 1.0, v)
    assert climb.energy_wh > straight.energy_wh  # same time, plus the potential energy
    assert v.usable_energy_wh == pytest.approx(5.0 * 4 * 3.7 * 0.7)


def test_passes_point_the_camera_and_trigger_images(planned_one_pier):
    items = planned_one_pier.missions[0]
    cmds = [it.command for it in items]
    assert cmds[0] == mavlink.MAV_CMD_NAV_TAKEOFF and cmds[-1] == mavlink.MAV_CMD_NAV_LAND
    assert mavlink.MAV_CMD_CONDITION_YAW in cmds and mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW in cmds
    trig = [it for it in items if it.command == mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST]
    on = [t for t in trig if t.param1 > 0]
    assert len(on) == len([t for t in trig if t.param1 == 0]) == len(planned_one_pier.passes)
    # the camera triggers right after a waypoint with the settle hold (the pass start)
    for i, it in enumerate(items):
        if it.command == mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST and it.param1 > 0:
            prev_nav = next(
                items[j] for j in range(i - 1, -1, -1) if items[j].command == mavlink.MAV_CMD_NAV_WAYPOINT
            )
            assert prev_nav.param1 == pytest.approx(FlightConfig().planner.settle_s)


def test_config_round_trips_through_yaml(tmp_path):
    cfg = FlightConfig()
    cfg.planner.gsd_mm = 2.5
    cfg.vehicle.battery_capacity_mah = 3300
    path = tmp_path / "c.yaml"
    cfg.to_yaml(path)
    assert FlightConfig.from_yaml(path) == cfg
    path.write_text(yaml.safe_dump({"planner": {"gsd_mm": -1}}))
    with pytest.raises(ValueError, match=r"planner.gsd_mm"):
        FlightConfig.from_yaml(path)


def test_corner_pointing_by_region_of_interest(one_pier):
    cfg = FlightConfig()
    cfg.planner.gsd_mm = 6.0
    cfg.planner.gap_fill = False
    yaw = plan_inspection(one_pier, sim_stereo_camera(), cfg)
    cfg.planner.corner_pointing = "roi"
    roi = plan_inspection(one_pier, sim_stereo_camera(), cfg)
    cmds = [it.command for it in roi.missions[0]]
    assert mavlink.MAV_CMD_DO_SET_ROI_LOCATION in cmds and mavlink.MAV_CMD_DO_SET_ROI_NONE in cmds
    # every ROI is followed (after the corner) by ROI_NONE before the next fixed heading
    opened = False
    for c in cmds:
        if c == mavlink.MAV_CMD_DO_SET_ROI_LOCATION:
            opened = True
        elif c == mavlink.MAV_CMD_CONDITION_YAW:
            assert not opened
        elif c == mavlink.MAV_CMD_DO_SET_ROI_NONE:
            opened = False
    assert roi.coverage.coverage_of_reachable >= yaw.coverage.coverage_of_reachable - 0.02


def test_telemetry_record_conventions(tmp_path, one_pier):
    import math

    from flight.link.connection import VehicleState
    from flight.link.display import FlightView, render
    from flight.link.telemetry import TelemetryCsv, record_from_state
    from flightlog.writer import TELEMETRY_HEADER

    a = one_pier.anchor
    s = VehicleState(
        lat_deg=a.lat_deg,
        lon_deg=a.lon_deg,
        alt_amsl_m=a.alt_m + 3.0,
        v_ned_m_s=(1.0, 2.0, -0.5),
        roll_rad=0.1,
        pitch_rad=0.2,
        yaw_ned_rad=0.0,
        mode="AUTO",
        armed=True,
        mission_current=5,
    )
    rec = record_from_state(s, a, t_ns=123)
    assert (rec.x_enu_m, rec.y_enu_m) == pytest.approx((0.0, 0.0), abs=1e-6) and rec.z_enu_m == pytest.approx(
        3.0
    )
    assert (rec.vx_enu_m_s, rec.vy_enu_m_s, rec.vz_enu_m_s) == (2.0, 1.0, 0.5)
    assert rec.yaw_enu_rad == pytest.approx(math.pi / 2)  # heading north = ENU yaw 90 deg
    out = TelemetryCsv(tmp_path)
    out.write(rec)
    out.close()
    lines = (tmp_path / "mav0" / "telemetry" / "data.csv").read_text().splitlines()
    assert lines[0] == TELEMETRY_HEADER and lines[1].startswith("123,")
    assert TelemetryCsv(tmp_path).path.parent.name == "telemetry_gcs"  # never writes into someone else's file
    render(VehicleState(), FlightView(1, 2, 10))  # no data yet: still draws


def test_live_display_renders_every_state():
    from rich.console import Console

    from flight.link.connection import VehicleState
    from flight.link.display import FlightView, render

    console = Console(file=__import__("io").StringIO(), width=100)
    s = VehicleState(mode="AUTO", armed=True, battery_pct=20.0, mission_current=3)
    s.statustext.append((0.0, 4, "PreArm: [odd] text"))
    for view in (
        FlightView(1, 2, 10),
        FlightView(1, 1, 10, clearance_m=0.8, link_age_s=5.0, note="LINK [LOST]"),
    ):
        console.print(render(s, view))
    out = console.file.getvalue()
    assert "3/9" in out and "PreArm: [odd] text" in out and "LINK [LOST]" in out
