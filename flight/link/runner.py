"""Fly a planned inspection: for each sortie, upload and verify fence, rally points and
mission; run the preflight checks; arm; start the mission (it takes off by itself); watch it
with a live display while recording telemetry; Ctrl-C switches to RTL; report at the end.

Nothing is armed before the whole plan of the sortie is on the vehicle and read back
identical; a failed upload clears what it left on the vehicle.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mav
from rich.console import Console
from rich.live import Live
from rich.table import Table

from flight.config import FlightConfig
from flight.geo import geodetic_to_enu
from flight.link.connection import VehicleLink
from flight.link.display import FlightView, render
from flight.link.errors import LinkError, PreflightError
from flight.link.preflight import HOME_TOLERANCE_M, Check, geometry_checks, vehicle_checks, wait_ready
from flight.link.telemetry import TelemetryCsv, enu_position, record_from_state
from flight.link.transfer import upload_verified
from flight.mission.items import MissionItem, PlanBundle
from flight.planner.geometry import StructureGeometry
from flight.structure import Structure

DISPLAY_HZ = 4.0
LINK_GIVE_UP_S = 60.0  # stop watching after this long without a heartbeat (the vehicle flies on)


@dataclass
class SortieResult:
    sortie: int
    plan: str
    outcome: str  # completed | aborted | failsafe | ended early | link lost | not flown
    detail: str = ""
    items_total: int = 0
    last_item: int = -1
    duration_s: float = 0.0
    distance_m: float = 0.0
    min_clearance_m: float = math.inf
    battery_start_pct: float = math.nan
    battery_end_pct: float = math.nan
    upload_s: float = 0.0
    checks: list[dict] = field(default_factory=list)


@dataclass
class FlightReport:
    sorties: list[SortieResult]
    telemetry: str | None = None

    @property
    def ok(self) -> bool:
        return bool(self.sorties) and all(s.outcome == "completed" for s in self.sorties)

    def table(self) -> Table:
        t = Table(title="Flight report")
        for c in ("sortie", "outcome", "items", "time s", "flown m", "closest m", "battery %", "detail"):
            t.add_column(c, justify="left" if c in ("outcome", "detail") else "right")
        for s in self.sorties:
            style = "green" if s.outcome == "completed" else "red"
            t.add_row(
                str(s.sortie),
                f"[{style}]{s.outcome}[/]",
                f"{max(s.last_item, 0)}/{max(s.items_total - 1, 0)}",
                f"{s.duration_s:.0f}",
                f"{s.distance_m:.0f}",
                "-" if not math.isfinite(s.min_clearance_m) else f"{s.min_clearance_m:.2f}",
                f"{s.battery_start_pct:.0f} -> {s.battery_end_pct:.0f}",
                s.detail,
            )
        return t

    def to_dict(self) -> dict:
        def clean(v: object) -> object:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, list):
                return [clean(x) for x in v]
            return v

        return {
            "ok": self.ok,
            "telemetry": self.telemetry,
            "sorties": [clean(asdict(s)) for s in self.sorties],
        }


BetweenSorties = Callable[[int], bool]  # called after sortie k lands; False stops


class MissionRunner:
    def __init__(
        self,
        link: VehicleLink,
        plans: list[tuple[str, PlanBundle]],
        structure: Structure | None,
        config: FlightConfig,
        log_dir: Path | str | None = None,
        console: Console | None = None,
        live: bool = True,
        between_sorties: BetweenSorties | None = None,
        ready_timeout_s: float = 60.0,
    ):
        self.link = link
        self.plans = plans
        self.structure = structure
        self.cfg = config
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.console = console or Console()
        self.live = live
        self.between_sorties = between_sorties
        self.ready_timeout_s = ready_timeout_s
        self.geometry = StructureGeometry(structure) if structure is not None else None
        self.telemetry: TelemetryCsv | None = None
        self._restore: dict[str, float] = {}

    # ------------------------------------------------------------------ public
    def run(self) -> FlightReport:
        results: list[SortieResult] = []
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self.telemetry = TelemetryCsv(self.log_dir)
            if not (self.log_dir / "mission.plan").exists() and self.plans:
                (self.log_dir / "mission.plan").write_text(
                    Path(self.plans[0][0]).read_text() if Path(self.plans[0][0]).is_file() else "{}"
                )
        try:
            for k, (name, bundle) in enumerate(self.plans, start=1):
                if k > 1 and self.between_sorties is not None and not self.between_sorties(k - 1):
                    results.append(SortieResult(k, name, "not flown", "stopped between sorties"))
                    break
                res = self._sortie(k, name, bundle)
                results.append(res)
                if res.outcome != "completed":
                    break
        finally:
            self._restore_params()
            if self.telemetry is not None:
                self.telemetry.close()
        report = FlightReport(results, str(self.telemetry.path) if self.telemetry else None)
        if self.log_dir is not None:
            (self.log_dir / "flight_report.yaml").write_text(
                yaml.safe_dump(report.to_dict(), sort_keys=False)
            )
        return report

    # ------------------------------------------------------------------ steps
    def _mission_items(self, bundle: PlanBundle) -> list[MissionItem]:
        if self.link.state.is_ardupilot:
            return [bundle.home_item(), *bundle.items]
        return list(bundle.items)

    def _say(self, text: str) -> None:
        self.console.print(text)

    def _relative_to_home(self, bundle: PlanBundle) -> tuple[PlanBundle, np.ndarray]:
        """The plan moved onto the vehicle's own home (LinkConfig.relative_to_home), and that
        offset in the world frame (zero when not moved)."""
        s = self.link.state
        if not self.cfg.link.relative_to_home or s.home is None or self.structure is None:
            return bundle, np.zeros(3)
        anchor = self.structure.anchor
        v = geodetic_to_enu(np.array([[s.home[0], s.home[1], bundle.home[2]]]), anchor)[0]
        p = geodetic_to_enu(np.array([bundle.home]), anchor)[0]
        offset = np.array([v[0] - p[0], v[1] - p[1], 0.0])
        if np.linalg.norm(offset) > HOME_TOLERANCE_M:
            return bundle, np.zeros(3)  # the preflight home check will refuse it
        self._say(f"  flying relative to the vehicle's home ({np.linalg.norm(offset):.2f} m from the plan's)")
        return bundle.shifted(s.home[0] - bundle.home[0], s.home[1] - bundle.home[1]), offset

    def _upload(self, bundle: PlanBundle) -> tuple[float, list[MissionItem]]:
        link = self.link
        t = 0.0
        fence = bundle.fence_items()
        if fence:
            t += upload_verified(link, fence, mav.MAV_MISSION_TYPE_FENCE)
            self._say(f"  fence: {len(fence)} items uploaded and verified")
        rally = bundle.rally_items()
        if rally:
            try:
                t += upload_verified(link, rally, mav.MAV_MISSION_TYPE_RALLY)
                self._say(f"  rally points: {len(rally)} uploaded and verified")
            except LinkError as exc:
                self._say(f"  [yellow]rally points not accepted ({exc}); RTL returns to home[/]")
        items = self._mission_items(bundle)
        with self.console.status(f"  uploading {len(items)} mission items") as status:

            def progress(i: int, n: int) -> None:
                status.update(f"  uploading mission item {i}/{n}")

            t += upload_verified(link, items, mav.MAV_MISSION_TYPE_MISSION, progress)
        self._say(f"  mission: {len(items)} items uploaded and verified")
        return t, items

    def _vehicle_setup(self, bundle: PlanBundle) -> list[Check]:
        """Fence on (and its ceiling), and on ArduPilot the yaw behaviour the plan relies on."""
        link = self.link
        out = []
        if link.state.is_ardupilot:
            if self.cfg.link.ardupilot_set_params:
                # keep CONDITION_YAW headings over waypoints; reach waypoints within the plan's radius
                wanted = {
                    "WP_YAW_BEHAVIOR": 0.0,
                    "WPNAV_RADIUS": 100.0 * self.cfg.planner.acceptance_radius_m,
                }
                for name, value in wanted.items():
                    old = link.get_param(name)
                    if old is None:
                        out.append(Check(name, False, "the vehicle does not answer for it"))
                        continue
                    if abs(old - value) > 1e-6:
                        self._restore.setdefault(name, old)
                        link.set_param(name, value)
                    out.append(Check(name, True, f"{value:g} (was {old:g}; restored after the flight)"))
            top = max((it.z for it in bundle.items if it.has_position), default=0.0)
            fence_alt = link.get_param("FENCE_ALT_MAX")
            if fence_alt is not None:
                out.append(
                    Check(
                        "fence ceiling",
                        fence_alt >= top,
                        f"FENCE_ALT_MAX {fence_alt:g} m, highest waypoint {top:.1f} m above home",
                    )
                )
        if bundle.fence_polygons or bundle.fence_circles:
            if link.state.is_px4:
                action = link.get_param("GF_ACTION")
                out.append(
                    Check(
                        "fence enabled",
                        action is not None and action > 0,
                        f"GF_ACTION {action:g}" if action is not None else "no GF_ACTION parameter",
                    )
                )
            else:
                try:
                    link.command(mav.MAV_CMD_DO_FENCE_ENABLE, 1, name="enable fence", retries=3)
                    out.append(Check("fence enabled", True, "DO_FENCE_ENABLE accepted"))
                except LinkError as exc:
                    out.append(Check("fence enabled", False, str(exc)))
        return out

    def _restore_params(self) -> None:
        for name, value in self._restore.items():
            with contextlib.suppress(Exception):
                self.link.set_param(name, value)
        self._restore.clear()

    def _sortie(self, k: int, name: str, bundle: PlanBundle) -> SortieResult:
        link = self.link
        n_sorties = len(self.plans)
        self._say(f"[bold]Sortie {k}/{n_sorties}[/] ({Path(name).name}): {len(bundle.items)} mission items")
        res = SortieResult(k, name, "not flown")
        wait_ready(link, self.ready_timeout_s, self.cfg.link.preflight_min_satellites)
        checks = geometry_checks(bundle, self.structure, self.cfg, self.geometry)
        bad = [c for c in checks if not c.ok]
        if bad:
            res.checks = [asdict(c) for c in checks]
            raise PreflightError([f"{c.name}: {c.detail}" for c in bad])
        flown, offset_enu = self._relative_to_home(bundle)
        try:
            res.upload_s, items = self._upload(flown)
        except LinkError as exc:
            res.detail = str(exc)
            raise
        res.items_total = len(items)
        checks += self._vehicle_setup(bundle)
        checks += vehicle_checks(link, bundle, self.structure, self.cfg)
        res.checks = [asdict(c) for c in checks]
        self._print_checks(checks)
        bad = [c for c in checks if not c.ok]
        if bad:
            raise PreflightError([f"{c.name}: {c.detail}" for c in bad])
        res.battery_start_pct = link.state.battery_pct
        # what the previous sortie reached says nothing about this one (its last index may be lower)
        link.state.last_reached = -1
        link.state.mission_current = -1
        try:
            if link.state.is_ardupilot:
                link.set_mode("GUIDED")
            link.arm()
            self._say("  armed; starting the mission (it takes off by itself)")
            # from the first item (ArduPilot's 0 is home), not wherever the previous sortie ended:
            # first_item 0 would resume at the vehicle's current item
            first = 1 if link.state.is_ardupilot else 0
            link.command(mav.MAV_CMD_MISSION_START, first, 0, name="start mission", retries=5)
        except (KeyboardInterrupt, LinkError):
            self._disarm_if_on_ground()
            raise
        self._watch(res, bundle, items, k, n_sorties, offset_enu)
        res.battery_end_pct = link.state.battery_pct
        return res

    def _disarm_if_on_ground(self) -> None:
        """After a failed start: do not leave the vehicle armed on the ground."""
        link = self.link
        with contextlib.suppress(Exception):
            link.pump(0.5)
            if link.state.armed and link.state.relative_alt_m < 0.5:
                link.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, name="disarm", retries=3)

    def _print_checks(self, checks: list[Check]) -> None:
        t = Table(title="Preflight", show_header=False)
        for c in checks:
            t.add_row("[green]ok[/]" if c.ok else "[red]FAIL[/]", c.name, c.detail)
        self.console.print(t)

    # ------------------------------------------------------------------ watch
    def _watch(
        self,
        res: SortieResult,
        bundle: PlanBundle,
        items: list[MissionItem],
        k: int,
        n: int,
        offset_enu: np.ndarray,
    ) -> None:
        link = self.link
        cfg = self.cfg
        anchor = self.structure.anchor if self.structure is not None else None
        home_z = float(geodetic_to_enu(np.array([bundle.home]), anchor)[0][2]) if anchor is not None else None
        last_index = len(items) - 1
        view = FlightView(k, n, len(items))
        t0 = time.monotonic()
        last_rec = last_draw = -math.inf
        prev_p: np.ndarray | None = None
        flew = False
        aborting = False
        period = 1.0 / cfg.link.telemetry_rate_hz
        live = (
            Live(
                render(link.state, view), console=self.console, refresh_per_second=DISPLAY_HZ, transient=False
            )
            if self.live
            else contextlib.nullcontext()
        )
        with live:
            while True:
                try:
                    link.pump(0.05)
                    s = link.state
                    now = time.monotonic()
                    view.elapsed_s = now - t0
                    view.link_age_s = link.heartbeat_age_s()
                    if 0 <= s.mission_current < len(items):
                        view.item_name = items[s.mission_current].name
                    p = (
                        enu_position(s, anchor, home_z) - offset_enu
                        if anchor is not None
                        else np.full(3, np.nan)
                    )
                    if np.all(np.isfinite(p)):
                        if self.geometry is not None:
                            view.clearance_m = float(self.geometry.clearance(p[None])[0])
                            if (s.armed and not s.on_ground) or flew:
                                view.min_clearance_m = min(view.min_clearance_m, view.clearance_m)
                        if prev_p is not None and s.armed:
                            res.distance_m += float(np.linalg.norm(p - prev_p))
                        prev_p = p
                    vn, ve, _vd = s.v_ned_m_s
                    view.speed_m_s = math.hypot(vn, ve) if math.isfinite(vn) else math.nan
                    view.altitude_m = s.relative_alt_m
                    if now - last_rec >= period and self.telemetry is not None and anchor is not None:
                        self.telemetry.write(record_from_state(s, anchor, home_z_m=home_z))
                        last_rec = now
                    if self.live and now - last_draw >= 1.0 / DISPLAY_HZ:
                        live.update(render(s, view))  # type: ignore[union-attr]
                        last_draw = now
                    if s.armed and s.relative_alt_m > 0.5:
                        flew = True
                    res.last_item = max(res.last_item, s.last_reached, s.mission_current if flew else -1)
                    # ---- how the sortie ends
                    if view.link_age_s > LINK_GIVE_UP_S:
                        res.outcome, res.detail = "link lost", f"no heartbeat for {view.link_age_s:.0f} s"
                        break
                    if view.link_age_s > cfg.link.heartbeat_timeout_s:
                        view.note = "LINK LOST: the vehicle continues on its own (its failsafes apply)"
                        continue
                    view.note = "ABORT: returning to launch" if aborting else ""
                    if flew and not s.armed:
                        if aborting:
                            res.outcome = "aborted"
                            res.detail = res.detail or f"Ctrl-C: {cfg.link.abort_mode}, landed"
                        elif s.last_reached >= last_index or res.last_item >= last_index:
                            res.outcome, res.detail = "completed", "landed and disarmed"
                        elif res.outcome == "failsafe":
                            pass
                        else:
                            res.outcome, res.detail = "ended early", f"disarmed at item {res.last_item}"
                        break
                    if (
                        flew
                        and s.armed
                        and not aborting
                        and s.mode not in ("AUTO", "MISSION", "AUTO.MISSION")
                        and res.outcome != "failsafe"
                    ):
                        res.outcome = "failsafe"
                        res.detail = f"the vehicle switched to {s.mode}" + (
                            f": {link.last_statustext(10)}" if link.last_statustext(10) else ""
                        )
                        view.note = res.detail
                    if not flew and now - t0 > cfg.link.land_timeout_s:
                        res.outcome, res.detail = "ended early", "the vehicle did not take off"
                        break
                except KeyboardInterrupt:
                    if aborting:
                        res.outcome = "aborted"
                        res.detail = f"Ctrl-C twice: stopped watching, the vehicle is in {link.state.mode}"
                        break
                    aborting = True
                    self._abort()
        res.duration_s = time.monotonic() - t0
        res.min_clearance_m = view.min_clearance_m

    def _abort(self) -> None:
        mode = self.cfg.link.abort_mode
        self._say(f"[bold red]Ctrl-C: switching to {mode}[/] (Ctrl-C again stops watching)")
        try:
            self.link.set_mode(mode)
        except LinkError as exc:
            self._say(f"[red]could not switch to {mode}: {exc}[/]")


def load_sorties(plan_path: Path | str, only: int | None = None) -> list[tuple[str, PlanBundle]]:
    """The sorties to fly from a plan: the plan itself and the sortie plans after it (listed in
    its bridgescan section), or only sortie `only`."""
    from flight.mission.qgc_plan import read_plan

    plan_path = Path(plan_path)
    first = read_plan(plan_path)
    files = list(first.extra.get("sortie_files") or [plan_path.name])
    this = int(first.extra.get("sortie", 1))
    if only is not None:
        if not 1 <= only <= len(files):
            raise LinkError(f"{plan_path}: no sortie {only} (the plan has {len(files)})")
        files = [files[only - 1]]
    else:
        files = files[this - 1 :]
    out = []
    for name in files:
        path = plan_path.with_name(name)
        if not path.is_file():
            raise LinkError(f"{plan_path}: sortie plan '{name}' listed in it is missing")
        out.append((str(path), first if path == plan_path else read_plan(path)))
    return out
