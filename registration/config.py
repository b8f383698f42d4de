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
    # farther depth is left out of the map: too coarse (one pixel of disparity spans ~0.4 m at the
    # demo's half-resolution camera at 3 m); fused to 4 m the flown maps were 38-44 mm RMS off the
    # world, to 3 m 26-29 mm, and every defect figure as good or better (README)
    max_depth_m: float = Field(3.0, gt=0.0)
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
    # a view weighs cos(incidence)^this on a cell (registration/vote.py); 0: every view alike
    incidence_weight_exp: float = Field(2.0, ge=0.0)
    max_range_m: float = Field(4.0, gt=0.0)
    crack_min_fraction: float = Field(0.3, gt=0.0, le=1.0)  # share of views with crack pixels on a cell
    spall_min_fraction: float = Field(0.5, gt=0.0, le=1.0)  # mean share of a cell's rays on a cavity
    # in the cavity vote a view also weighs range^-this on a cell (its pixels there; vote.py); off:
    # it helped a spall seen from afar, and widened two smeared ones (README)
    cavity_range_exp: float = Field(0.0, ge=0.0)


class ViewAlignConfig(_Model):
    """Each spall region's views aligned to the map's texture before its cavities are voted again
    (registration/view_align.py)."""

    enabled: bool = True
    margin_px: int = Field(12, ge=2)  # the patch: the region's radius plus `search_m`, plus this
    search_m: float = Field(0.03, ge=0.0)  # the vote again reaches this far beyond the region's cells
    blur_px: float = Field(1.0, ge=0.0)  # the view's patch is blurred like the map's texture (1 cm cells)
    iterations: int = Field(100, ge=1)  # ECC iterations at most
    min_cc: float = Field(0.6, gt=0.0, le=1.0)  # correlation a view's aligned patch needs
    max_shift_m: float = Field(0.06, gt=0.0)  # views moved farther (along the face) are left out
    min_map_share: float = Field(0.9, gt=0.0, le=1.0)  # share of the patch the map must cover
    min_views: int = Field(3, ge=1)  # fewer aligned views: the region stays as voted


DEFAULT_MERGE_GAP_M = 0.02  # RegionConfig.merge_gap for a class not in merge_gap_m


class RegionConfig(_Model):
    """Grouping decided cells into defect regions (connected over mesh edges, then merged)."""

    merge_gap_m: dict[str, float] = Field(default_factory=lambda: {"crack": 0.03, "spalling": 0.02})
    min_area_m2: dict[str, float] = Field(default_factory=lambda: {"crack": 0.0, "spalling": 0.0006})
    min_cells: dict[str, int] = Field(default_factory=lambda: {"crack": 4, "spalling": 6})
    min_crack_length_m: float = Field(0.05, ge=0.0)
    # classes whose groups of fine pixels alone (no cell the vote decided) are not regions
    fine_needs_votes: tuple[str, ...] = ("spalling", "crack")
    # classes whose groups without fine pixels (the classifier's windows alone: no crack line, no
    # cavity in any view) are not regions
    require_fine: tuple[str, ...] = ("spalling", "crack")
    # classes whose region, cut to its fine pixels, must still be voted the class on average (mean
    # probability over its cells >= the class's vote threshold): a dark blob or line at the
    # windows' edge, where the views mostly voted plain concrete, is not a spall or a crack
    cut_needs_mean_vote: tuple[str, ...] = ("spalling", "crack")
    # a crack group's fine pixels farther apart than this are separate cracks (m; None: one crack
    # per group): the classifier's windows join cracks 10-40 cm apart into one group, while one
    # crack's pixels break by 3-5 cm where it narrows
    crack_split_gap_m: float | None = Field(0.08, gt=0.0)

    def merge_gap(self, name: str) -> float:
        """The class's merge gap (m): cells this close join one group; 2 cm for a class not listed."""
        return self.merge_gap_m.get(name, DEFAULT_MERGE_GAP_M)


