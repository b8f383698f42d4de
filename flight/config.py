"""Typed configuration of the planner, the vehicle's energy model, and the link, with defaults
that work for the simulator's quadrotor and camera. All of it loads from one YAML file:

    planner: {gsd_mm: 3.0, min_clearance_m: 1.0, ...}
    vehicle: {battery_capacity_mah: 5000, ...}
    link: {item_timeout_s: 1.0, ...}

Part of a structure: `planner.elements` selects elements by name, shell pattern or kind
(`[pier1]`, `["pier*"]`, `[girder]`), `planner.faces` their faces (`walls`, `underside`, the
compass direction a wall faces: `north` .. `west` or `+x` .. `-y`, or surface names like
`pier1.wall*`, `deck.underside`), `planner.heights_m` a band of heights (world z, m). The rest
of the structure is still avoided.

Presets (`planner: {preset: demo}`, `bridgescan plan --preset demo`; fields given beside a
preset override it):

- `full` (the default): every surface of the structure.
- `demo`: the end-to-end demo's short flight (in the SITL on the sim's default bridge: 123 s
  armed, 120 s airborne, 114 m flown, 2640 stereo pairs at 20 Hz; `bridgescan simulate --preset
  demo`): the four faces of pier1 from the ground to 2.6 m up (its foot too, where it meets
  the ground), in four structure-scan loops at 1.5 m/s (the lowest at 0.51 m, just above the
  altitude limit), and the first loop flown again at the end, so the flight sees its start
  again and loop closure has something to close (each loop also comes back round
  to where it began, 0.7 m lower). An underside pass does not fit in that time: the cap's
  underside is 5 m up, and the deck's 7 m.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class VehicleConfig(_Model):
    """Energy and kinematics of the vehicle, for flight time, energy and sortie splitting.

    Power model (multirotor at inspection speeds): P(v, v_z) = hover_power_w * (1 + k_v v^2)
    + m g max(v_z, 0) / climb_efficiency. The usable energy of one sortie is the battery's
    energy (capacity x cells x nominal cell voltage) less the reserve fraction. Defaults: the
    simulator's 1.6 kg quadrotor with a 4S 5000 mAh battery.
    """

    mass_kg: float = Field(1.6, gt=0)
    battery_capacity_mah: float = Field(5000.0, gt=0)  # ArduPilot BATT_CAPACITY
    battery_cells: int = Field(4, ge=1)
    cell_nominal_v: float = Field(3.7, gt=0)
    reserve_fraction: float = Field(0.3, ge=0.0, lt=1.0)  # land with at least this much left
    hover_power_w: float = Field(190.0, gt=0)
    speed_power_coeff_per_m2_s2: float = Field(0.01, ge=0.0)  # k_v
    climb_efficiency: float = Field(0.6, gt=0.0, le=1.0)
    accel_m_s2: float = Field(1.0, gt=0)  # for the time lost stopping at sharp turns
    climb_speed_m_s: float = Field(1.0, gt=0)
    descent_speed_m_s: float = Field(0.7, gt=0)
    yaw_rate_deg_s: float = Field(45.0, gt=0)
    mission_item_limit: int = Field(700, ge=10)  # items the autopilot stores (ArduPilot, 2 MB boards)

    @property
    def battery_energy_wh(self) -> float:
        return self.battery_capacity_mah / 1000.0 * self.battery_cells * self.cell_nominal_v

    @property
    def usable_energy_wh(self) -> float:
        return self.battery_energy_wh * (1.0 - self.reserve_fraction)


PLANNER_PRESETS: dict[str, dict[str, Any]] = {
    "full": {},
    "demo": {
        "elements": ["pier1"],
        "faces": ["walls"],
        "heights_m": (0.0, 2.6),
        "revisit_first_layer": True,
        "inspection_speed_m_s": 1.5,
        "corner_step_deg": 45.0,
        "gap_fill": False,
    },
}


class PlannerConfig(_Model):
    """What to achieve and the rules to keep while planning an inspection."""

    preset: str = "full"  # PLANNER_PRESETS: defaults for the other fields (those given override it)
    # what to inspect (None: everything with inspect: true); see the module docstring
    elements: list[str] | None = None
    faces: list[str] | None = None
    heights_m: tuple[float, float] | None = None  # only what lies between these heights (world z)

    # image quality: target GSD (standoff = standoff_fraction * gsd * f), or a fixed standoff.
    # The GSD is the worst pixel footprint through the lens distortion; a barrel lens's edge pixels
    # are coarser, so flying a little closer than gsd * f leaves more of each image sharp enough
    # (the sim camera at 3 mm/px: 1.17 m, about 1.05 x 1.05 m of each image, against 0.67 x 0.65 m
    # at 1.30 m). The overlaps are of that sharp part.
    gsd_mm: float | None = Field(3.0, gt=0)
    standoff_m: float | None = Field(None, gt=0)
    standoff_fraction: float = Field(0.85, gt=0.1, le=1.0)
    front_overlap: float = Field(0.7, ge=0.0, lt=1.0)
    side_overlap: float = Field(0.3, ge=0.0, lt=1.0)
    max_incidence_deg: float = Field(60.0, gt=0.0, lt=90.0)
    min_views: int = Field(2, ge=1)
    # safety
    min_clearance_m: float = Field(1.0, gt=0)  # from the structure, every waypoint and segment
    transit_clearance_m: float = Field(2.0, gt=0)  # preferred clearance on transits
    tracking_margin_m: float = Field(0.3, ge=0.0)  # kept on top of min_clearance from what is not being
    # imaged and on transits, for the vehicle's tracking error (stops overshoot by a few decimetres)
    acceptance_radius_m: float = Field(0.3, gt=0.0)  # NAV_WAYPOINT param2 (and ArduPilot's WPNAV_RADIUS)
    min_altitude_m: float = Field(0.5, ge=0.0)  # above the ground or water
    max_altitude_m: float = Field(30.0, gt=0)  # above home; also the fence ceiling
    fence_margin_m: float = Field(5.0, ge=0.0)  # fence polygon around the flown path
    # flying
    inspection_speed_m_s: float = Field(1.0, gt=0)
    transit_speed_m_s: float = Field(2.0, gt=0)
    fast_transit_min_m: float = Field(6.0, ge=0.0)  # shorter transits stay at inspection speed
    takeoff_altitude_m: float = Field(2.0, gt=0)
    settle_s: float = Field(1.0, ge=0.0)  # hold at the start of each pass (yaw and gimbal settle)
    home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # take-off point in the world frame
    # structure scan (QGroundControl's Structure Scan)
    start_from_top: bool = False
    revisit_first_layer: bool = False  # fly each scan's first layer again at its end (loop closure)
    entrance_altitude_m: float | None = Field(None, gt=0)  # enter and leave each element scan from here
    corner_step_deg: float = Field(30.0, gt=1.0, le=90.0)  # arc waypoints around convex corners
    pass_extension_fraction: float = Field(0.25, ge=0.0)  # passes run past face ends by this x footprint
    # analysis and search
    cell_size_m: float = Field(0.25, gt=0.01)
    min_underside_gap_m: float = Field(1.0, ge=0.0)  # undersides closer to the ground are not targets
    gap_fill: bool = True
    gap_fill_max_passes: int = Field(150, ge=0)
    transit_grid_m: float = Field(0.5, gt=0.05)
    clearance_sample_m: float = Field(0.05, gt=0.001)
    # mission items
    firmware: Literal["ardupilot", "px4"] = "ardupilot"
    gimbal_command: Literal["gimbal_manager", "mount_control"] = "gimbal_manager"
    corner_pointing: Literal["yaw", "roi"] = "yaw"
    capture_command: Literal["trigger_distance", "image_start_capture"] = "trigger_distance"
    end_action: Literal["land", "rtl"] = "land"

    @model_validator(mode="before")
    @classmethod
    def _apply_preset(cls, data: Any) -> Any:
        if not isinstance(data, dict) or "preset" not in data:
            return data
        name = data["preset"]
        if name not in PLANNER_PRESETS:
            raise ValueError(f"preset: unknown '{name}' (presets: {', '.join(PLANNER_PRESETS)})")
        return {**PLANNER_PRESETS[name], **data}

    @classmethod
    def from_preset(cls, name: str, **fields: Any) -> PlannerConfig:
        """The preset's configuration, with `fields` on top."""
        return cls.model_validate({"preset": name, **fields})

    @model_validator(mode="after")
    def _gsd_or_standoff(self) -> PlannerConfig:
        if self.gsd_mm is None and self.standoff_m is None:
            raise ValueError("give gsd_mm or standoff_m")
        if self.transit_clearance_m < self.min_clearance_m:
            raise ValueError(
                f"transit_clearance_m ({self.transit_clearance_m}) must be at least min_clearance_m "
                f"({self.min_clearance_m})"
            )
        return self


