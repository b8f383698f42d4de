"""Inspection mission planning, QGroundControl .plan files, and flying over MAVLink.

from flight import load_structure, sim_stereo_camera, FlightConfig, plan_inspection
plan = plan_inspection(load_structure("structure.yaml"), sim_stereo_camera(), FlightConfig())
plan.save("out/mission.plan")           # .plan per sortie, .waypoints, coverage PNG + CSV

from flight.link import VehicleLink, MissionRunner, load_sorties
link = VehicleLink.connect("udpin:0.0.0.0:14550")
MissionRunner(link, load_sorties("out/mission.plan"), structure, FlightConfig()).run()
"""

from flight.camera import PlanningCamera, camera_from_name, inspection_20mp_camera, sim_stereo_camera
from flight.config import FlightConfig, LinkConfig, PlannerConfig, VehicleConfig
from flight.mission.checks import clearance_problems, fence_problems, flight_path
from flight.mission.items import FenceCircle, FencePolygon, MissionItem, PlanBundle
from flight.mission.mavlink_items import mission_item_int_messages
from flight.mission.qgc_plan import PlanFileError, read_plan, write_plan
from flight.mission.waypoints import read_waypoints, write_waypoints
from flight.planner.context import PlanningError
from flight.planner.coverage import CoverageReport
from flight.planner.plan import InspectionPlan, plan_inspection
from flight.structure import Anchor, Element, Structure, StructureError, load_structure, structure_from_dict

__all__ = [
    "Anchor",
    "CoverageReport",
    "Element",
    "FenceCircle",
    "FencePolygon",
    "FlightConfig",
    "InspectionPlan",
    "LinkConfig",
    "MissionItem",
    "PlanBundle",
    "PlanFileError",
    "PlannerConfig",
    "PlanningCamera",
    "PlanningError",
    "Structure",
    "StructureError",
    "VehicleConfig",
    "camera_from_name",
    "clearance_problems",
    "fence_problems",
    "flight_path",
    "inspection_20mp_camera",
    "load_structure",
    "mission_item_int_messages",
    "plan_inspection",
    "read_plan",
    "read_waypoints",
    "sim_stereo_camera",
    "structure_from_dict",
    "write_plan",
    "write_waypoints",
]
