"""Flying plans in the SITL (sim/) over MAVLink, exactly as with a real ArduPilot vehicle:
completion with recording, sorties with battery changes, lossy upload, rejected items, a link
that drops mid-upload, preflight refusals, Ctrl-C -> RTL."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flight import FlightConfig, LinkConfig, plan_inspection, sim_stereo_camera
from flight.geo import enu_to_geodetic
from flight.link import (
    LinkLostError,
    MissionRejectedError,
    MissionRunner,
    PreflightError,
    VehicleLink,
    download,
    load_sorties,
    upload_verified,
)
from flightlog import FlightLog


def _runner(link, plan_path, structure, cfg, log_dir=None, **kw):
    return MissionRunner(link, load_sorties(plan_path), structure, cfg, log_dir=log_dir, live=False, **kw)


@pytest.mark.slow
def test_plan_flies_to_completion_while_recording(sitl_factory, short_pier, tmp_path):
    """The project's default inspection (3 mm/px with the sim camera, 1.3 m standoff, 1 m clearance)."""
    log = tmp_path / "log"
    sitl = sitl_factory(log_dir=log)
    cfg = FlightConfig()
    planned = plan_inspection(short_pier, sim_stereo_camera(), cfg)
    plan = planned.save(tmp_path / "mission.plan")[0]
    link = VehicleLink.connect(sitl.url, cfg.link)
    report = _runner(link, plan, short_pier, cfg, log_dir=log).run()
    link.close()
    assert report.ok, report.to_dict()
    s = report.sorties[0]
    assert s.outcome == "completed" and s.last_item == s.items_total - 1
    assert s.distance_m > 0.8 * planned.length_m
    # the plan keeps the rule (1 m, at a 1.17 m standoff); the vehicle follows it within its
    # controller's tracking error (measured: p95 0.18 m, max 0.34 m)
    tracking = 0.35
    assert planned.min_clearance_m >= cfg.planner.min_clearance_m
    assert s.min_clearance_m >= cfg.planner.min_clearance_m - tracking
    sitl.close()
    fl = FlightLog.open(log)  # the simulator's flight log, with our telemetry beside it
    assert len(fl.imu) > 1000
    ours = fl.table("telemetry_gcs")
    assert ours is not None and len(ours["timestamp"]) > 50
    assert ours["mission_seq"].max() == s.items_total - 1
    assert set(ours["mode"]) >= {"AUTO"}
    assert (log / "mission.plan").is_file() and (log / "flight_report.yaml").is_file()
    # The true path (the simulator's ground truth) keeps the clearance up to the vehicle's own
    # navigation error since take-off: the plan flies relative to home, so the GPS bias at take-off
    # cancels, its drift over the flight (the sim's GPS: 0.4 m sigma, 60 s correlation) does not.
    from flight.geo import geodetic_to_enu
    from flight.planner.geometry import StructureGeometry

    sim_tel = fl.table("telemetry")  # the recorder's: true x/y/z, the autopilot's estimate as lat/lon
    flying = sim_tel["armed"] == 1
    est = geodetic_to_enu(
        np.column_stack([sim_tel["lat_deg"], sim_tel["lon_deg"], sim_tel["alt_amsl_m"]]), short_pier.anchor
    )[flying, :2]
    true_xy = np.column_stack([sim_tel["x_enu_m"], sim_tel["y_enu_m"]])[flying]
    bias = est - true_xy
    drift = float(np.max(np.linalg.norm(bias - bias[0], axis=1)))
    truth = fl.groundtruth.trajectory.p_world_body
    true_clearance = float(StructureGeometry(short_pier).clearance(truth).min())
    assert true_clearance >= cfg.planner.min_clearance_m - drift - tracking, (true_clearance, drift)


@pytest.mark.slow
def test_each_sortie_of_a_split_plan_flies(small_config, sitl_factory, one_pier, tmp_path):
    cfg = small_config
    single = plan_inspection(one_pier, sim_stereo_camera(), cfg)
    cfg.vehicle.battery_capacity_mah = 5000 * 0.6 * single.energy_wh / cfg.vehicle.usable_energy_wh
    plan = plan_inspection(one_pier, sim_stereo_camera(), cfg)
    assert len(plan.sorties) >= 2
    first = plan.save(tmp_path / "mission.plan")[0]
    sitl = sitl_factory()
    swaps = []

    def change_battery(k: int) -> bool:
        swaps.append(k)
        sitl.swap_battery()
        return True

    link = VehicleLink.connect(sitl.url, cfg.link)
    report = _runner(link, first, one_pier, cfg, between_sorties=change_battery).run()
    link.close()
    assert [s.outcome for s in report.sorties] == ["completed"] * len(plan.sorties), report.to_dict()
    # each sortie's progress is its own (a shorter later sortie does not inherit the last item reached)
    assert [s.last_item for s in report.sorties] == [s.items_total - 1 for s in report.sorties]
    assert swaps == list(range(1, len(plan.sorties)))