class LinkConfig(_Model):
    """MAVLink link behaviour (timeouts and retries of the mission protocol, heartbeat watch)."""

    source_system: int = Field(255, ge=1, le=255)
    source_component: int = Field(190, ge=0, le=255)  # MAV_COMP_ID_MISSIONPLANNER
    connect_timeout_s: float = Field(30.0, gt=0)
    heartbeat_timeout_s: float = Field(3.0, gt=0)  # link lost after this long without a heartbeat
    item_timeout_s: float = Field(1.0, gt=0)  # wait for each protocol reply before re-sending
    max_retries: int = Field(15, ge=0)  # re-sends of one protocol message before giving up
    command_timeout_s: float = Field(2.0, gt=0)
    telemetry_rate_hz: float = Field(10.0, gt=0)
    ardupilot_set_params: bool = True  # set WP_YAW_BEHAVIOR=0 so CONDITION_YAW holds over waypoints
    preflight_min_battery_pct: float = Field(90.0, ge=0, le=100)
    preflight_min_satellites: int = Field(6, ge=0)
    abort_mode: str = "RTL"  # the mode Ctrl-C switches to
    # The vehicle stands on the plan's take-off point: fly the plan relative to the home the
    # vehicle itself reports (moved by the offset between the two), so its GPS bias at take-off
    # does not push the path towards the structure. Off: fly the plan's absolute coordinates.
    relative_to_home: bool = True
    land_timeout_s: float = Field(300.0, gt=0)


class FlightConfig(_Model):
    planner: PlannerConfig = Field(default_factory=PlannerConfig)
    vehicle: VehicleConfig = Field(default_factory=VehicleConfig)
    link: LinkConfig = Field(default_factory=LinkConfig)

    @classmethod
    def from_yaml(cls, path: Path | str) -> FlightConfig:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except OSError as exc:
            raise ValueError(f"{path}: cannot read config ({exc.strerror})") from exc
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML: {exc}") from exc
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            problems = "; ".join(
                f"{'.'.join(str(p) for p in e['loc'])}: {e['msg'].removeprefix('Value error, ')}"
                for e in exc.errors()
            )
            raise ValueError(f"{path}: {problems}") from None

    def to_yaml(self, path: Path | str) -> None:
        Path(path).write_text(yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False))
