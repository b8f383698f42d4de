"""QGroundControl .plan (exact round trip, a plan as QGroundControl writes it), .waypoints, and
MAVLink MISSION_ITEM_INT."""

from __future__ import annotations

import json
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from flight import (
    FenceCircle,
    FencePolygon,
    MissionItem,
    PlanBundle,
    PlanFileError,
    mission_item_int_messages,
    read_plan,
    read_waypoints,
    write_plan,
    write_waypoints,
)
from flight.mission.mavlink_items import from_int_fields, same_on_wire, to_int_fields
from flight.mission.qgc_plan import plan_text

NAN = float("nan")
HOME = (40.8194, -73.9499, 20.0)


def _same(a: MissionItem, b: MissionItem) -> bool:
    return all(
        (math.isnan(x) and math.isnan(y)) or x == y for x, y in zip(a.params, b.params, strict=True)
    ) and (a.command, a.frame, a.autocontinue) == (b.command, b.frame, b.autocontinue)


def _bundle() -> PlanBundle:
    items = [
        MissionItem(mavlink.MAV_CMD_NAV_TAKEOFF, 3, 0.0, 0.0, 0.0, NAN, HOME[0], HOME[1], 2.0),
        MissionItem(mavlink.MAV_CMD_DO_CHANGE_SPEED, 2, 1.0, 2.0, -1.0, 0.0),
        MissionItem(mavlink.MAV_CMD_CONDITION_YAW, 2, 123.456, 0.0, 0.0, 0.0),
        MissionItem(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 2, 90.0, 0.0, NAN, NAN, 0.0, 0.0, 0.0),
        MissionItem(
            mavlink.MAV_CMD_NAV_WAYPOINT, 3, 1.0, 0.0, 0.0, NAN, 40.81945678901234, -73.94987654321, 3.25
        ),
        MissionItem(mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 2, 0.271828, 0.0, 1.0, 0.0),
        MissionItem(mavlink.MAV_CMD_DO_SET_ROI_LOCATION, 3, 0, 0, 0, 0, 40.8195, -73.9498, 4.5),
        MissionItem(mavlink.MAV_CMD_NAV_LAND, 3, 0.0, 0.0, 0.0, NAN, HOME[0], HOME[1], 0.0),
    ]
    return PlanBundle(
        items=items,
        home=HOME,
        fence_polygons=[
            FencePolygon([(40.8190, -73.9505), (40.8199, -73.9505), (40.8199, -73.9490), (40.8190, -73.9490)])
        ],
        fence_circles=[FenceCircle((40.8194, -73.9499), 150.0)],
        rally_points=[(40.8194, -73.9499, 2.0)],
        extra={"sortie": 1, "sorties": 1, "note": [1.5, "x"]},
    )


def test_plan_round_trip_is_exact(tmp_path):
    b = _bundle()
    p1 = write_plan(b, tmp_path / "a.plan")
    back = read_plan(p1)
    assert len(back.items) == len(b.items)
    assert all(_same(x, y) for x, y in zip(b.items, back.items, strict=True))
    assert back.home == b.home
    assert back.fence_polygons == b.fence_polygons and back.fence_circles == b.fence_circles
    assert back.rally_points == b.rally_points and back.extra == b.extra
    p2 = write_plan(back, tmp_path / "b.plan")
    assert p1.read_bytes() == p2.read_bytes()
    data = json.loads(p1.read_text())
    assert data["fileType"] == "Plan" and data["mission"]["version"] == 2
    assert data["mission"]["items"][0]["params"][3] is None  # NaN is written as null, as QGC does


def test_planned_mission_round_trips_exactly(tmp_path, planned_one_pier):
    paths = planned_one_pier.save(tmp_path / "m.plan")
    plan_file = next(p for p in paths if p.name == "m.plan")
    text = plan_file.read_text()
    back = read_plan(plan_file)
    assert plan_text(back) == text
    assert all(_same(a, b) for a, b in zip(planned_one_pier.missions[0], back.items, strict=True))


