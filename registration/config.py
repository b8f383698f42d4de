"""Settings of registration (pydantic, loadable from YAML). Lengths in m, angles in rad."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field

from registration.stereo import StereoConfig


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class DepthConfig(_Model):
    """Where per-frame depth comes from. 'stereo' is the real path; 'groundtruth' (simulated logs
    only) isolates registration from stereo errors in tests and benchmarks."""

    source: Literal["stereo", "groundtruth"] = "stereo"
    stereo: StereoConfig = Field(default_factory=StereoConfig)
    min_depth_m: float = Field(0.6, gt=0.0)  # the SGBM disparity range reaches down to this
    max_depth_m: float = Field(4.0, gt=0.0)  # farther depth is left out of the map (too coarse)
    min_confidence: float = Field(0.2, ge=0.0, le=1.0)  # stereo pixels below are not fused
    frame_step: int = Field(1, ge=1)  # use every n-th stereo pair


class FusionConfig(_Model):
    """TSDF fusion in an open3d VoxelBlockGrid; the surface is extracted as a triangle mesh whose
    vertices are the map's surface cells."""

    voxel_m: float = Field(0.01, gt=0.0)
    sdf_trunc_voxels: float = Field(4.0, gt=1.0)
    block_resolution: int = Field(8, ge=4)
    block_count: int = Field(60000, ge=1000)
    min_weight: float = Field(2.0, ge=0.0)  # vertices seen by fewer (weighted) frames are dropped
    min_component_vertices: int = Field(200, ge=0)  # small floating mesh pieces are dropped


class VoteConfig(_Model):
    """The multi-view vote: per view, each surface cell takes the mean class probabilities of the
    pixels that hit it; across views the per-view means are averaged (CSSC paper)."""

    pixel_step: int = Field(2, ge=1)  # rays are cast on this pixel grid
    min_views: int = Field(2, ge=1)  # cells seen in fewer views are not decided
    thresholds: dict[str, float] = Field(default_factory=lambda: {"crack": 0.5, "spalling": 0.5})
    max_incidence_rad: float = Field(1.2, gt=0.0)  # grazing views are not counted
    max_range_m: float = Field(4.0, gt=0.0)
    crack_min_fraction: float = Field(0.3, gt=0.0, le=1.0)  # share of views with crack pixels on a cell


class RegionConfig(_Model):
    """Grouping decided cells into defect regions (connected over mesh edges, then merged)."""

    merge_gap_m: dict[str, float] = Field(default_factory=lambda: {"crack": 0.03, "spalling": 0.02})
    min_area_m2: dict[str, float] = Field(default_factory=lambda: {"crack": 0.0, "spalling": 0.0006})
    min_cells: dict[str, int] = Field(default_factory=lambda: {"crack": 4, "spalling": 6})
    min_crack_length_m: float = Field(0.05, ge=0.0)


class MeasureConfig(_Model):
    """Measurements of one region."""

    ring_inner_m: float = Field(0.015, ge=0.0)  # the surrounding surface starts this far outside
    ring_outer_m: float = Field(0.08, gt=0.0)  # ... and ends here (RANSAC plane fit)
    ransac_threshold_m: float = Field(0.003, gt=0.0)
    ransac_iterations: int = Field(200, ge=10)
    # Spall extent: 'depression' = the cells below the surrounding plane near the voted cells (the
    # classifier's windows are coarser than the spall); 'votes' = the voted cells (fine evidence).
    spall_extent: Literal["votes", "depression"] = "depression"
    spall_floor_m: float = Field(0.003, ge=0.0)  # depth below the plane that counts as depressed
    spall_search_m: float = Field(0.06, ge=0.0)  # the depression is searched this far around the votes
    raster_m: float = Field(0.004, gt=0.0)  # outline and crack skeleton raster on the region's plane
    crack_spur_m: float = Field(0.025, ge=0.0)  # skeleton side branches shorter than this are spurs
    width_views: int = Field(3, ge=1)  # crack width from this many best views
    crack_seg_block_px: int = Field(15, ge=3)  # black-hat size for crack pixels in crack windows
    crack_seg_k_sigma: float = Field(3.0, gt=0.0)


class GeometricConfig(_Model):
    """Depth-edge detector after the sidewalk trip-hazard system (Canny seeds on the depth image,
    region growing over similar depth, a depth step marks a true edge)."""

    canny_low: float = Field(20.0, gt=0.0)  # on depth scaled to `canny_mm_per_level`
    canny_high: float = Field(50.0, gt=0.0)
    canny_mm_per_level: float = Field(0.5, gt=0.0)  # depth quantisation for Canny (mm per grey level)
    similarity_m: float = Field(0.003, gt=0.0)  # region growing: neighbours within this depth join
    step_m: float = Field(0.006, gt=0.0)  # a depth step above this across an edge is a true edge
    radius_px: int = Field(50, ge=1)  # region growing stays within this radius of the seed
    slit_max_width_px: int = Field(3, ge=0)  # gaps between parallel edges narrower than this are slits
    smooth_px: int = Field(5, ge=1)  # median filter (3 or 5) of the depth image before Canny
    smooth_passes: int = Field(2, ge=0)
    min_edge_pixels: int = Field(10, ge=1)  # edge components smaller than this are dropped
    sobel_threshold_m_per_px: float = Field(0.003, gt=0.0)  # baseline: |grad z| above this is an edge


class GeorefConfig(_Model):
    """WGS84 of the world origin: from meta.yaml's anchor, else the mission's home, else these."""

    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None


class RegistrationConfig(_Model):
    depth: DepthConfig = Field(default_factory=DepthConfig)
    fusion: FusionConfig = Field(default_factory=FusionConfig)
    vote: VoteConfig = Field(default_factory=VoteConfig)
    regions: RegionConfig = Field(default_factory=RegionConfig)
    measure: MeasureConfig = Field(default_factory=MeasureConfig)
    geometric: GeometricConfig = Field(default_factory=GeometricConfig)
    georef: GeorefConfig = Field(default_factory=GeorefConfig)
    camera: str = "cam0"
    right_camera: str = "cam1"
    pose_tolerance_ns: int = Field(30_000_000, ge=0)  # frames this far outside the trajectory are skipped

    @classmethod
    def from_yaml(cls, path: Path | str) -> RegistrationConfig:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read registration settings: {exc}") from exc
        try:
            return cls.model_validate(data)
        except Exception as exc:
            raise ValueError(f"{path}: invalid registration settings: {exc}") from exc

    def to_yaml(self, path: Path | str) -> None:
        Path(path).write_text(yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False))