class CrackWidthConfig(_Model):
    """Crack width from the image (registration/crackwidth.py): the integrated darkening across the
    crack over the interior contrast ('profile', sub-pixel), or twice the distance transform of the
    binary crack pixels ('binary', floored at a pixel; also the fallback)."""

    method: Literal["profile", "binary"] = "profile"
    # Darkening of an open crack's interior against the concrete around it (a shadowed gap: 0.8-0.95);
    # raised to what a crack shows where its core fills a pixel (`contrast_percentile` of the peaks).
    interior_contrast: float = Field(0.85, gt=0.0, le=1.0)
    contrast_percentile: float = Field(90.0, ge=0.0, le=100.0)
    profile_half_px: float = Field(8.0, gt=1.0)  # the profile runs this far either side
    profile_step_px: float = Field(0.25, gt=0.0)
    core_margin_px: float = Field(2.0, ge=0.0)  # the integral runs this far beyond the binary half-width
    min_core_px: float = Field(2.5, gt=0.0)
    min_background_dn: float = Field(10.0, ge=0.0)  # profiles on darker ground are not used
    normal_radius_px: int = Field(4, ge=2)  # skeleton direction from pixels this close
    sample_every_px: int = Field(1, ge=1)
    min_samples: int = Field(5, ge=1)
    image_gamma: float = Field(1.0, gt=0.0)  # grey level to linear radiance: (I / 255)^gamma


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
    # a cavity segmented in the images is outlined by its segmented cells; with a value, it takes the
    # depression's outline (mesh or views) instead where the two overlap this much (intersection
    # over union; 0.7 before). Stereo and the sweep blur that outline; exact depth
    # (`DepthConfig.source` groundtruth) does not, and there 0.7 is as close (README)
    segment_iou: float | None = Field(None, ge=0.0, le=1.0)
    spall_search_m: float = Field(0.06, ge=0.0)  # the depression is searched this far around the votes
    raster_m: float = Field(0.004, gt=0.0)  # outline and crack skeleton raster on the region's plane
    crack_spur_m: float = Field(0.025, ge=0.0)  # skeleton side branches shorter than this are spurs
    # a crack's length: "centreline", its cells' band's trunk and the side branches longer than
    # `crack_branch_radii` half-widths of the band plus the spur (registration/centreline.py); or
    # "skeleton", the whole skeleton less spurs (the previous default: it counts every bump of a
    # wide band's edge, +124% on the demo's crack with the telemetry fixes, README)
    crack_length: Literal["centreline", "skeleton"] = "centreline"
    crack_branch_radii: float = Field(5.0, ge=0.0)
    width_views: int = Field(5, ge=1)  # crack width from this many best views
    crack_width: CrackWidthConfig = Field(default_factory=CrackWidthConfig)
    crack_footprint_px: int = Field(4, ge=1)  # crack pixels this close to the region's projected cells
    # black-hat size for crack pixels in crack windows (px; dark lines narrower than this are
    # found): at least this, grown per view at a fine GSD so the valley element below spans
    # `crack_seg_max_width_m` (15 and 5 px at 1 mm/px and coarser; 31 and 11 px at 0.5 mm/px)
    crack_seg_block_px: int = Field(15, ge=3)
    crack_seg_k_sigma: float = Field(3.0, gt=0.0)
    # a crack is a valley narrower than this share of the block: a black-hat that wide (5 px for
    # 15) recovers at least `crack_seg_valley_share` of its darkening (median over the line);
    # broad stains and weathering streaks are not cracks
    crack_seg_valley_fraction: float = Field(1 / 3, gt=0.0, lt=1.0)
    crack_seg_valley_share: float = Field(0.5, ge=0.0, le=1.0)
    crack_seg_max_width_m: float = Field(0.005, gt=0.0)  # the widest crack the valley test keeps
    # spall pixels in spalling windows (evidence.spall_pixels): dark compact blobs; the region's
    # cells are cut to where views saw them (the windows' union is 2-3x a small spall)
    spall_seg: bool = True
    spall_seg_block_windows: float = Field(1.5, gt=0.0)  # black-hat element, in window widths
    spall_seg_k_sigma: float = Field(3.0, gt=0.0)
    # hysteresis: a cavity above k_sigma grows over the connected pixels above this where it stays
    # compact (None: off; on four flown demos it filled small cavities' walls, and spread one
    # spall over the dark face around it to twice its area: README)
    spall_seg_k_sigma_low: float | None = Field(None, gt=0.0)
    # openings: each cavity found is grown by GrabCut over the rest of its opening (its sunlit
    # wall, its lighter rim; evidence.cavity_openings); a spall region that stands on its dark
    # cells then takes those cells too, no farther out than 0.6 of its radius
    # (regions.with_opening_cells). Off: the dark cores only (README)
    spall_seg_openings: bool = True
    spall_seg_min_size_windows: float = Field(0.16, ge=0.0)  # 4 cm at 0.25 m windows; tie holes 2.5 cm


