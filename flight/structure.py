"""The structure to inspect, as described in `structure.yaml` (docs/interfaces.md).

Every element is a vertical prism: a footprint polygon (world x/y, m, counter-clockwise)
extruded from `base_z_m` to `top_z_m`. `load_structure` validates a file and raises a
`StructureError` that names the file and the field (`elements[2] (pier2).top_z_m: ...`).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

log = logging.getLogger("flight.structure")

ElementKind = Literal["pier", "pier_cap", "deck", "girder", "abutment"]


class StructureError(ValueError):
    """A structure description cannot be used; the message names the file and the field."""

    def __init__(self, source: Path | str, message: str):
        self.source = str(source)
        super().__init__(f"{source}: {message}")


def _polygon_area(xy: np.ndarray) -> float:
    """Signed area (positive for counter-clockwise)."""
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _segments_cross(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> bool:
    """True when the closed segments p1-p2 and q1-q2 intersect properly (not at shared ends)."""

    def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def _check_polygon(points: list[list[float]]) -> np.ndarray:
    """A validated simple polygon (N, 2) in counter-clockwise order."""
    xy = np.asarray(points, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError("must be a list of [x, y] pairs")
    if len(xy) >= 2 and np.allclose(xy[0], xy[-1]):
        xy = xy[:-1]  # a closing vertex repeating the first one is accepted
    if len(xy) < 3:
        raise ValueError(f"needs at least 3 distinct vertices, has {len(xy)}")
    if not np.all(np.isfinite(xy)):
        raise ValueError("has non-finite coordinates")
    steps = np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1)
    if np.any(steps < 1e-6):
        i = int(np.argmax(steps < 1e-6))
        raise ValueError(f"vertices {i} and {(i + 1) % len(xy)} coincide")
    n = len(xy)
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue
            if _segments_cross(xy[i], xy[(i + 1) % n], xy[j], xy[(j + 1) % n]):
                raise ValueError(f"edges {i} and {j} cross (the polygon must be simple)")
    area = _polygon_area(xy)
    if abs(area) < 1e-6:
        raise ValueError("has zero area")
    if area < 0:
        xy = xy[::-1].copy()
    return xy


class _Model(BaseModel):
    model_config = ConfigDict(extra="allow", frozen=False)


class Anchor(_Model):
    """WGS84 position of the world origin."""

    lat_deg: float = Field(ge=-90.0, le=90.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)
    alt_m: float = Field(description="AMSL altitude of the world origin (m)")

    @field_validator("lat_deg", "lon_deg", "alt_m")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v


class Water(_Model):
    z_m: float
    footprint: list[tuple[float, float]]

    @field_validator("footprint", mode="before")
    @classmethod
    def _polygon(cls, v: object) -> list[tuple[float, float]]:
        return [tuple(p) for p in _check_polygon(v).tolist()]  # type: ignore[arg-type]

    @property
    def footprint_xy(self) -> np.ndarray:
        return np.asarray(self.footprint, dtype=np.float64)


class Element(_Model):
    """One vertical prism of the structure."""

    name: str = Field(min_length=1)
    kind: ElementKind
    footprint: list[tuple[float, float]]
    base_z_m: float
    top_z_m: float
    inspect: bool = True

    @field_validator("footprint", mode="before")
    @classmethod
    def _polygon(cls, v: object) -> list[tuple[float, float]]:
        if not isinstance(v, list | tuple):
            raise ValueError("must be a list of [x, y] pairs")
        try:
            xy = _check_polygon(v)  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise ValueError(str(exc)) from exc
        return [tuple(p) for p in xy.tolist()]  # type: ignore[misc]

    @field_validator("base_z_m", "top_z_m")
    @classmethod
    def _finite(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("must be finite")
        return v

    @model_validator(mode="after")
    def _heights(self) -> Element:
        if self.top_z_m <= self.base_z_m:
            raise ValueError(f"top_z_m ({self.top_z_m}) must be above base_z_m ({self.base_z_m})")
        return self

    @property
    def footprint_xy(self) -> np.ndarray:
        """(N, 2) counter-clockwise footprint, m."""
        return np.asarray(self.footprint, dtype=np.float64)

    @property
    def height_m(self) -> float:
        return self.top_z_m - self.base_z_m


class Structure(_Model):
    """A bridge (or any structure) made of vertical prisms, with its geodetic anchor."""

    name: str = "structure"
    anchor: Anchor
    ground_z_m: float = 0.0
    water: Water | None = None
    elements: list[Element] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique_names(self) -> Structure:
        seen: set[str] = set()
        for i, el in enumerate(self.elements):
            if el.name in seen:
                raise ValueError(f"elements[{i}]: element name '{el.name}' is used twice")
            seen.add(el.name)
        return self

    def element(self, name: str) -> Element:
        for el in self.elements:
            if el.name == name:
                return el
        raise KeyError(f"no element '{name}' in structure '{self.name}'")

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min xyz, max xyz) of all elements, m."""
        lo = np.array([np.inf, np.inf, np.inf])
        hi = -lo
        for el in self.elements:
            xy = el.footprint_xy
            lo = np.minimum(lo, [*xy.min(axis=0), el.base_z_m])
            hi = np.maximum(hi, [*xy.max(axis=0), el.top_z_m])
        return lo, hi

    def floor_z(self, xy: np.ndarray) -> np.ndarray:
        """Height of the ground or water surface below points (N, 2), m."""
        from matplotlib.path import Path as MplPath

        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        z = np.full(len(xy), self.ground_z_m)
        if self.water is not None:
            inside = MplPath(self.water.footprint_xy).contains_points(xy)
            z[inside] = self.water.z_m
        return z

    def to_yaml(self, path: Path | str) -> None:
        Path(path).write_text(self.to_yaml_text())

    def to_yaml_text(self) -> str:
        data = self.model_dump(mode="json", exclude_none=True)
        for el in data["elements"]:
            el["footprint"] = [list(p) for p in el["footprint"]]
        if "water" in data:
            data["water"]["footprint"] = [list(p) for p in data["water"]["footprint"]]
        return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def _where(loc: tuple, data: object) -> str:
    """`elements[2] (pier2).top_z_m` for a pydantic error location."""
    out = ""
    node = data
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
            name = None
            if isinstance(node, list) and 0 <= part < len(node):
                node = node[part]
                name = node.get("name") if isinstance(node, dict) else None
            else:
                node = None
            if name and out.startswith("elements") and out.count("[") == 1:
                out += f" ({name})"
        else:
            out += ("." if out else "") + str(part)
            node = node.get(part) if isinstance(node, dict) else None
    return out or "(top level)"


