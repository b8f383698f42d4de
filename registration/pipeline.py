"""`register(log, traj, detections, config) -> RegistrationResult`: depth, fusion, the multi-view
vote, regions, measurements and georeferencing, as a sequence of small steps."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from flightlog import FlightLog, Trajectory, read_tum
from registration.align import WorldAlignment, estimate_alignment
from registration.config import RegistrationConfig
from registration.coverage import at_coverage_edge, ring_mapped
from registration.depth_steps import DepthStepCollector, DepthStepFinding, EdgeCells, edge_fraction, findings
from registration.evidence import CrackSegmentation, DetectionEvidence, EvidenceSource, OracleEvidence
from registration.frames import FrameSource, ViewPoints
from registration.fusion import SurfaceMap, TsdfFusion
from registration.georef import GeoAnchor, anchor_of
from registration.measure import DefectMeasurement, RegionMeasurer, max_extent
from registration.regions import group_regions
from registration.relief import measure_reliefs, plane_of
from registration.sweep import sweep_reliefs, sweep_resolves
from registration.vote import CellVotes, MultiViewVoter, ViewRecord

log = logging.getLogger(__name__)


@dataclass
class StageTimes:
    depth_s: float = 0.0
    fusion_s: float = 0.0
    vote_s: float = 0.0
    measure_s: float = 0.0
    relief_s: float = 0.0
    geometric_s: float = 0.0
    frames: int = 0

    def per_frame(self) -> dict[str, float]:
        n = max(self.frames, 1)
        return {
            "depth": self.depth_s / n,
            "fusion": self.fusion_s / n,
            "defects": (self.vote_s + self.measure_s + self.relief_s) / n,
            "geometric": self.geometric_s / n,
        }


@dataclass
class RegistrationResult:
    surface: SurfaceMap
    votes: CellVotes
    cell_class: np.ndarray  # (N,) decided class per cell, -1 undecided
    defects: list[DefectMeasurement]
    views: list[ViewRecord]
    anchor: GeoAnchor | None
    evidence: str
    times: StageTimes = field(default_factory=StageTimes)
    log_root: Path | None = None
    skipped_frames: int = 0
    alignment: WorldAlignment | None = None
    trajectory_world: Trajectory | None = None  # the trajectory the map was built with (world frame)
    depth_steps: list[DepthStepFinding] = field(default_factory=list)  # geometric findings
    edge_cells: EdgeCells | None = None
    focal_px: float | None = None  # the views' camera focal length (px): a view's GSD at a cell is range / it
    camera: str = "cam0"  # the log's camera the views are of

    def cell_probability(self) -> np.ndarray:
        """(N,) voted probability of each cell's decided class (0 where undecided)."""
        p = np.nan_to_num(self.votes.mean(), nan=0.0)
        cls = np.clip(self.cell_class, 0, None)
        return np.where(self.cell_class >= 0, p[np.arange(len(p)), cls], 0.0)


def _progress(enabled: bool):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        disable=not enabled,
        transient=False,
    )


def _evidence(flight: FlightLog, detections, cfg: RegistrationConfig) -> EvidenceSource:
    if detections is None or detections == "oracle":
        if detections is None:
            raise ValueError(
                "detections are required: a detections.jsonl path, or 'oracle' for a simulated log"
            )
        return OracleEvidence(flight, cfg.camera)
    if isinstance(detections, str | Path):
        return DetectionEvidence(
            detections,
            cfg.camera,
            cfg.vote.thresholds,
            crack_seg=CrackSegmentation(
                (m := cfg.measure).crack_seg_block_px,
                m.crack_seg_k_sigma,
                m.crack_seg_valley_fraction,
                m.crack_seg_valley_share,
                m.crack_seg_max_width_m,
            ),
            spall_seg=(
                (
                    m.spall_seg_block_windows,
                    m.spall_seg_k_sigma,
                    m.spall_seg_min_size_windows,
                    m.spall_seg_k_sigma_low,
                    m.spall_seg_openings,
                )
                if m.spall_seg
                else None
            ),
        )
    return detections