class SweepConfig(_Model):
    """Plane sweep between two views of the flight (registration/sweep.py) for the spall relief."""

    patch_m: float = Field(0.03, gt=0.0)  # the correlation patch on the plane
    step_m: float = Field(0.002, gt=0.0)  # height step of the sweep
    depth_range_m: float = Field(0.12, gt=0.0)  # swept below the plane (the relief's max_height_m) ...
    height_range_m: float = Field(0.03, gt=0.0)  # ... and above it
    min_score: float = Field(0.6, ge=-1.0, le=1.0)  # cells whose best correlation is lower: unknown
    pairs: int = Field(8, ge=1)  # view pairs per region
    min_baseline_m: float = Field(0.2, gt=0.0)
    max_baseline_m: float = Field(0.6, gt=0.0)
    # where the stereo layers give no extent: the correlation patch blurs a cavity's wall into a
    # slope, so the sweep's edge is taken where the depth reaches this share of the depression's
    edge_fraction: float = Field(0.5, ge=0.0, lt=1.0)
    # box filter of the depth raster (the relief's smooth_px for these layers): a spall's max depth
    # is a high percentile of the heights, which must not follow single noisy cells
    smooth_px: int = Field(3, ge=1)
    # a second sweep with this smaller patch (None: none) within refine_range_m of each cell's
    # first height: the 30 mm patch rounds a small spall's walls and floor off. Oracle scans of
    # seeds 0-3 (bench/registration.py, relief vs relief-single): see the README's figures.
    refine_patch_m: float | None = Field(0.018, gt=0.0)
    refine_range_m: float = Field(0.036, gt=0.0)
    # each pair's large-patch best searched within refine_range_m of the best of all pairs'
    # correlations averaged (multiple-baseline stereo; `sweep.multi_baseline_guide`)
    multi_baseline: bool = True
    # the images' smooth shading removed before the correlation (a Gaussian this wide on the
    # plane, sigma m; 0: not): with the multiple-baseline guide on four flown demo spalls max depth
    # 63 / 39 / 4 / 8% without it, 20 / 3 / 15 / 9% with it (README)
    highpass_m: float = Field(0.03, ge=0.0)
    # the other view's sampling shifted on the plane to align it with the reference view (phase
    # correlation; the pair's relative pose error), by at most this (0: not aligned). On: with
    # the classifier's detections on five flown demos max depth went 22 -> 13%, 31 -> 6%,
    # 37 -> 41%, and stayed on two; on oracle seed 1 4 -> 10%, seed 6 unchanged (README;
    # bench/registration.py's relief-unaligned)
    align_max_m: float = Field(0.05, ge=0.0)
    # where the stereo layers outline the region, the sweep's depth is used only if its pairs'
    # mean depths over it spread (std) within agree_rel of their median + agree_abs_m, or else
    # from the pairs within that band of the median, if they are relief.min_views and
    # agree_min_share of the pairs and no other pair reads it deeper (`sweep.agreeing_layers`);
    # otherwise stereo's: a locally wrong trajectory gives pairs that sweep the flat surface beside
    # it, and weakly textured concrete pairs that match noise
    agree_rel: float = Field(0.3, ge=0.0)
    agree_abs_m: float = Field(0.001, ge=0.0)
    agree_min_share: float = Field(0.5, ge=0.0, le=1.0)
    # a depression the stereo layers outlined (not segmented cells) is stereo's only where stereo
    # resolved it: where its max depth is under this share of the agreeing pairs' over the same
    # extent, the sweep's own depression is the extent (0: stereo's always)
    stereo_resolved_share: float = Field(0.7, ge=0.0, le=1.0)
    # a spall narrower than this many of the finest correlation patch (its widest inscribed disc)
    # is marked `depth_resolved` False: the patch averages its floor with the face and its walls.
    # Oracle scans of seeds 0-7 (README): the three in-scope spalls 33-42 mm wide read 36-39%
    # shallow or 11% deep (volume -29..-81%, +22%); the others, 85 mm and wider, within 14%.
    # The demo flight's 68 mm spall11 is marked too (+20% max depth and volume at d51ac35)
    min_resolved_patches: float = Field(4.0, ge=0.0)