QGC_WRITTEN = {
    "fileType": "Plan",
    "geoFence": {
        "circles": [
            {"circle": {"center": [47.3977, 8.5456], "radius": 250.5}, "inclusion": True, "version": 1}
        ],
        "polygons": [
            {
                "inclusion": True,
                "polygon": [[47.3990, 8.5440], [47.3990, 8.5470], [47.3965, 8.5470], [47.3965, 8.5440]],
                "version": 1,
            }
        ],
        "version": 2,
    },
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 3,
        "globalPlanAltitudeMode": 1,
        "hoverSpeed": 5,
        "items": [
            {
                "AMSLAltAboveTerrain": None,
                "Altitude": 20,
                "AltitudeMode": 1,
                "autoContinue": True,
                "command": 22,
                "doJumpId": 1,
                "frame": 3,
                "params": [0, 0, 0, None, 47.3978, 8.5455, 20],
                "type": "SimpleItem",
            },
            {
                "AMSLAltAboveTerrain": None,
                "Altitude": 25,
                "AltitudeMode": 1,
                "autoContinue": True,
                "command": 16,
                "doJumpId": 2,
                "frame": 3,
                "params": [0, 0, 0, None, 47.3982, 8.5460, 25],
                "type": "SimpleItem",
            },
            {
                "TransectStyleComplexItem": {
                    "CameraCalc": {
                        "AdjustedFootprintFrontal": 25,
                        "AdjustedFootprintSide": 25,
                        "CameraName": "Manual (no camera specs)",
                        "DistanceToSurface": 30,
                        "DistanceToSurfaceRelative": True,
                        "version": 1,
                    },
                    "CameraShots": 4,
                    "CameraTriggerInTurnAround": True,
                    "FollowTerrain": False,
                    "HoverAndCapture": False,
                    "Items": [
                        {
                            "autoContinue": True,
                            "command": 16,
                            "doJumpId": 3,
                            "frame": 3,
                            "params": [0, 0, 0, None, 47.3985, 8.5450, 30],
                            "type": "SimpleItem",
                        },
                        {
                            "autoContinue": True,
                            "command": 206,
                            "doJumpId": 4,
                            "frame": 2,
                            "params": [25, 0, 1, 0, 0, 0, 0],
                            "type": "SimpleItem",
                        },
                        {
                            "autoContinue": True,
                            "command": 16,
                            "doJumpId": 5,
                            "frame": 3,
                            "params": [0, 0, 0, None, 47.3985, 8.5465, 30],
                            "type": "SimpleItem",
                        },
                        {
                            "autoContinue": True,
                            "command": 206,
                            "doJumpId": 6,
                            "frame": 2,
                            "params": [0, 0, 1, 0, 0, 0, 0],
                            "type": "SimpleItem",
                        },
                    ],
                    "Refly90Degrees": False,
                    "TurnAroundDistance": 10,
                    "VisualTransectPoints": [[47.3985, 8.5450], [47.3985, 8.5465]],
                    "version": 1,
                },
                "angle": 90,
                "complexItemType": "survey",
                "entryLocation": 0,
                "flyAlternateTransects": False,
                "polygon": [[47.3988, 8.5448], [47.3988, 8.5467], [47.3982, 8.5467], [47.3982, 8.5448]],
                "type": "ComplexItem",
                "version": 4,
            },
            {
                "autoContinue": True,
                "command": 20,
                "doJumpId": 7,
                "frame": 2,
                "params": [0, 0, 0, 0, 0, 0, 0],
                "type": "SimpleItem",
            },
        ],
        "plannedHomePosition": [47.3977419, 8.545594, 487.989],
        "vehicleType": 2,
        "version": 2,
    },
    "rallyPoints": {"points": [[47.39760401, 8.5509154, 50]], "version": 2},
    "version": 1,
}


