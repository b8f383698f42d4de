"""QGroundControl .plan files (JSON; docs: QGroundControl dev guide, "Plan File Format").

Written like QGroundControl writes them (keys sorted, 4-space indent, NaN as null,
plannedHomePosition, geoFence v2 with polygons and circles, rallyPoints v2), plus a
`bridgescan` section that QGroundControl ignores. Reading accepts what QGroundControl writes:
SimpleItems, and Survey/CorridorScan ComplexItems through the mission items they store;
a StructureScan complex item stores no items and is refused with a clear message.
`read_plan(write_plan(b))` gives `b` back exactly, and writing it again gives the same bytes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from flight.mission.items import (
    FRAME_GLOBAL_RELATIVE_ALT,
    GLOBAL_FRAMES,
    FenceCircle,
    FencePolygon,
    MissionItem,
    PlanBundle,
)


class PlanFileError(ValueError):
    """A .plan (or .waypoints) file cannot be used; names the file and the entry."""

    def __init__(self, path: Path | str, message: str):
        super().__init__(f"{path}: {message}")


def _num(v: float) -> float | int | None:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    return v


def _altitude_mode(frame: int) -> int:
    return 1 if frame == FRAME_GLOBAL_RELATIVE_ALT else 2 if frame == 0 else 0


def plan_dict(bundle: PlanBundle) -> dict:
    items = []
    for i, it in enumerate(bundle.items):
        d: dict = {
            "autoContinue": bool(it.autocontinue),
            "command": int(it.command),
            "doJumpId": i + 1,
            "frame": int(it.frame),
            "params": [_num(float(p)) for p in it.params],
            "type": "SimpleItem",
        }
        if it.frame in GLOBAL_FRAMES and it.has_position:
            d["AMSLAltAboveTerrain"] = None
            d["Altitude"] = _num(float(it.z))
            d["AltitudeMode"] = _altitude_mode(it.frame)
        items.append(dict(sorted(d.items())))
    fence = {
        "circles": [
            {
                "circle": {"center": [c.center[0], c.center[1]], "radius": c.radius_m},
                "inclusion": c.inclusion,
                "version": 1,
            }
            for c in bundle.fence_circles
        ],
        "polygons": [
            {"inclusion": p.inclusion, "polygon": [[lat, lon] for lat, lon in p.vertices], "version": 1}
            for p in bundle.fence_polygons
        ],
        "version": 2,
    }
    out = {
        "fileType": "Plan",
        "geoFence": fence,
        "groundStation": bundle.ground_station,
        "mission": {
            "cruiseSpeed": bundle.cruise_speed_m_s,
            "firmwareType": bundle.firmware_type,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": bundle.hover_speed_m_s,
            "items": items,
            "plannedHomePosition": list(bundle.home),
            "vehicleType": bundle.vehicle_type,
            "version": 2,
        },
        "rallyPoints": {"points": [list(p) for p in bundle.rally_points], "version": 2},
        "version": 1,
    }
    if bundle.extra:
        out["bridgescan"] = bundle.extra
    return dict(sorted(out.items()))


def plan_text(bundle: PlanBundle) -> str:
    return json.dumps(plan_dict(bundle), indent=4, allow_nan=False) + "\n"


def write_plan(bundle: PlanBundle, path: Path | str) -> Path:
    path = Path(path)
    path.write_text(plan_text(bundle))
    return path


def _f(v: object, where: str, path: Path | str) -> float:
    if v is None:
        return float("nan")
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise PlanFileError(path, f"{where}: expected a number, got {v!r}")
    return float(v)


def _simple_item(d: object, where: str, path: Path | str) -> MissionItem:
    if not isinstance(d, dict):
        raise PlanFileError(path, f"{where}: expected an object")
    for key in ("command", "frame", "params"):
        if key not in d:
            raise PlanFileError(path, f"{where}: missing '{key}'")
    params = d["params"]
    if not isinstance(params, list) or len(params) != 7:
        raise PlanFileError(path, f"{where}.params: expected 7 values")
    p = [_f(v, f"{where}.params[{k}]", path) for k, v in enumerate(params)]
    cmd, frame = d["command"], d["frame"]
    if not isinstance(cmd, int) or not isinstance(frame, int):
        raise PlanFileError(path, f"{where}: 'command' and 'frame' must be integers")
    return MissionItem(int(cmd), int(frame), *p, autocontinue=bool(d.get("autoContinue", True)))


def _items(raw: list, path: Path | str) -> list[MissionItem]:
    out: list[MissionItem] = []
    for i, d in enumerate(raw):
        where = f"mission.items[{i}]"
        if not isinstance(d, dict):
            raise PlanFileError(path, f"{where}: expected an object")
        kind = d.get("type")
        if kind == "SimpleItem":
            out.append(_simple_item(d, where, path))
        elif kind == "ComplexItem":
            ctype = d.get("complexItemType", "?")
            tsci = d.get("TransectStyleComplexItem")
            if isinstance(tsci, dict) and isinstance(tsci.get("Items"), list):
                for k, sub in enumerate(tsci["Items"]):
                    out.append(
                        _simple_item(sub, f"{where} ({ctype}).TransectStyleComplexItem.Items[{k}]", path)
                    )
            else:
                raise PlanFileError(
                    path,
                    f"{where}: complex item '{ctype}' stores no mission items in the file "
                    "(QGroundControl generates them); convert it to waypoints in QGroundControl "
                    "or plan the structure with `bridgescan plan`",
                )
        else:
            raise PlanFileError(path, f"{where}: unknown item type {kind!r}")
    return out


def plan_from_dict(data: object, path: Path | str = "<plan>") -> PlanBundle:
    if not isinstance(data, dict):
        raise PlanFileError(path, "not a plan: expected a JSON object")
    if data.get("fileType") != "Plan":
        raise PlanFileError(path, f"fileType is {data.get('fileType')!r}, expected 'Plan'")
    mission = data.get("mission")
    if not isinstance(mission, dict):
        raise PlanFileError(path, "missing 'mission' object")
    if mission.get("version") not in (2, None):
        raise PlanFileError(path, f"mission.version {mission.get('version')!r} is not supported (2)")
    raw = mission.get("items")
    if not isinstance(raw, list):
        raise PlanFileError(path, "mission.items: expected a list")
    home = mission.get("plannedHomePosition")
    if not (isinstance(home, list) and len(home) == 3):
        raise PlanFileError(path, "mission.plannedHomePosition: expected [lat, lon, alt]")
    home_t = tuple(_f(v, "mission.plannedHomePosition", path) for v in home)
    fence = data.get("geoFence") or {}
    polys, circles = [], []
    for i, pd in enumerate(fence.get("polygons", []) or []):
        verts = pd.get("polygon") if isinstance(pd, dict) else None
        if not isinstance(verts, list) or len(verts) < 3:
            raise PlanFileError(
                path, f"geoFence.polygons[{i}].polygon: expected at least 3 [lat, lon] points"
            )
        pts = [
            (_f(v[0], f"geoFence.polygons[{i}]", path), _f(v[1], f"geoFence.polygons[{i}]", path))
            for v in verts
        ]
        polys.append(FencePolygon(pts, bool(pd.get("inclusion", True))))
    for i, cd in enumerate(fence.get("circles", []) or []):
        try:
            c = cd["circle"]
            circles.append(
                FenceCircle(
                    (float(c["center"][0]), float(c["center"][1])),
                    float(c["radius"]),
                    bool(cd.get("inclusion", True)),
                )
            )
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise PlanFileError(
                path, f"geoFence.circles[{i}]: expected circle.center and circle.radius"
            ) from exc
    rally = []
    for i, r in enumerate((data.get("rallyPoints") or {}).get("points", []) or []):
        if not (isinstance(r, list) and len(r) == 3):
            raise PlanFileError(path, f"rallyPoints.points[{i}]: expected [lat, lon, alt]")
        rally.append(tuple(_f(v, f"rallyPoints.points[{i}]", path) for v in r))
    return PlanBundle(
        items=_items(raw, path),
        home=home_t,  # type: ignore[arg-type]
        fence_polygons=polys,
        fence_circles=circles,
        rally_points=rally,  # type: ignore[arg-type]
        firmware_type=int(mission.get("firmwareType", 0)),
        vehicle_type=int(mission.get("vehicleType", 2)),
        cruise_speed_m_s=_f(mission.get("cruiseSpeed", 15.0), "mission.cruiseSpeed", path),
        hover_speed_m_s=_f(mission.get("hoverSpeed", 5.0), "mission.hoverSpeed", path),
        ground_station=str(data.get("groundStation", "")),
        extra=dict(data.get("bridgescan") or {}),
    )


def read_plan(path: Path | str) -> PlanBundle:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise PlanFileError(path, f"cannot read ({exc.strerror})") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(
            path, f"not valid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from exc
    return plan_from_dict(data, path)