class ReliefConfig(_Model):
    """Spall depth from the per-view depth maps (registration/relief.py): each view's points on a
    raster in the region's plane, levelled on that view's own ring, the median across views."""

    # Measured with SGBM stereo at 1.5 m (three world seeds): for spalls 40-60 mm deep the views
    # give area errors of 1-6% against 11% from the fused mesh; for those ~20 mm deep neither is
    # usable (-20..-90%), the mesh a little less wrong. Off: area, depth and volume from the mesh.
    enabled: bool = True
    # 'stereo': each view's left-right depth gives a layer of heights; 'sweep': the extent from
    # those layers (or the segmented cells), depth and volume from plane sweeps of view pairs
    # 0.2-0.6 m apart (several times the stereo baseline; registration/sweep.py). With the
    # 'groundtruth' depth source, always that depth.
    source: Literal["sweep", "stereo"] = "sweep"
    sweep: SweepConfig = Field(default_factory=SweepConfig)
    views: int = Field(16, ge=1)  # best views of each region used (most rays on it first)
    min_views: int = Field(3, ge=1)
    min_views_per_cell: int = Field(2, ge=1)
    # the stereo layers' extent: where the depth reaches this share of the depression's (0: where
    # it is deeper than `floor_m`), as the sweep's (`SweepConfig.edge_fraction`). Off: at 0.5 one
    # flown 30 mm spall's area went from +46 to +6%, but five of the nine oracle-scan spalls came
    # out 12-59% short (README)
    stereo_edge_fraction: float = Field(0.0, ge=0.0, lt=1.0)
    raster_m: float = Field(0.004, gt=0.0)
    ring_inner_m: float = Field(0.015, ge=0.0)  # the reference ring starts this far out ...
    ring_outer_m: float = Field(0.06, gt=0.0)  # ... and ends here
    ring_iterations: int = Field(1, ge=0)  # the ring is moved out of the depression found this often
    ring_trim_sigma: float = Field(2.5, gt=0.0)
    min_ring_points: int = Field(200, ge=3)
    min_points_per_cell: int = Field(1, ge=1)
    search_m: float = Field(0.06, ge=0.0)  # the depression is searched this far around the region
    max_height_m: float = Field(0.12, gt=0.0)  # points farther from the plane are other surfaces
    floor_m: float = Field(0.003, ge=0.0)  # depth below the plane that counts as depressed
    smooth_px: int = Field(3, ge=1)  # box filter of the depth raster before thresholding
    hole_fill_px: int = Field(2, ge=0)
    close_px: int = Field(1, ge=0)  # morphological closing of the extent
    max_depth_percentile: float = Field(99.0, gt=0.0, le=100.0)
    # ... of the extent's cells at least this far inside its outline (the whole extent where under
    # 10 cells are): the depth near the rim blends in what lies beside it (the sweep's 18 mm
    # correlation patch, smoothing), and a deeper feature there was read as the spall's max depth
    # (0: the whole extent)
    max_depth_inset_m: float = Field(0.008, ge=0.0)
    # ... and seen, with the cells their smoothing mixes in, by at least this share of the layers
    # that the extent's median cell has (the cells inside the rim where under 10 are): a patch
    # that one or two of a sweep's four pairs read, where the others found no match, read 75 mm
    # deep in a 30 mm spall (0: any cell inside the rim)
    max_depth_min_layer_share: float = Field(0.75, ge=0.0, le=1.0)
    # a cavity segmented in the images keeps its cells as its area; its volume also takes the
    # depression within this distance of them (the layers' blur spreads the depth past the outline)
    volume_margin_m: float = Field(0.01, ge=0.0)
    # ... unless the depression around its cells is deep enough to outline it: the cells grown out
    # to where the depth falls to this share of theirs (0: off), no farther from them than
    # `segment_grow_depths` times their depth (a wall's run at 45 degrees), if that is at most
    # `segment_grow_max` times their area (relief.ReliefAccumulator._grown_segment; the segmented
    # cavities of earlier flown demos were 1.15-1.6x small, one 6.7x). Off: with 0.5 on four
    # flown demos the area was better on three, worse on one, the volume worse on the two flown
    # after it was set (README, bench config relief-grown)
    segment_grow_fraction: float = Field(0.0, ge=0.0, lt=1.0)
    segment_grow_max: float = Field(2.0, ge=1.0)
    segment_grow_depths: float = Field(1.0, ge=0.0)
    # Stereo settings of the measurement views (None: the map's); the depth is finer here than
    # the map needs: smaller blocks and weaker smoothing keep shallow relief.
    stereo: StereoConfig | None = None
    depth_error_model: Path | None = None  # a registration.depth_error model file to correct depth
    # the model's scalar inputs (the air temperature of the flight)
    depth_error_scalars: dict[str, float] = Field(default_factory=lambda: {"temperature_c": 20.0})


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
    # On the map (registration/depth_steps.py): run on every n-th fused frame's depth, cast the edges
    # onto the surface, confirm spall outlines, and report steps away from defects as findings.
    enabled: bool = True
    findings: bool = True  # report depth steps the classifier did not mark as their own findings
    frame_step: int = Field(2, ge=1)
    max_step_m: float = Field(0.1, gt=0.0)  # larger steps are occluding boundaries, not offsets
    min_views: int = Field(2, ge=1)  # a finding's cells carry edges in at least this many views ...
    min_view_fraction: float = Field(0.5, ge=0.0, le=1.0)  # ... and in this share of those that saw them
    near_defect_m: float = Field(0.04, ge=0.0)  # edges this close to a classified defect confirm it
    merge_gap_m: float = Field(0.025, gt=0.0)
    min_finding_length_m: float = Field(0.05, ge=0.0)
    min_finding_cells: int = Field(5, ge=1)
    confirm_tol_m: float = Field(0.015, gt=0.0)  # outline points this close to an edge cell are confirmed
    # With stereo depth a step must exceed this many sigmas of the depth noise at its range
    # (z^2 / (f b) x the disparity noise): 6 mm is below the noise of SGBM at 1.5 m.
    stereo_disparity_sigma_px: float = Field(0.1, gt=0.0)
    stereo_noise_sigmas: float = Field(3.0, ge=0.0)


