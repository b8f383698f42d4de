"""The simulation loop: vehicle physics at the physics rate, the autopilot and its MAVLink
server at the autopilot rate, collisions with the structure and listeners after every physics
step, paced by the clock.

    sim = Simulation(SimConfig(), collisions=CollisionDetector(world))   # sim/collision.py
    sim.add_listener(lambda snap: ...)       # sim.state.SimSnapshot after every step
    sim.add_collision_listener(lambda c: ...)  # sim.collision.Collision when the vehicle crashes
    sim.run_for(10.0)                        # lockstep-style: as fast as possible
    sim.run(stop_event)                      # paced by the clock until stopped

Without a collision detector (no world loaded) the vehicle flies through the structure.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim.autopilot.core import Autopilot
from sim.autopilot.params import ParamStore
from sim.autopilot.server import MavlinkServer
from sim.clock import SimClock
from sim.collision import Collision, CollisionDetector, Contact
from sim.config import FaultConfig, SimConfig
from sim.state import SimSnapshot, SkyVisibility, StepListener
from sim.vehicle.control import PositionTarget
from sim.vehicle.dynamics import P, V, W
from sim.vehicle.vehicle import FlightSetpoint, SetpointKind, Vehicle

log = logging.getLogger(__name__)


@dataclass
class SimStats:
    steps: int = 0
    listener_time_s: float = 0.0
    real_time_factor: float = float("nan")


CollisionListener = Callable[[Collision], None]


class Simulation:
    def __init__(
        self,
        config: SimConfig | None = None,
        sky_visibility: SkyVisibility | None = None,
        collisions: CollisionDetector | None = None,
    ):
        self.cfg = config = config or SimConfig()
        self.clock = SimClock(config.clock)
        seeds = np.random.SeedSequence(config.seed).spawn(2)
        self.vehicle = Vehicle(config.vehicle, int(seeds[0].generate_state(1)[0]), sky_visibility)
        self.params = ParamStore()
        self.autopilot = Autopilot(
            config.autopilot, self.vehicle, config.origin, self.params, start_ns=self.clock.start_ns
        )
        self.server: MavlinkServer | None = None
        if config.mavlink is not None:
            mav_cfg = config.mavlink.model_copy(update={"faults": config.faults.link()})
            self.server = MavlinkServer(mav_cfg, self.autopilot, np.random.default_rng(seeds[1]))
        self.inject(config.faults)
        self.stats = SimStats()
        self._listeners: list[StepListener] = []
        self._setpoint = FlightSetpoint(SetpointKind.MOTORS_OFF)
        self._setpoint_t = 0.0
        self._ap_every = max(1, config.clock.physics_rate_hz // config.autopilot.rate_hz)
        self._ap_dt = self._ap_every * self.clock.dt_s
        self._status = self.autopilot.status()
        self._cycles = 0
        self._status_every = max(1, config.autopilot.rate_hz // config.autopilot.status_rate_hz)
        self._calls: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self.collision_detector = collisions
        self.collisions: list[Collision] = []  # every crash, in order
        self._collision_listeners: list[CollisionListener] = []

    # ------------------------------------------------------------------ API
    @property
    def t_ns(self) -> int:
        return self.clock.now_ns

    @property
    def t_s(self) -> float:
        return self.clock.elapsed_s

    @property
    def address(self) -> tuple[str, int] | None:
        return self.server.address if self.server is not None else None

    def add_listener(self, fn: StepListener) -> None:
        self._listeners.append(fn)

    def add_collision_listener(self, fn: CollisionListener) -> None:
        """fn(collision) when the vehicle crashes into the structure (in the simulation thread)."""
        self._collision_listeners.append(fn)

    def attach_collisions(self, detector: CollisionDetector | None) -> None:
        """Turn collision detection on (or off with None); from another thread, through
        `call_soon`."""
        self.collision_detector = detector
        if detector is not None:
            detector.reset()

    def remove_listener(self, fn: StepListener) -> None:
        self._listeners.remove(fn)

    def inject(self, faults: FaultConfig) -> None:
        """Apply faults now (through the SIM_ parameters, so ground stations see them)."""
        p = self.autopilot.params
        p.set("SIM_GPS_DISABLE", 1.0 if faults.gps_loss else 0.0)
        p.set("SIM_BATT_DRAIN", faults.battery_drain_factor)
        p.set("SIM_WIND_SPD", faults.wind_speed_m_s)
        p.set("SIM_WIND_DIR", faults.wind_from_deg % 360.0)
        p.set("SIM_WIND_TURB", faults.wind_turbulence_m_s)
        p.set("SIM_LINK_LOSS", faults.packet_loss_pct)
        p.set("SIM_LINK_LAT_MS", faults.latency_ms)
        if self.server is not None:
            self.server.link.faults = faults.link()

    def call_soon(self, fn: Callable[[], None]) -> None:
        """Run fn in the simulation thread between two steps (thread-safe)."""
        self._calls.put(fn)

    def snapshot(self) -> SimSnapshot:
        return SimSnapshot(self.t_ns, self.vehicle.vehicle_state(), self.vehicle.gimbal_state(), self._status)

    # ------------------------------------------------------------------ stepping
    def step(self) -> None:
        """One physics step (and an autopilot cycle when one is due)."""
        if self.stats.steps % self._ap_every == 0:
            self._autopilot_cycle()
        sp = self._setpoint
        if sp.kind is SetpointKind.TRACK and sp.target is not None:
            sp = FlightSetpoint(sp.kind, _extrapolate(sp.target, self.t_s - self._setpoint_t))
        p_before = self.vehicle.p_world.copy() if self.collision_detector is not None else None
        self.vehicle.step(self.clock.dt_s, sp)
        self.clock.advance()
        if p_before is not None:
            contact = self.collision_detector.sweep(p_before, self.vehicle.p_world)
            if contact is not None:
                self._on_contact(contact)
        self.stats.steps += 1
        if self._listeners:
            snap = self.snapshot()
            t0 = time.perf_counter()
            for fn in self._listeners:
                fn(snap)
            self.stats.listener_time_s += time.perf_counter() - t0

    def _on_contact(self, contact: Contact) -> None:
        """The vehicle touches the structure: it stops against it (no velocity into it, its
        centre a radius away), and if it was flying the motors stop, as ArduCopter's crash check
        does, and the crash is announced, kept in `collisions` and passed to the listeners."""
        s = self.vehicle.s
        n = contact.normal_world
        v_into = float(s[V] @ n)
        s[P] = contact.point_world + n * self.collision_detector.radius_m
        if v_into < 0:
            s[V] = s[V] - v_into * n
        if not self.autopilot.armed:
            return
        s[W] = 0.0
        crash = Collision(
            t_ns=self.t_ns,
            element=contact.element,
            face=contact.face,
            p_world=s[P].copy(),
            p_contact_world=contact.point_world.copy(),
            speed_m_s=max(-v_into, 0.0),
            normal_world=n.copy(),
        )
        self.collisions.append(crash)
        log.warning("crash: the vehicle hit %s (%s) at %.2f m/s", crash.element, crash.face, crash.speed_m_s)
        self.autopilot.announce(crash.message, "critical")
        self.autopilot.announce("Crash: Disarming", "critical")
        self.autopilot.disarm(force=True)
        for fn in self._collision_listeners:
            fn(crash)

    def _autopilot_cycle(self) -> None:
        while True:
            try:
                fn = self._calls.get_nowait()
            except queue.Empty:
                break
            fn()
        t = self.t_s
        if self.server is not None:
            self.server.update(t)  # receive and handle what arrived before this cycle
        self._sync_link_faults()
        self._setpoint = self.autopilot.update(t, self._ap_dt)
        self._setpoint_t = t
        if self._cycles % self._status_every == 0:
            self._status = self.autopilot.status()
        self._cycles += 1
        if self.server is not None:
            self.server.link.flush()

    def _sync_link_faults(self) -> None:
        if self.server is None:
            return
        p = self.autopilot.params
        f = self.server.link.faults
        if f.loss_pct != p["SIM_LINK_LOSS"] or f.latency_ms != p["SIM_LINK_LAT_MS"]:
            self.server.link.faults = f.model_copy(
                update={"loss_pct": p["SIM_LINK_LOSS"], "latency_ms": p["SIM_LINK_LAT_MS"]}
            )

    def run_for(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Step (unpaced) for a simulated duration, or until `until()` holds (checked every
        autopilot cycle); True if `until` was met."""
        end = self.clock.elapsed_ns + round(seconds * 1e9)
        while self.clock.elapsed_ns < end:
            self.step()
            if until is not None and self.stats.steps % self._ap_every == 0 and until():
                return True
        return until is not None and until()

    def run(
        self,
        stop: threading.Event,
        duration_s: float | None = None,
        on_status: Callable[[Simulation], None] | None = None,
        status_every_s: float = 5.0,
    ) -> None:
        """Run paced by the clock until `stop` is set (or for a simulated duration)."""
        end_ns = None if duration_s is None else self.clock.elapsed_ns + round(duration_s * 1e9)
        self.clock.restart_pacing()
        next_status = time.monotonic() + status_every_s
        while not stop.is_set() and (end_ns is None or self.clock.elapsed_ns < end_ns):
            self.step()
            self.clock.pace()
            if on_status is not None and time.monotonic() >= next_status:
                next_status += status_every_s
                self.stats.real_time_factor = self.clock.real_time_factor
                on_status(self)
        self.stats.real_time_factor = self.clock.real_time_factor

    def close(self) -> None:
        if self.server is not None:
            self.server.close()


def _extrapolate(t: PositionTarget, tau: float) -> PositionTarget:
    """The target moved on by tau seconds along its velocity and acceleration."""
    if tau <= 0 or (t.p_world is None and not np.any(t.a_world)):
        return t
    p = None if t.p_world is None else t.p_world + t.v_world * tau + 0.5 * t.a_world * tau * tau
    return PositionTarget(
        p, t.v_world + t.a_world * tau, t.a_world, t.yaw_rad + t.yaw_rate_rad_s * tau, t.yaw_rate_rad_s
    )