def register(
    flight: FlightLog | Path | str,
    traj: Trajectory | Path | str,
    detections,
    config: RegistrationConfig | None = None,
    progress: bool = False,
) -> RegistrationResult:
    """Register the defects of a flight onto its 3D map.

    detections: a detections.jsonl path, an EvidenceSource, or "oracle" (ground-truth labels of a
    simulated log; a test and benchmark mode)."""
    cfg = config or RegistrationConfig()
    flight = flight if isinstance(flight, FlightLog) else FlightLog.open(flight)
    traj = traj if isinstance(traj, Trajectory) else read_tum(traj)
    evidence = _evidence(flight, detections, cfg)
    anchor = None
    try:
        anchor = anchor_of(flight, cfg.georef)
    except Exception as exc:  # a log without anchor still gets its map and defects in the world frame
        log.warning("no georeferencing: %s", exc)
    alignment = estimate_alignment(flight, traj, cfg.align, anchor)
    if not alignment.georeferenced:
        anchor = None
    traj_world = alignment.apply(traj)
    frames = FrameSource(flight, traj_world, cfg.depth, cfg.camera, cfg.right_camera, cfg.pose_tolerance_ns)
    times = StageTimes()
    fb = None if cfg.depth.source == "groundtruth" else frames.rect.f_px * frames.rect.baseline_m
    steps = DepthStepCollector(cfg.geometric, frames.rect.rays_in_rect, fb) if cfg.geometric.enabled else None
    with _progress(progress) as bar:
        surface = _fuse(frames, cfg, times, bar, steps)
        voter = _vote(frames, surface, evidence, cfg, times, bar)
        mask = _structure_mask(flight, alignment, cfg)
        defects, cell_class = _measure(flight, frames, surface, voter, evidence, cfg, times, mask)
        if cfg.relief.enabled:
            _relief(frames, surface, defects, cfg, times, bar)
    edge_cells, found_steps = _geometric(surface, defects, steps, cfg, times, voter.votes.views)
    if cfg.coverage.enabled:
        _mark_coverage_edge(defects, surface, voter.votes, cfg)
    if anchor is not None:
        for d in defects:
            d.lat_deg, d.lon_deg, d.alt_m = map(float, anchor.to_wgs84(d.centroid_world)[0])
            d.outline_wgs84 = [tuple(map(float, r)) for r in anchor.to_wgs84(d.outline_world)]
    return RegistrationResult(
        surface,
        voter.votes,
        cell_class,
        defects,
        voter.records,
        anchor,
        evidence.name,
        times,
        flight.root,
        len(frames.skipped),
        alignment,
        traj_world,
        found_steps,
        edge_cells,
        float(frames.cam.intrinsics[0]),
        cfg.camera,
    )


def _fuse(
    frames: FrameSource, cfg: RegistrationConfig, times: StageTimes, bar, steps: DepthStepCollector | None
) -> SurfaceMap:
    fusion = TsdfFusion(cfg.fusion, frames.K_rect, cfg.depth.max_depth_m)
    task = bar.add_task("depth + fusion", total=len(frames))
    t = time.perf_counter()
    for frame in frames:
        t1 = time.perf_counter()
        times.depth_s += t1 - t
        fusion.integrate(frame)
        t = time.perf_counter()
        times.fusion_s += t - t1
        if steps is not None:
            steps.add(frame)
            t2 = time.perf_counter()
            times.geometric_s += t2 - t
            t = t2
        times.frames += 1
        bar.advance(task)
    t0 = time.perf_counter()
    surface = fusion.surface()
    times.fusion_s += time.perf_counter() - t0
    return surface


def _vote(
    frames: FrameSource,
    surface: SurfaceMap,
    evidence: EvidenceSource,
    cfg: RegistrationConfig,
    times: StageTimes,
    bar,
) -> MultiViewVoter:
    voter = MultiViewVoter(surface, frames.cam, cfg.vote)
    task = bar.add_task("multi-view vote", total=len(frames))
    t0 = time.perf_counter()
    for index, t_ns, image, T_world_cam in frames.views():
        gsd = voter.view_gsd_m(T_world_cam)
        ev = evidence.evidence(t_ns, image, gsd)
        if ev is not None:
            voter.add_view(index, t_ns, T_world_cam, ev, gsd)
        bar.advance(task)
    times.vote_s += time.perf_counter() - t0
    return voter


def _structure_mask(flight: FlightLog, alignment, cfg: RegistrationConfig):
    """The structure the defects must lie on, or None (switched off, no structure.yaml, or a map
    that is only in the VIO frame)."""
    from registration.structure_mask import StructureMask, read_structure

    path = flight.structure_path
    if not cfg.structure.enabled or path is None:
        return None
    if alignment.source == "vio":
        log.info("structure mask off: the map is in the VIO frame, the structure cannot be placed")
        return None
    return StructureMask(read_structure(path), cfg.structure.tolerance_m)


def _on_structure(regions, surface: SurfaceMap, mask, cfg: RegistrationConfig) -> list:
    if mask is None:
        return regions
    kept = [
        r
        for r in regions
        if np.mean(mask.on_structure(surface.vertices_world[r.cells])) >= cfg.structure.min_share
    ]
    if len(kept) < len(regions):
        log.info(
            "%d of %d regions off the structure (ground, water, background) dropped",
            len(regions) - len(kept),
            len(regions),
        )
    return kept