class GeorefConfig(_Model):
    """WGS84 of the world origin: from meta.yaml's anchor, else the mission's home, else these."""

    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None


class AlignConfig(_Model):
    """How the trajectory's frame is tied to the world (local ENU at the mission home): T_world_vio
    from the autopilot's telemetry (registration/align.py)."""

    # auto: from telemetry when the log has enough good samples, else world = the trajectory's frame
    # (not georeferenced); telemetry: required (error without it); trajectory: the trajectory is
    # already in world ENU (ground truth, or a system that aligned it) and is georeferenced as is.
    mode: Literal["auto", "telemetry", "trajectory"] = "auto"
    dof: Literal[4, 6] = 4  # 4: yaw + translation (gravity is shared); 6: full rotation too
    # The first present one is used: the ground station's record (autopilot estimates only) before
    # mav0/telemetry (in simulated logs the simulator's, whose x/y/z_enu_m are its ground truth).
    streams: tuple[str, ...] = ("telemetry_gcs", "telemetry")
    # geodetic: lat/lon/alt through the anchor (what any autopilot reports); local: x/y/z_enu_m.
    position: Literal["auto", "geodetic", "local"] = "auto"
    min_fix_type: int = Field(3, ge=0)  # 3: 3D fix (MAVLink GPS_FIX_TYPE_3D_FIX and better)
    min_satellites: int = Field(6, ge=0)
    lever_arm_m: tuple[float, float, float] | None = None  # head IMU from the vehicle centre, FLU
    min_samples: int = Field(20, ge=3)
    ransac_iterations: int = Field(200, ge=1)
    ransac_threshold_m: float = Field(1.0, gt=0.0)  # minimal-set hypotheses are scored by this
    outlier_sigmas: float = Field(4.0, gt=0.0)  # final inliers: within this many robust sigmas (or the above)
    huber_k: float = Field(1.345, gt=0.0)  # Huber threshold in robust sigmas
    irls_iterations: int = Field(10, ge=0)
    # Yaw from positions needs horizontal motion; the heading from the attitude (telemetry yaw +
    # gimbal yaw) is used instead when its sigma, with this bias (compass, EKF) added, is smaller.
    heading_bias_sigma_rad: float = Field(0.03, gt=0.0)
    max_yaw_sigma_rad: float = Field(0.05, gt=0.0)  # above this the note warns that yaw is poorly known
    # A constant GPS bias does not show in the residuals: its sigma per axis (east, north, up) is
    # added to the translation's. None: as large as the residual scatter of each axis.
    bias_sigma_m: tuple[float, float, float] | None = None
    seed: int = 0


