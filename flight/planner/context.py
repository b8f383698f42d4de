"""Everything the planning steps share: the structure, its geometry and target cells, the
camera, the configuration and the derived standoff and view limits."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flight.camera import PlanningCamera
from flight.config import FlightConfig
from flight.planner.geometry import StructureGeometry
from flight.planner.reach import Reachability, ViewLimits, compute_reachability
from flight.planner.surfaces import (
    SelectionError,
    Surface,
    SurfaceCells,
    sample_cells,
    select_surfaces,
    target_surfaces,
)
from flight.planner.views import ViewCriteria
from flight.structure import Structure


class PlanningError(ValueError):
    """The inspection cannot be planned as asked; the message says what and why."""


@dataclass
class PlanContext:
    structure: Structure
    camera: PlanningCamera
    config: FlightConfig
    geometry: StructureGeometry
    surfaces: list[Surface]
    cells: SurfaceCells
    gsd_m: float  # target GSD (what coverage counts)
    standoff_m: float  # planned distance to fronto-parallel surfaces
    sharp_footprint_m: tuple[float, float] = (0.0, 0.0)  # (w, h) of an image at the GSD, at the standoff

    @property
    def home(self) -> np.ndarray:
        return np.asarray(self.config.planner.home_enu_m, dtype=np.float64)

    @property
    def limits(self) -> ViewLimits:
        pc = self.config.planner
        return ViewLimits(
            standoff_m=self.standoff_m,
            gsd_max_m=self.gsd_m,
            max_incidence_rad=float(np.radians(pc.max_incidence_deg)),
            min_clearance_m=pc.min_clearance_m,
            tracking_margin_m=pc.tracking_margin_m,
            min_altitude_m=pc.min_altitude_m,
            max_altitude_z_m=float(self.home[2] + pc.max_altitude_m),
            sample_step_m=self.geometry.sample_step_m,
            f_px=self.camera.f_px,
        )

    @property
    def cell_element(self) -> np.ndarray:
        """(M,) element index of every cell."""
        by_surface = np.array([self.element_index(s.element) for s in self.surfaces], dtype=np.int64)
        return by_surface[self.cells.surface]

    def own_group(self, element_index: int) -> frozenset[int]:
        """The elements a pass imaging this element may approach to the minimum clearance: the
        element and those joined to it (flight/planner/geometry.py `joined`)."""
        return self.geometry.joined(element_index)

    def reachability(self) -> Reachability:
        """Which cells any camera pose could image under the rules (flight/planner/reach.py)."""
        return compute_reachability(self.geometry, self.camera, self.cells, self.limits)

    def element_index(self, name: str) -> int:
        return next(i for i, el in enumerate(self.structure.elements) if el.name == name)

    @property
    def criteria(self) -> ViewCriteria:
        return ViewCriteria(
            gsd_max_m=self.gsd_m, max_incidence_rad=float(np.radians(self.config.planner.max_incidence_deg))
        )

    def feasible_path(self, p: np.ndarray) -> np.ndarray:
        """(N,) True where a point inside a pass keeps the minimum clearance from everything, the
        altitude above ground/water and the ceiling (with one sample step to spare, so a path
        sampled at half a step passes `StructureGeometry.segment_min_clearance`). The vehicle
        flies a pass at constant speed: where it stops (`feasible`) it keeps the margin too."""
        pc = self.config.planner
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        ok = self.geometry.clearance(p) >= pc.min_clearance_m + self.geometry.sample_step_m
        ok &= self.geometry.height_above_floor(p) >= pc.min_altitude_m
        ok &= p[:, 2] <= self.home[2] + pc.max_altitude_m
        return ok

    def feasible(self, p: np.ndarray, own: frozenset[int] = frozenset()) -> np.ndarray:
        """(N,) True where the vehicle may stop (the ends of passes, on transits): the clearance,
        the altitude above ground/water and the ceiling. From the elements being imaged (`own`)
        the minimum clearance is enough (the vehicle overshoots along the pass, parallel to
        them); from all others the tracking margin is kept on top. The clearance must hold with
        one sample step to spare, so a path sampled at half a step passes
        `StructureGeometry.segment_min_clearance`."""
        pc = self.config.planner
        c = pc.min_clearance_m
        step = self.geometry.sample_step_m
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        g = self.geometry
        if own:
            ok = g.clearance_among(p, own) >= c + step
            ok &= g.clearance_among(p, g.others(own)) >= c + pc.tracking_margin_m + step
        else:
            ok = g.clearance(p) >= c + pc.tracking_margin_m + step
        ok &= g.height_above_floor(p) >= pc.min_altitude_m
        ok &= p[:, 2] <= self.home[2] + pc.max_altitude_m
        return ok


def make_context(structure: Structure, camera: PlanningCamera, config: FlightConfig) -> PlanContext:
    pc = config.planner
    if pc.standoff_m is not None:
        standoff = pc.standoff_m
        gsd = pc.gsd_mm / 1000.0 if pc.gsd_mm is not None else camera.gsd_at(standoff)
    else:
        gsd = pc.gsd_mm / 1000.0  # type: ignore[operator]
        standoff = pc.standoff_fraction * camera.standoff_for_gsd(gsd)
    if camera.gsd_at(standoff) > gsd * (1 + 1e-9):
        raise PlanningError(
            f"standoff {standoff:.2f} m gives {camera.gsd_at(standoff) * 1000:.2f} mm/px with camera "
            f"'{camera.name}' (f = {camera.f_px:.0f} px), coarser than the target {gsd * 1000:.2f} mm/px"
        )
    if standoff < pc.min_clearance_m:
        finest = pc.min_clearance_m / (pc.standoff_fraction * camera.f_px) * 1000.0
        raise PlanningError(
            f"unreachable GSD: {gsd * 1000:.2f} mm/px needs the camera '{camera.name}' "
            f"(f = {camera.f_px:.0f} px) "
            f"within {standoff:.2f} m of the surface, closer than the minimum clearance "
            f"{pc.min_clearance_m:.2f} m; the finest GSD this camera reaches with that clearance is "
            f"{finest:.2f} mm/px (or use a longer lens / a smaller clearance)"
        )
    geometry = StructureGeometry(structure, sample_step_m=pc.clearance_sample_m)
    home = np.asarray(pc.home_enu_m, dtype=np.float64)
    if geometry.clearance(home[None])[0] < pc.min_clearance_m:
        raise PlanningError(f"home {home.tolist()} is within {pc.min_clearance_m} m of the structure")
    try:
        surfaces = select_surfaces(target_surfaces(structure), pc.elements, pc.faces, structure.name)
    except SelectionError as exc:
        raise PlanningError(str(exc)) from None
    cells = sample_cells(structure, geometry, surfaces, pc.cell_size_m, pc.min_underside_gap_m)
    if pc.heights_m is not None:
        lo, hi = pc.heights_m
        cells = cells.subset((cells.p[:, 2] >= lo) & (cells.p[:, 2] <= hi))
    if len(cells) == 0:
        selected = pc.elements or pc.faces or pc.heights_m is not None
        what = "the selected surfaces" if selected else "all inspect: false?"
        raise PlanningError(f"structure '{structure.name}' has no surface to inspect ({what})")
    sharp = camera.sharp_footprint_m(standoff, gsd)
    return PlanContext(structure, camera, config, geometry, surfaces, cells, gsd, standoff, sharp)
