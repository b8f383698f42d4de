"""Typed description of a simulated bridge world (pydantic, YAML round trip).

`WorldConfig()` is the default bridge; `WorldConfig.for_seed(s)` varies the
dimensions, the lighting and (through `seed`) textures and defect placement.
Lengths in m, angles in rad, brightness in relative units (sun irradiance 1).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class Anchor(_Model):
    """WGS84 position of the world origin (the take-off point)."""

    lat_deg: float = 40.8194
    lon_deg: float = -73.9499
    alt_m: float = 20.0


class BridgeGeometry(_Model):
    """A girder bridge along world x: deck slab on girders, piers with caps, two abutments.

    The default is a short three-span twin-girder bridge that a drone with the simulator's
    camera can inspect: two deep edge girders (no deck overhang) leave a 5.3 m wide bay under
    the deck to fly in, wall piers with hammerhead caps flush with them along the bridge, and
    a diaphragm between the girders over every cap (as precast girder bridges have at their
    supports), so no narrow slot or shallow overhang hides concrete from the camera. What is
    left unreachable at 3 mm/px with 1 m clearance is the strip of about 0.5 m along every
    re-entrant corner (web and deck, diaphragm and deck, abutment and deck)."""

    center_x_m: float = 8.0  # the take-off point (origin) lies south-west of the bridge, on dry ground
    south_edge_y_m: float = 6.0  # deck edge nearest the origin
    length_m: float = Field(22.0, gt=4.0)  # deck length between the abutment faces
    width_m: float = Field(6.5, gt=2.0)
    deck_thickness_m: float = Field(0.25, gt=0.05)
    deck_underside_z_m: float = Field(7.0, gt=1.0)
    n_piers: int = Field(2, ge=1, le=6)  # spans = n_piers + 1, equal lengths
    n_girders: int = Field(2, ge=2, le=8)
    girder_width_m: float = Field(0.6, gt=0.05)
    girder_depth_m: float = Field(1.2, gt=0.05)
    deck_overhang_m: float = Field(0.0, ge=0.0)  # deck edge beyond the outer girder faces
    diaphragms: bool = True  # cross beams between the girders over every pier cap (cap length, girder depth)
    pier_length_x_m: float = Field(0.9, gt=0.1)  # along the bridge
    pier_width_y_m: float = Field(4.0, gt=0.1)  # across the bridge
    cap_length_x_m: float = Field(0.9, gt=0.1)  # the cap is flush with the pier along the bridge
    cap_width_y_m: float = Field(6.5, gt=0.1)  # and carries both girders (flush with their outer faces)
    cap_depth_m: float = Field(0.8, gt=0.05)
    abutment_length_x_m: float = Field(1.5, gt=0.1)
    abutment_extra_width_m: float = Field(0.0, ge=0.0)  # abutment wider than the deck by this much
    ground_half_size_m: float = Field(45.0, gt=5.0)
    channel_width_m: float = Field(4.4, ge=0.0)  # stream across under the middle span (0: none)
    channel_depth_m: float = Field(0.8, gt=0.0)
    channel_bank_m: float = Field(0.8, gt=0.0)
    water_level_z_m: float = -0.3


class TextureConfig(_Model):
    """Procedural concrete: resolution of the baked textures and the strength of each layer."""

    texel_m: float = Field(0.002, gt=0.0002)  # concrete texel (about the GSD at 1 m with the default camera)
    lightmap_texel_m: float = Field(0.05, gt=0.001)
    ground_texel_m: float = Field(0.004, gt=0.0005)
    ground_tile_m: float = Field(6.0, gt=0.1)  # ground and water textures repeat with this period
    ground_lightmap_texel_m: float = Field(0.25, gt=0.01)
    road_tile_m: float = Field(1.0, gt=0.05)
    rebar_tile_m: float = Field(0.25, gt=0.01)
    rebar_texel_m: float = Field(0.001, gt=0.0001)
    base_albedo: float = Field(0.55, gt=0.0, lt=1.0)
    albedo_spread: float = Field(0.06, ge=0.0)  # element-to-element variation of the base albedo
    noise_contrast: float = Field(0.16, ge=0.0)  # multi-scale noise (relative albedo)
    aggregate_contrast: float = Field(0.22, ge=0.0)
    aggregate_size_m: float = Field(0.008, gt=0.0)
    pore_density: float = Field(0.03, ge=0.0, le=1.0)  # fraction of surface in small bug holes
    stain_contrast: float = Field(0.25, ge=0.0)
    weathering_contrast: float = Field(0.15, ge=0.0)  # vertical streaks on vertical faces
    formwork_panel_m: tuple[float, float] = (2.44, 1.22)  # plywood panels (u, v)
    formwork_joint_width_m: float = Field(0.004, gt=0.0)
    formwork_joint_contrast: float = Field(0.12, ge=0.0)
    tie_hole_spacing_m: tuple[float, float] = (0.61, 0.61)
    tie_hole_diameter_m: float = Field(0.025, gt=0.0)
    crack_interior_albedo_ratio: float = Field(0.12, ge=0.0, le=1.0)  # radiance inside a crack / around it
    crack_margin_width_factor: float = Field(2.5, ge=1.0)  # darker margin along a crack, x its width
    crack_margin_darkening: float = Field(0.3, ge=0.0, le=1.0)


class LightingConfig(_Model):
    sun_azimuth_rad: float = (
        -2.0
    )  # direction to the sun, ENU angle from east counter-clockwise (-2.0: south-south-west)
    sun_elevation_rad: float = Field(0.75, gt=0.0, lt=np.pi / 2)
    sun_irradiance: float = Field(1.0, ge=0.0)
    sky_irradiance: float = Field(0.35, ge=0.0)  # diffuse sky on a horizontal, unoccluded surface
    ground_albedo: float = Field(0.25, ge=0.0, le=1.0)  # for the light bounced up under the deck
    sky_rays: int = Field(24, ge=4)  # per lightmap texel (sky visibility and bounce)


class DefectConfig(_Model):
    """How many defects of which sizes. Sizes are drawn per defect in the given ranges."""

    n_cracks: int = Field(18, ge=0)
    n_fine_cracks: int = Field(5, ge=0)  # below the detection limit at 1.5 m (< 1 mm wide)
    crack_width_m: tuple[float, float] = (0.001, 0.005)
    fine_crack_width_m: tuple[float, float] = (0.0002, 0.0008)
    crack_length_m: tuple[float, float] = (0.3, 2.0)
    crack_max_branches: int = Field(3, ge=0)
    n_spalls: int = Field(12, ge=0)
    n_small_spalls: int = Field(4, ge=0)  # below the detection limit at 1.5 m (< 5 cm across)
    spall_extent_m: tuple[float, float] = (0.06, 0.6)
    small_spall_extent_m: tuple[float, float] = (0.03, 0.045)
    spall_depth_m: tuple[float, float] = (0.005, 0.06)
    spall_mesh_step_m: tuple[float, float] = (0.002, 0.008)  # vertex spacing of the depression (min, max)
    rebar_cover_m: tuple[float, float] = (0.03, 0.045)
    rebar_diameter_m: tuple[float, float] = (0.012, 0.02)
    rebar_spacing_m: tuple[float, float] = (0.15, 0.25)
    min_rebar_spalls: int = Field(1, ge=0)  # the largest spalls are made deep enough to bare this many
    n_stains: int = Field(14, ge=0)
    n_markings: int = Field(4, ge=0)
    edge_margin_m: float = Field(0.12, ge=0.0)  # keep defects this far from face edges
    on_elements: tuple[str, ...] = ("pier", "pier_cap", "girder", "deck", "abutment")
    # Defects go where a drone can image them (the planner's rules, flight/config.py): from a
    # viewpoint this high above the surface, straight out or this far to a side (an oblique view
    # that still holds 3 mm/px with the sim camera), keeping this clearance from every element
    # and the minimum altitude above the ground and water. Re-entrant corners' strips are left out.
    inspection_height_m: float = Field(1.1, gt=0.0)
    inspection_offset_m: float = Field(0.5, ge=0.0)
    inspection_clearance_m: float = Field(1.05, gt=0.0)
    inspection_min_altitude_m: float = Field(0.5, ge=0.0)


class WorldConfig(_Model):
    name: str = "default-bridge"
    seed: int = 0  # textures, defects, distractors
    anchor: Anchor = Field(default_factory=Anchor)
    bridge: BridgeGeometry = Field(default_factory=BridgeGeometry)
    texture: TextureConfig = Field(default_factory=TextureConfig)
    lighting: LightingConfig = Field(default_factory=LightingConfig)
    defects: DefectConfig = Field(default_factory=DefectConfig)

    @classmethod
    def for_seed(cls, seed: int, **overrides) -> WorldConfig:
        """The default world for seed 0; other seeds vary dimensions and lighting as well, within
        what keeps the bridge inspectable (two girders with a bay wide enough to fly in, caps
        flush with the piers along the bridge and with the girders across it, no overhang)."""
        cfg = cls(seed=int(seed), **overrides)
        if seed == 0:
            return cfg
        rng = np.random.default_rng([int(seed), 0x9E3779B9])
        b = cfg.bridge
        length = float(rng.uniform(20.0, 24.0))
        width = float(rng.uniform(6.0, 7.5))
        pier_length = float(rng.uniform(0.8, 1.2))
        cfg.bridge = b.model_copy(
            update={
                "length_m": length,
                "width_m": width,
                "deck_underside_z_m": float(rng.uniform(6.6, 7.6)),
                "deck_thickness_m": float(rng.uniform(0.2, 0.3)),
                "girder_depth_m": float(rng.uniform(1.0, 1.4)),
                "girder_width_m": float(rng.uniform(0.5, 0.7)),
                "pier_length_x_m": pier_length,
                "pier_width_y_m": float(rng.uniform(0.55, 0.7) * width),
                "cap_length_x_m": pier_length,
                "cap_width_y_m": width,
                "cap_depth_m": float(rng.uniform(0.6, 1.0)),
                "channel_width_m": float(rng.uniform(2.5, 0.9 * length / 3 - 1.5)),
            }
        )
        cfg.lighting = cfg.lighting.model_copy(
            update={
                "sun_azimuth_rad": float(rng.uniform(-np.pi, np.pi)),
                "sun_elevation_rad": float(rng.uniform(0.35, 1.2)),
                "sky_irradiance": float(rng.uniform(0.25, 0.5)),
            }
        )
        return cfg

    # ------------------------------------------------------------------ YAML
    def to_yaml(self, path: Path | str) -> None:
        Path(path).write_text(yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False))

    @classmethod
    def from_yaml(cls, path: Path | str) -> WorldConfig:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except OSError as exc:
            raise ValueError(f"{path}: cannot read world file ({exc.strerror})") from exc
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: not valid YAML: {exc}") from exc
        if isinstance(data, dict) and "world" in data and isinstance(data["world"], dict):
            data = data["world"]  # a full world description (world + elements + defects) holds it here
        try:
            return cls.model_validate(data or {})
        except Exception as exc:
            raise ValueError(f"{path}: invalid world configuration: {exc}") from exc
