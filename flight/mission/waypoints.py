"""The plain-text mission format 'QGC WPL 110' (ArduPilot .waypoints, Mission Planner, QGC).

    QGC WPL 110
    <index> <current> <frame> <command> <p1> <p2> <p3> <p4> <x/lat> <y/lon> <z/alt> <autocontinue>

tab separated; line 0 is the home position (ArduPilot's mission item 0). Unset (NaN) params
are written as 0, the value these tools use.
"""

from __future__ import annotations

import math
from pathlib import Path

from flight.mission.items import MissionItem, PlanBundle
from flight.mission.qgc_plan import PlanFileError

HEADER = "QGC WPL 110"


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "0"
    return repr(float(v))


def waypoints_text(bundle: PlanBundle) -> str:
    lines = [HEADER]
    for i, it in enumerate([bundle.home_item(), *bundle.items]):
        fields = [
            str(i),
            "1" if i == 0 else "0",
            str(it.frame),
            str(it.command),
            *(_fmt(p) for p in it.params),
            "1" if it.autocontinue else "0",
        ]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def write_waypoints(bundle: PlanBundle, path: Path | str) -> Path:
    path = Path(path)
    path.write_text(waypoints_text(bundle))
    return path


def read_waypoints(path: Path | str) -> tuple[tuple[float, float, float], list[MissionItem]]:
    """(home lat/lon/alt, items after home) of a .waypoints file."""
    path = Path(path)
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    except OSError as exc:
        raise PlanFileError(path, f"cannot read ({exc.strerror})") from exc
    if not lines or not lines[0].startswith("QGC WPL"):
        raise PlanFileError(path, "line 1: expected the header 'QGC WPL 110'")
    items: list[MissionItem] = []
    for n, line in enumerate(lines[1:], start=2):
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) != 12:
            raise PlanFileError(path, f"line {n}: expected 12 fields, got {len(parts)}")
        try:
            frame, cmd = int(parts[2]), int(parts[3])
            vals = [float(v) for v in parts[4:11]]
            auto = bool(int(parts[11]))
        except ValueError as exc:
            raise PlanFileError(path, f"line {n}: {exc}") from exc
        items.append(MissionItem(cmd, frame, *vals, autocontinue=auto))
    if not items:
        raise PlanFileError(path, "no home line")
    home = items[0]
    return (home.x, home.y, home.z), items[1:]