@pytest.mark.slow
def test_upload_under_20_percent_packet_loss(sitl_factory, planned_one_pier):
    sitl = sitl_factory()
    link = VehicleLink.connect(sitl.url, LinkConfig(item_timeout_s=0.25))
    sitl.inject(packet_loss_pct=20.0)
    bundle = planned_one_pier.bundles()[0]
    items = [bundle.home_item(), *bundle.items]
    upload_verified(link, bundle.fence_items(), mavlink.MAV_MISSION_TYPE_FENCE)
    upload_verified(link, items, mavlink.MAV_MISSION_TYPE_MISSION)
    sitl.inject(packet_loss_pct=0.0)
    got = download(link, mavlink.MAV_MISSION_TYPE_MISSION)
    assert len(got) == len(items)
    assert [g.command for g in got[1:]] == [i.command for i in items[1:]]
    link.close()


def test_a_rejected_item_aborts_cleanly(small_config, sitl_factory, one_pier, tmp_path):
    cfg = small_config
    cfg.planner.capture_command = "image_start_capture"  # the SITL (like ArduCopter 4.0) does not take it
    plan = plan_inspection(one_pier, sim_stereo_camera(), cfg).save(tmp_path / "mission.plan")[0]
    sitl = sitl_factory()
    link = VehicleLink.connect(sitl.url, cfg.link)
    with pytest.raises(
        MissionRejectedError, match=r"rejected item \d+ of \d+, IMAGE_START_CAPTURE .*UNSUPPORTED"
    ):
        _runner(link, plan, one_pier, cfg).run()
    link.pump(1.0)
    assert not link.state.armed
    assert len(download(link, mavlink.MAV_MISSION_TYPE_MISSION)) <= 1  # nothing left to fly (home only)
    link.close()


def test_a_link_that_drops_mid_upload_flies_nothing(
    small_config, sitl_factory, planned_one_pier, one_pier, tmp_path
):
    cfg = small_config
    cfg.link.item_timeout_s = 0.3
    cfg.link.max_retries = 4
    plan = planned_one_pier.save(tmp_path / "mission.plan")[0]
    sitl = sitl_factory()
    link = VehicleLink.connect(sitl.url, cfg.link)
    dropped = []

    def drop_link(msg) -> None:
        if msg.get_type() == "MISSION_REQUEST_INT" and msg.seq == 40 and not dropped:
            dropped.append(True)
            sitl.inject(packet_loss_pct=100.0)

    link.add_listener(drop_link)
    with pytest.raises(
        LinkLostError, match=r"upload of the mission: no answer from the vehicle .* after item 4[01] of"
    ):
        _runner(link, plan, one_pier, cfg).run()
    link.remove_listener(drop_link)
    sitl.inject(packet_loss_pct=0.0)
    link.pump(2.0)
    assert not link.state.armed
    held = download(link, mavlink.MAV_MISSION_TYPE_MISSION)
    assert len(held) <= 1  # the partial upload never replaced (or was cleared from) the vehicle's mission
    link.close()


def test_preflight_refuses_a_waypoint_inside_the_structure(
    small_config, sitl_factory, planned_one_pier, one_pier, tmp_path
):
    from flight import write_plan

    b = copy.deepcopy(planned_one_pier.bundles()[0])
    k = next(i for i, it in enumerate(b.items) if it.command == mavlink.MAV_CMD_NAV_WAYPOINT and i > 3)
    c = one_pier.elements[0].footprint_xy.mean(axis=0)
    lat, lon, _ = enu_to_geodetic(np.array([[c[0], c[1], 2.0]]), one_pier.anchor)[0]
    b.items[k] = replace(b.items[k], x=lat, y=lon, z=2.0)
    b.extra["sortie_files"] = ["bad.plan"]
    path = write_plan(b, tmp_path / "bad.plan")
    sitl = sitl_factory()
    link = VehicleLink.connect(sitl.url, small_config.link)
    with pytest.raises(PreflightError, match=f"item {k} NAV_WAYPOINT .* inside the structure"):
        _runner(link, path, one_pier, small_config).run()
    assert not link.state.armed
    assert len(download(link, mavlink.MAV_MISSION_TYPE_MISSION)) <= 1  # refused before any upload
    link.close()


@pytest.mark.slow
def test_ctrl_c_returns_to_launch(small_config, sitl_factory, planned_one_pier, one_pier, tmp_path):
    plan = planned_one_pier.save(tmp_path / "mission.plan")[0]
    cfg = small_config
    sitl = sitl_factory()
    link = VehicleLink.connect(sitl.url, cfg.link)
    pressed = []

    def ctrl_c(msg) -> None:
        if msg.get_type() == "MISSION_CURRENT" and msg.seq >= 12 and not pressed:
            pressed.append(True)
            raise KeyboardInterrupt

    link.add_listener(ctrl_c)
    report = _runner(link, plan, one_pier, cfg).run()
    link.close()
    s = report.sorties[0]
    assert pressed and s.outcome == "aborted" and "RTL" in s.detail
    assert s.last_item < s.items_total - 1
    assert not report.ok


def test_flight_config_default_is_the_plans(planned_one_pier):
    b = planned_one_pier.bundles()[0]
    cfg = FlightConfig.model_validate(b.extra["config"])
    assert cfg.planner.gsd_mm == 6.0