def structure_from_dict(data: object, source: Path | str = "<structure>") -> Structure:
    """Validate a parsed structure description; StructureError names the field on failure."""
    if not isinstance(data, dict):
        raise StructureError(source, "expected a mapping with 'anchor' and 'elements'")
    try:
        structure = Structure.model_validate(data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            loc = tuple(p for p in err["loc"] if p not in ("function-after", "function-before"))
            msg = err["msg"].removeprefix("Value error, ")
            problems.append(f"{_where(loc, data)}: {msg}")
        raise StructureError(source, "; ".join(problems)) from None
    for i, raw in enumerate(data.get("elements", [])):
        if isinstance(raw, dict):
            extra = sorted(set(raw) - set(Element.model_fields))
            if extra:
                log.warning(
                    "%s: elements[%d] (%s): unknown keys ignored: %s", source, i, raw.get("name"), extra
                )
            fp = raw.get("footprint")
            try:
                if isinstance(fp, list) and _polygon_area(np.asarray(fp, dtype=float)) < 0:
                    log.warning(
                        "%s: elements[%d] (%s): footprint is clockwise; reversed", source, i, raw.get("name")
                    )
            except (TypeError, ValueError):
                pass
    return structure


def load_structure(path: Path | str) -> Structure:
    """Read and validate a structure.yaml."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise StructureError(path, f"cannot read structure file ({exc.strerror})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise StructureError(path, f"not valid YAML{where}: {problem}") from exc
    return structure_from_dict(data, path)