def _faces_structure(d: DefectMeasurement, mask, cfg: RegistrationConfig) -> bool:
    """Whether a measured defect's surface faces the way the structure's faces near it do (True
    without a structure or with the check off)."""
    angle = cfg.structure.max_normal_angle_deg
    if mask is None or angle is None or mask.on_face(d.centroid_world, d.normal_world, angle):
        return True
    log.info(
        "%s dropped: its surface faces (%.2f, %.2f, %.2f), no face of the structure near it does",
        d.id,
        *d.normal_world,
    )
    return False


def _mark_coverage_edge(
    defects: list[DefectMeasurement], surface: SurfaceMap, votes: CellVotes, cfg: RegistrationConfig
) -> None:
    """Each defect's `surroundings_mapped` and `at_coverage_edge` (registration/coverage.py)."""
    c = cfg.coverage
    mapped = cKDTree(surface.vertices_world[votes.views >= c.min_views])
    for d in defects:
        share, gap_m = ring_mapped(d.outline_world, d.normal_world, d.centroid_world, mapped, c)
        d.surroundings_mapped = share
        d.at_coverage_edge = at_coverage_edge(share, gap_m, c)
        if d.at_coverage_edge:
            log.info(
                "%s at the coverage edge (%.0f%% of its surroundings mapped, %.2f m of them unmapped in"
                " one stretch): its area, volume and length are lower bounds",
                d.id,
                100 * share,
                gap_m,
            )


def _measure(
    flight, frames: FrameSource, surface: SurfaceMap, voter: MultiViewVoter, evidence, cfg, times, mask=None
):
    t0 = time.perf_counter()
    regions = _on_structure(group_regions(surface, voter.votes, cfg.vote, cfg.regions), surface, mask, cfg)
    measurer = RegionMeasurer(surface, cfg.measure, frames.cam, cfg.fusion.voxel_m)
    pairs = dict(frames.pairs)
    gsd = {r.index: r.gsd_m_per_px for r in voter.records}
    probs = voter.votes.mean()
    frac = voter.votes.crack_fraction()

    @lru_cache(maxsize=64)  # a view of two regions, and of a crack's widths
    def view_evidence(index: int):
        pair = pairs.get(index)
        if pair is None:
            return None
        from flightlog import read_gray

        img = read_gray(pair.left)
        ev = evidence.evidence(pair.t_ns, img, gsd.get(index))  # what the vote saw
        return None if ev is None else (img, ev)

    def images(index: int):
        got = view_evidence(index)
        return None if got is None else (got[0], got[1].crack_mask)

    if cfg.view_align.enabled:
        regions = _aligned(regions, surface, frames, voter, view_evidence, cfg)

    defects = []
    counters = {"crack": 0, "spalling": 0}
    for region in sorted(regions, key=lambda r: -len(r.cells)):
        counters[region.kind] += 1
        rid = f"{'C' if region.kind == 'crack' else 'S'}{counters[region.kind]:03d}"
        try:
            m = measurer.measure(region, rid, voter.records, probs, frac, images)
        except ValueError as exc:
            log.warning("region %s not measured: %s", rid, exc)
            continue
        if m.kind == "crack" and (m.length_m or 0.0) < cfg.regions.min_crack_length_m:
            continue
        if not _faces_structure(m, mask, cfg):
            continue
        defects.append(m)
    cell_class = voter.votes.decide(cfg.vote)
    from flightlog import CLASS_ID

    cell_class[cell_class == CLASS_ID["spalling"]] = 0
    cell_class[cell_class == CLASS_ID["crack"]] = 0
    for d in defects:
        cell_class[d.cells] = CLASS_ID[d.kind]
    times.measure_s += time.perf_counter() - t0
    return defects, cell_class


def _aligned(regions, surface: SurfaceMap, frames: FrameSource, voter: MultiViewVoter, view_evidence, cfg):
    """Spall regions cut again from the vote of their views aligned to the map (view_align.py)."""
    from registration.view_align import RegionAligner

    aligner = RegionAligner(
        surface,
        frames.cam,
        voter.records,
        view_evidence,
        cfg.vote,
        cfg.view_align,
        cfg.regions.merge_gap("spalling"),
    )
    out = []
    for r in regions:
        if r.kind == "spalling" and r.fine:
            refined, shifts = aligner.refine(r)
            if shifts:
                moved = np.median([np.hypot(s.du_px, s.dv_px) for s in shifts])
                log.info(
                    "spall region of %d cells: %d views aligned to the map (median shift %.1f px), "
                    "%d cells after the vote again",
                    len(r.cells),
                    len(shifts),
                    moved,
                    len(refined.cells),
                )
            r = refined
        out.append(r)
    return out