def test_a_plan_written_by_qgroundcontrol_imports(tmp_path):
    path = tmp_path / "qgc.plan"
    path.write_text(json.dumps(QGC_WRITTEN, indent=4))
    b = read_plan(path)
    assert [it.command for it in b.items] == [22, 16, 16, 206, 16, 206, 20]
    assert math.isnan(b.items[0].param4) and b.items[0].z == 20.0
    assert b.items[3].param1 == 25.0 and b.items[3].frame == 2
    assert b.home == (47.3977419, 8.545594, 487.989)
    assert len(b.fence_polygons[0].vertices) == 4 and b.fence_circles[0].radius_m == 250.5
    assert b.rally_points == [(47.39760401, 8.5509154, 50.0)]
    assert b.firmware_type == 3 and b.ground_station == "QGroundControl"
    # and it goes on the wire
    msgs = mission_item_int_messages(b.items, 1, 1)
    assert msgs[1].x == 473982000 and msgs[1].y == 85460000 and msgs[3].x == 0


def test_structure_scan_complex_item_is_refused_clearly(tmp_path):
    data = json.loads(json.dumps(QGC_WRITTEN))
    data["mission"]["items"][2] = {
        "complexItemType": "StructureScan",
        "type": "ComplexItem",
        "version": 3,
        "polygon": [[47.39, 8.54], [47.39, 8.55], [47.38, 8.55]],
        "Layers": 2,
    }
    path = tmp_path / "scan.plan"
    path.write_text(json.dumps(data))
    with pytest.raises(PlanFileError, match=r"mission.items\[2\]: complex item 'StructureScan'"):
        read_plan(path)


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("{not json", "not valid JSON at line 1"),
        (json.dumps({"fileType": "Mission"}), "fileType is 'Mission'"),
        (
            json.dumps(
                {
                    "fileType": "Plan",
                    "mission": {
                        "items": [{"type": "SimpleItem", "command": 16}],
                        "plannedHomePosition": [1, 2, 3],
                    },
                }
            ),
            r"mission.items\[0\]: missing 'frame'",
        ),
        (
            json.dumps(
                {
                    "fileType": "Plan",
                    "mission": {
                        "items": [
                            {
                                "type": "SimpleItem",
                                "command": 16,
                                "frame": 3,
                                "params": [0, 0, 0, 0, "a", 0, 0],
                            }
                        ],
                        "plannedHomePosition": [1, 2, 3],
                    },
                }
            ),
            r"mission.items\[0\].params\[4\]: expected a number",
        ),
        (
            json.dumps({"fileType": "Plan", "mission": {"items": [], "plannedHomePosition": [1, 2]}}),
            "plannedHomePosition",
        ),
    ],
)
def test_malformed_plans_name_the_entry(tmp_path, text, expect):
    path = tmp_path / "bad.plan"
    path.write_text(text)
    with pytest.raises(PlanFileError, match=expect) as exc:
        read_plan(path)
    assert str(path) in str(exc.value)


def test_waypoints_file(tmp_path):
    b = _bundle()
    path = write_waypoints(b, tmp_path / "m.waypoints")
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    assert lines[1].split("\t")[:4] == ["0", "1", "0", "16"]  # home, ArduPilot's item 0
    assert all(len(ln.split("\t")) == 12 for ln in lines[1:])
    home, items = read_waypoints(path)
    assert home == HOME
    assert [it.command for it in items] == [it.command for it in b.items]
    assert items[4].x == b.items[4].x and items[4].z == b.items[4].z
    assert items[0].param4 == 0.0  # unset yaw written as 0


def test_mission_item_int_scaling_and_wire_equivalence():
    wp = MissionItem(
        mavlink.MAV_CMD_NAV_WAYPOINT, 3, 1.0, 0.0, 0.0, NAN, 40.81945678901234, -73.94987654321, 3.25
    )
    f = to_int_fields(wp)
    assert f["x"] == 408194568 and f["y"] == -739498765 and f["z"] == 3.25
    back = from_int_fields(type("M", (), f)())
    assert abs(back.x - wp.x) < 1e-7 and back.command == wp.command and math.isnan(back.param4)
    assert same_on_wire(wp, back)
    gimbal = MissionItem(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 2, 90.0, 0.0, NAN, NAN, 16.0, 0.0, 0.0)
    assert to_int_fields(gimbal)["x"] == 16  # MAV_FRAME_MISSION: param5 unscaled (flags)
    msgs = mission_item_int_messages([wp, gimbal], 1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    assert [m.seq for m in msgs] == [0, 1] and msgs[0].current == 1
    assert msgs[0].get_type() == "MISSION_ITEM_INT"