class StructureMaskConfig(_Model):
    """Report defects only on the structure described by LOG/structure.yaml (when the log has one and
    the map is in the mission's world frame): regions on the ground, water or background, or on a
    surface that faces no face of the structure (the map's bevel where a pier meets the ground), are
    dropped."""

    enabled: bool = True
    tolerance_m: float = Field(0.3, gt=0.0)  # map + world-alignment error allowed off the prisms
    min_share: float = Field(0.5, gt=0.0, le=1.0)  # share of a region's cells that must be on it
    # a measured defect's surface (its plane's normal) must face the way a face of the structure
    # within the tolerance does, to this angle (None: not checked; StructureMask.on_face). On four
    # flown demos true defects' planes were 0-27 degrees off their face, the false spalls on the
    # bevel where a pier meets the ground 49-66
    max_normal_angle_deg: float | None = Field(40.0, gt=0.0, lt=90.0)


class CoverageConfig(_Model):
    """Defects the map's coverage cuts (registration/coverage.py): the share of a ring outside each
    outline near cells classified in `min_views` views; under `min_share`, or with an unmapped
    stretch of the ring `max_gap_m` or longer, the defect is at the coverage edge (its area, volume
    and length are lower bounds)."""

    enabled: bool = True
    ring_m: float = Field(0.04, gt=0.0)  # the ring's distance outside the outline (4 voxels) ...
    cover_m: float = Field(0.02, gt=0.0)  # ... and a ring point is mapped with a cell this near
    step_m: float = Field(0.01, gt=0.0)  # spacing of the ring's points
    min_views: int = Field(2, ge=1)  # views that classified a cell
    min_share: float = Field(0.9, ge=0.0, le=1.0)
    # a crack cut at one end leaves its end cap off the map: 9-18 cm of its ring on the oracle scans
    # of seeds 0-7, where whole defects' longest stretches were 0-3.3 cm but for one crack ending
    # at the map's edge, 11.7 cm (README); None: the share alone
    max_gap_m: float | None = Field(0.06, gt=0.0)


class RegistrationConfig(_Model):
    depth: DepthConfig = Field(default_factory=DepthConfig)
    fusion: FusionConfig = Field(default_factory=FusionConfig)
    vote: VoteConfig = Field(default_factory=VoteConfig)
    regions: RegionConfig = Field(default_factory=RegionConfig)
    measure: MeasureConfig = Field(default_factory=MeasureConfig)
    view_align: ViewAlignConfig = Field(default_factory=ViewAlignConfig)
    relief: ReliefConfig = Field(default_factory=ReliefConfig)
    geometric: GeometricConfig = Field(default_factory=GeometricConfig)
    georef: GeorefConfig = Field(default_factory=GeorefConfig)
    align: AlignConfig = Field(default_factory=AlignConfig)
    structure: StructureMaskConfig = Field(default_factory=StructureMaskConfig)
    coverage: CoverageConfig = Field(default_factory=CoverageConfig)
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