def _relief(
    frames: FrameSource,
    surface: SurfaceMap,
    defects: list[DefectMeasurement],
    cfg: RegistrationConfig,
    times,
    bar,
) -> None:
    """Spall area, depth and volume from layers of heights on a fine raster (plane sweeps of view
    pairs, or each view's stereo depth) instead of the fused mesh."""
    t0 = time.perf_counter()
    spalls = [d for d in defects if d.kind == "spalling" and d.best_views]
    if not spalls:
        return
    regions = []
    for d in spalls:
        plane = plane_of(d.normal_world, d.centroid_world)
        regions.append((d.id, plane, plane.to_2d(surface.vertices_world[d.cells]), d.best_views))
    pixels = {d.id for d in spalls if d.extent_source == "pixels"}
    points = ViewPoints(
        frames, cfg.relief.stereo, cfg.relief.depth_error_model, cfg.relief.depth_error_scalars
    )
    n_views = len({v for d in spalls for v in d.best_views[: cfg.relief.views]})
    task = bar.add_task("spall relief from the views", total=n_views)
    got = measure_reliefs(
        regions,
        points,
        cfg.relief,
        cfg.fusion.voxel_m,
        lambda: bar.advance(task),
        segmented=pixels,
        segment_iou=cfg.measure.segment_iou,
    )
    # ground-truth depth (simulated logs) isolates registration from depth errors: its layers only
    if cfg.relief.source == "sweep" and cfg.depth.source != "groundtruth":
        sweep_task = bar.add_task("spall depth by plane sweep", total=len(regions))
        swept = sweep_reliefs(
            regions,
            lru_cache(maxsize=4 * cfg.relief.views)(frames.sweep_view),
            frames.cam,
            cfg.relief,
            cfg.fusion.voxel_m,
            lambda: bar.advance(sweep_task),
            segmented=pixels,
            segment_iou=cfg.measure.segment_iou,
            extents=got,
        )
        for rid in got.keys() - swept.keys():
            log.info("spall %s: no plane-sweep depth (too few view pairs, or they disagree); stereo's", rid)
        got = {**got, **swept}
    for d in spalls:
        r = got.get(d.id)
        if r is None:
            log.info("spall %s: no relief from the views; mesh measurements kept", d.id)
            continue
        d.max_depth_m, d.volume_m3 = r.max_depth_m, r.volume_m3
        d.depth_source = "groundtruth" if cfg.depth.source == "groundtruth" else r.depth_source
        d.depth_layers, d.depth_coverage = r.cell_layers, r.coverage
        if d.depth_source == "sweep":
            d.depth_resolved = sweep_resolves(r.inscribed_m, cfg.relief.sweep)
        # a segmented cavity keeps its outline and area (the views give its depth and volume),
        # grown cells their area plus what was grown; any other extent is the relief's
        if r.extent_from_depth:
            plane = plane_of(d.normal_world, d.centroid_world)
            d.area_m2 = r.area_m2 if r.grown_m2 is None else d.area_m2 + r.grown_m2
            d.centroid_world = plane.to_3d(r.centroid_uv[None])[0]
            d.outline_world = plane.to_3d(r.outline_uv)
            d.extent_m = max_extent(r.outline_uv)
            d.extent_source = "relief"
        d.mean_depth_m = r.volume_m3 / max(d.area_m2, 1e-12)
    times.relief_s += time.perf_counter() - t0


def _geometric(
    surface: SurfaceMap,
    defects: list[DefectMeasurement],
    steps: DepthStepCollector | None,
    cfg,
    times,
    seen_views: np.ndarray,
) -> tuple[EdgeCells | None, list[DepthStepFinding]]:
    """Depth edges on the map: each spall's confirmed outline share, and the findings of their own."""
    if steps is None:
        return None, []
    t0 = time.perf_counter()
    g = cfg.geometric
    edges = steps.cast(surface)
    edge_xyz = surface.vertices_world[edges.views >= 1]
    for d in defects:
        if d.kind == "spalling":
            d.geometric_edge_fraction = edge_fraction(d.outline_world, edge_xyz, g.confirm_tol_m)
    found = findings(surface, edges, [d.cells for d in defects], g, seen_views) if g.findings else []
    times.geometric_s += time.perf_counter() - t0
    return edges, found
