"""The live flight display (rich): sortie, mode, mission item i/N, distance to the structure,
battery, GPS, link age, and the vehicle's last message."""

from __future__ import annotations

import math
from dataclasses import dataclass

from rich.console import Group
from rich.markup import escape
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table

from flight.link.connection import VehicleState


@dataclass
class FlightView:
    sortie: int
    sorties: int
    items_total: int
    item_name: str = ""
    clearance_m: float = math.nan
    min_clearance_m: float = math.inf
    altitude_m: float = math.nan
    speed_m_s: float = math.nan
    elapsed_s: float = 0.0
    link_age_s: float = 0.0
    note: str = ""


def _f(v: float, fmt: str, unit: str) -> str:
    return "-" if not math.isfinite(v) else f"{v:{fmt}} {unit}"


def _styled(text: str, style: str) -> str:
    return f"[{style}]{text}[/]" if style else text


def render(state: VehicleState, view: FlightView) -> Panel:
    seq = max(state.mission_current, 0)
    head = Table.grid(padding=(0, 2))
    head.add_column(justify="right", style="bold")
    head.add_column()
    head.add_row("sortie", f"{view.sortie}/{view.sorties}")
    head.add_row("mode", f"{state.mode or '?'} ({'armed' if state.armed else 'disarmed'})")
    head.add_row("item", f"{seq}/{max(view.items_total - 1, 0)} {view.item_name}")
    clear_style = "red" if math.isfinite(view.clearance_m) and view.clearance_m < 1.0 else ""
    head.add_row(
        "to structure",
        _styled(_f(view.clearance_m, ".2f", "m"), clear_style)
        + f" (closest so far {_f(view.min_clearance_m, '.2f', 'm')})",
    )
    head.add_row(
        "altitude / speed", f"{_f(view.altitude_m, '.1f', 'm')} / {_f(view.speed_m_s, '.1f', 'm/s')}"
    )
    batt_style = "red" if math.isfinite(state.battery_pct) and state.battery_pct < 30 else ""
    head.add_row(
        "battery",
        _styled(_f(state.battery_pct, ".0f", "%"), batt_style)
        + f" {_f(state.battery_voltage_v, '.1f', 'V')}",
    )
    head.add_row("GPS", f"fix {state.gps_fix_type}, {state.satellites} satellites")
    link_style = "red" if view.link_age_s > 2.0 else ""
    head.add_row("link", _styled(f"last heartbeat {view.link_age_s:.1f} s ago", link_style))
    head.add_row("elapsed", f"{view.elapsed_s:.0f} s")
    if state.statustext:
        head.add_row("vehicle says", escape(state.statustext[-1][2]))
    if view.note:
        head.add_row("note", _styled(escape(view.note), "yellow"))
    bar = ProgressBar(total=max(view.items_total - 1, 1), completed=min(seq, max(view.items_total - 1, 1)))
    return Panel(Group(head, bar), title="bridgescan fly", subtitle="Ctrl-C: return to launch")
