"""Defect classes and the ground-truth defects file of simulated logs (`defects_gt.json`).

Class ids are shared by label images (uint8 PNG per frame), detections and the map:
0 no_defect, 1 crack, 2 spalling. All geometry is in the world frame (local ENU, m).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from flightlog.errors import LogError

DEFECT_CLASSES: tuple[str, ...] = ("no_defect", "crack", "spalling")
CLASS_ID: dict[str, int] = {name: i for i, name in enumerate(DEFECT_CLASSES)}

DefectKind = Literal["crack", "spalling"]


@dataclass
class DefectTruth:
    """One true defect. Spalls have `outline_world`; cracks have `polylines_world` and widths."""

    id: str
    kind: DefectKind
    element: str  # structure element it lies on (e.g. "pier1")
    centroid_world: list[float]  # (3,) on the original surface
    normal_world: list[float]  # (3,) outward surface normal
    area_m2: float  # spall: opening area; crack: length x mean width
    extent_m: float  # largest dimension across the defect
    outline_world: list[list[float]] = field(default_factory=list)  # spall opening polygon (N, 3)
    polylines_world: list[list[list[float]]] = field(default_factory=list)  # crack branches, each (M, 3)
    widths_m: list[list[float]] = field(default_factory=list)  # crack width at each polyline vertex
    max_depth_m: float | None = None  # spall depth below the surface
    mean_depth_m: float | None = None
    volume_m3: float | None = None
    length_m: float | None = None  # crack: total length of all branches
    max_width_m: float | None = None
    mean_width_m: float | None = None
    rebar_exposed: bool = False

    @property
    def class_id(self) -> int:
        return CLASS_ID[self.kind]


@dataclass
class DistractorTruth:
    """Something that looks like a defect but is not (formwork joint, stain, shadow, marking, tie hole)."""

    id: str
    kind: str
    element: str
    centroid_world: list[float]
    outline_world: list[list[float]] = field(default_factory=list)


@dataclass
class DefectsTruth:
    defects: list[DefectTruth] = field(default_factory=list)
    distractors: list[DistractorTruth] = field(default_factory=list)
    frame: str = "world_enu"
    world_seed: int | None = None

    def of_kind(self, kind: DefectKind) -> list[DefectTruth]:
        return [d for d in self.defects if d.kind == kind]

    def to_json(self, path: Path | str) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(asdict(self), indent=1, default=_to_builtin))
        tmp.replace(path)

    @classmethod
    def from_json(cls, path: Path | str) -> DefectsTruth:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except OSError as exc:
            raise LogError(path, f"cannot read defects file ({exc.strerror})") from exc
        except json.JSONDecodeError as exc:
            raise LogError(path, f"not valid JSON: {exc}") from exc
        try:
            defects = [DefectTruth(**d) for d in data.get("defects", [])]
            distractors = [DistractorTruth(**d) for d in data.get("distractors", [])]
        except TypeError as exc:
            raise LogError(path, f"unexpected defect fields: {exc}") from exc
        for d in defects:
            if d.kind not in ("crack", "spalling"):
                raise LogError(path, f"defect {d.id}: unknown kind '{d.kind}'")
        return cls(defects, distractors, data.get("frame", "world_enu"), data.get("world_seed"))


def _to_builtin(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot serialise {type(obj).__name__}")
