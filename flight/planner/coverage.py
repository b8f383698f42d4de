"""Coverage analysis: the share of the target surface imaged at or below the target GSD by
at least `min_views` images, per surface, from ray casting the planned camera poses.

Cells that no camera pose can image under the rules (flight/planner/reach.py) are reported as
unreachable, with the reason; coverage is given both of the reachable and of the whole
target surface.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flight.planner.context import PlanContext
from flight.planner.reach import REASONS, Reachability
from flight.planner.surfaces import Surface, SurfaceCells
from flight.planner.views import CameraPoses, count_views


@dataclass
class SurfaceCoverage:
    name: str  # "pier1 walls", "deck underside", or a single face "pier1.wall2"
    element: str
    kind: str
    area_m2: float
    reachable_m2: float
    covered_m2: float
    unreachable_reason: str  # the commonest reason over the unreachable area ('' if none)

    @property
    def coverage_of_reachable(self) -> float:
        return self.covered_m2 / self.reachable_m2 if self.reachable_m2 > 0 else float("nan")

    @property
    def coverage_of_total(self) -> float:
        return self.covered_m2 / self.area_m2 if self.area_m2 > 0 else float("nan")


@dataclass
class CoverageReport:
    gsd_m: float
    min_views: int
    surfaces: list[Surface]
    cells: SurfaceCells
    views: np.ndarray  # (M,) valid views per cell
    reachable: np.ndarray  # (M,) bool
    reason: np.ndarray  # (M,) index into REASONS
    images: int

    @property
    def covered(self) -> np.ndarray:
        return self.views >= self.min_views

    @property
    def total_m2(self) -> float:
        return float(self.cells.area.sum())

    @property
    def reachable_m2(self) -> float:
        return float(self.cells.area[self.reachable].sum())

    @property
    def covered_m2(self) -> float:
        return float(self.cells.area[self.covered & self.reachable].sum())

    @property
    def coverage_of_reachable(self) -> float:
        return self.covered_m2 / self.reachable_m2 if self.reachable_m2 > 0 else float("nan")

    @property
    def coverage_of_total(self) -> float:
        return self.covered_m2 / self.total_m2 if self.total_m2 > 0 else float("nan")

    def _row(self, name: str, element: str, kind: str, mask: np.ndarray) -> SurfaceCoverage:
        a = self.cells.area
        unreach = mask & ~self.reachable
        reason = ""
        if np.any(unreach):
            by = np.bincount(self.reason[unreach], weights=a[unreach], minlength=len(REASONS))
            reason = REASONS[int(np.argmax(by))]
        return SurfaceCoverage(
            name,
            element,
            kind,
            float(a[mask].sum()),
            float(a[mask & self.reachable].sum()),
            float(a[mask & self.reachable & self.covered].sum()),
            reason,
        )

    def per_face(self) -> list[SurfaceCoverage]:
        rows = []
        for s in self.surfaces:
            mask = self.cells.surface == s.index
            if np.any(mask):
                rows.append(self._row(s.name, s.element, s.kind, mask))
        return rows

    def per_surface(self) -> list[SurfaceCoverage]:
        """One row per element and surface kind (all walls of an element, its underside)."""
        rows = []
        seen: dict[tuple[str, str], list[int]] = {}
        for s in self.surfaces:
            seen.setdefault((s.element, s.kind), []).append(s.index)
        for (element, kind), ids in seen.items():
            mask = np.isin(self.cells.surface, ids)
            if np.any(mask):
                label = f"{element} {'walls' if kind == 'wall' else 'underside'}"
                rows.append(self._row(label, element, kind, mask))
        return rows

    def table(self):
        """A rich Table of the per-surface coverage."""
        from rich.table import Table

        t = Table(
            title=f"Coverage at <= {self.gsd_m * 1000:.2f} mm/px with >= {self.min_views} views "
            f"({self.images} images)"
        )
        for col in (
            "surface",
            "area m²",
            "reachable m²",
            "covered m²",
            "of reachable",
            "of total",
            "unreachable: why",
        ):
            t.add_column(col, justify="left" if col in ("surface", "unreachable: why") else "right")
        for r in self.per_surface():
            t.add_row(
                r.name,
                f"{r.area_m2:.1f}",
                f"{r.reachable_m2:.1f}",
                f"{r.covered_m2:.1f}",
                _pct(r.coverage_of_reachable),
                _pct(r.coverage_of_total),
                r.unreachable_reason,
            )
        t.add_section()
        t.add_row(
            "all",
            f"{self.total_m2:.1f}",
            f"{self.reachable_m2:.1f}",
            f"{self.covered_m2:.1f}",
            _pct(self.coverage_of_reachable),
            _pct(self.coverage_of_total),
            "",
        )
        return t

    def to_csv(self, path: Path | str) -> Path:
        path = Path(path)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(
                [
                    "surface",
                    "element",
                    "kind",
                    "area_m2",
                    "reachable_m2",
                    "covered_m2",
                    "coverage_of_reachable",
                    "coverage_of_total",
                    "unreachable_reason",
                ]
            )
            for r in self.per_face():
                w.writerow(
                    [
                        r.name,
                        r.element,
                        r.kind,
                        f"{r.area_m2:.3f}",
                        f"{r.reachable_m2:.3f}",
                        f"{r.covered_m2:.3f}",
                        f"{r.coverage_of_reachable:.4f}",
                        f"{r.coverage_of_total:.4f}",
                        r.unreachable_reason,
                    ]
                )
        return path

    def summary(self) -> dict:
        return {
            "gsd_mm": self.gsd_m * 1000,
            "min_views": self.min_views,
            "images": self.images,
            "target_area_m2": round(self.total_m2, 2),
            "reachable_area_m2": round(self.reachable_m2, 2),
            "covered_area_m2": round(self.covered_m2, 2),
            "coverage_of_reachable": round(self.coverage_of_reachable, 4),
            "coverage_of_target": round(self.coverage_of_total, 4),
        }

    def plot(self, path: Path | str, paths: list[np.ndarray] | None = None, title: str = "") -> Path:
        """PNG: the cells in 3D (covered, reachable but missed, unreachable) with the flight path,
        and the coverage of every surface."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        path = Path(path)
        fig = plt.figure(figsize=(15, 7))
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        p = self.cells.p
        groups = [
            (self.covered & self.reachable, "tab:green", "covered"),
            (self.reachable & ~self.covered, "tab:red", "missed (reachable)"),
            (~self.reachable, "0.7", "unreachable"),
        ]
        for mask, color, label in groups:
            if np.any(mask):
                ax.scatter(
                    p[mask, 0],
                    p[mask, 1],
                    p[mask, 2],
                    s=2,
                    c=color,
                    label=f"{label} {self.cells.area[mask].sum():.0f} m²",
                    depthshade=False,
                )
        for k, pts in enumerate(paths or []):
            ax.plot(
                pts[:, 0],
                pts[:, 1],
                pts[:, 2],
                lw=0.6,
                label=f"sortie {k + 1}" if len(paths or []) > 1 else "flight path",
            )
        lo, hi = p.min(axis=0), p.max(axis=0)
        if paths:
            allp = np.vstack(paths)
            lo, hi = np.minimum(lo, allp.min(axis=0)), np.maximum(hi, allp.max(axis=0))
        span = float((hi - lo).max())
        mid = (lo + hi) / 2
        ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
        ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
        ax.set_zlim(max(lo[2] - 1, mid[2] - span / 2), mid[2] + span / 2)
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_zlabel("up (m)")
        ax.legend(loc="upper left", fontsize=8)
        ax.set_title(title or "coverage")
        bx = fig.add_subplot(1, 2, 2)
        rows = self.per_surface()
        names = [r.name for r in rows]
        y = np.arange(len(rows))
        bx.barh(y, [r.area_m2 for r in rows], color="0.85", label="target")
        bx.barh(y, [r.reachable_m2 for r in rows], color="tab:red", alpha=0.6, label="reachable")
        bx.barh(y, [r.covered_m2 for r in rows], color="tab:green", label="covered")
        for yi, r in zip(y, rows, strict=True):
            bx.text(r.area_m2, yi, f" {_pct(r.coverage_of_reachable)} of reachable", va="center", fontsize=7)
        bx.set_yticks(y, names, fontsize=7)
        bx.invert_yaxis()
        bx.set_xlabel("area (m²)")
        bx.set_title(
            f"{_pct(self.coverage_of_reachable)} of reachable, {_pct(self.coverage_of_total)} of target "
            f"at <= {self.gsd_m * 1000:.1f} mm/px, >= {self.min_views} views"
        )
        bx.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=8)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def _pct(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{100 * x:.1f}%"


def analyse_coverage(
    ctx: PlanContext, poses: CameraPoses, reach: Reachability | None = None
) -> CoverageReport:
    """Coverage of the target cells by camera poses (reachability computed if not given)."""
    reach = reach if reach is not None else ctx.reachability()
    views = count_views(ctx.geometry, ctx.camera, ctx.cells, poses, ctx.criteria)
    pc = ctx.config.planner
    reachable = reach.reachable | (views >= pc.min_views)  # imaged proves reachable
    reason = np.where(reachable, 0, reach.reason)
    return CoverageReport(
        ctx.gsd_m, pc.min_views, ctx.surfaces, ctx.cells, views, reachable, reason, len(poses)
    )
