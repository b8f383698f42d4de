"""The simulated vehicle: rotorpy dynamics, flight controller, battery, GPS, navigation
estimate, gimbal and wind, stepped together at the physics rate."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, Field
from scipy.spatial.transform import Rotation

from sim.state import GimbalState, SkyVisibility, VehicleState
from sim.vehicle.airframe import AirframeConfig
from sim.vehicle.battery import Battery, BatteryConfig
from sim.vehicle.control import ControlConfig, FlightController, PositionTarget
from sim.vehicle.dynamics import ROTORS, QuadrotorDynamics, StateDerivative, quat_to_matrix
from sim.vehicle.estimator import EstimatorConfig, NavEstimator
from sim.vehicle.gimbal import Gimbal, GimbalConfig
from sim.vehicle.gps import GpsConfig, GpsReceiver
from sim.vehicle.wind import WindConfig, WindModel

SLOW_EVERY = 4  # physics steps per update of the slow models (50 Hz at 200 Hz physics)


class VehicleConfig(BaseModel):
    airframe: AirframeConfig = Field(default_factory=AirframeConfig)
    control: ControlConfig = Field(default_factory=ControlConfig)
    battery: BatteryConfig = Field(default_factory=BatteryConfig)
    gps: GpsConfig = Field(default_factory=GpsConfig)
    estimator: EstimatorConfig = Field(default_factory=EstimatorConfig)
    gimbal: GimbalConfig = Field(default_factory=GimbalConfig)
    wind: WindConfig = Field(default_factory=WindConfig)
    start_heading_deg: float = Field(0.0, ge=-360, le=360)  # compass heading on the ground (0 = north)

    @property
    def start_yaw_enu_rad(self) -> float:
        """The start heading as an ENU yaw (counter-clockwise from east)."""
        return math.radians(90.0 - self.start_heading_deg)


class SetpointKind(enum.Enum):
    MOTORS_OFF = "off"  # disarmed
    IDLE = "idle"  # armed on the ground, rotors at spin-arm speed
    LEVEL = "level"  # level attitude with a given collective thrust (STABILIZE without sticks)
    TRACK = "track"  # position/velocity target through the full cascade


@dataclass
class FlightSetpoint:
    kind: SetpointKind = SetpointKind.MOTORS_OFF
    target: PositionTarget | None = None
    thrust_n: float = 0.0
    yaw_rad: float = 0.0


@dataclass
class VehicleTelemetry:
    """What the autopilot knows about itself after a step (estimates, not truth)."""

    p_est: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v_est: np.ndarray = field(default_factory=lambda: np.zeros(3))


class Vehicle:
    """One quadrotor. `step` advances it by dt with a setpoint held."""

    def __init__(self, config: VehicleConfig, seed: int = 0, sky_visibility: SkyVisibility | None = None):
        self.cfg = config
        seeds = np.random.SeedSequence(seed).spawn(3)
        self.dynamics = QuadrotorDynamics(config.airframe)
        self.controller = FlightController(config.control, self.dynamics)
        self.battery = Battery(config.battery, config.airframe.rotor_disk_area_m2)
        self.gps = GpsReceiver(config.gps, np.random.default_rng(seeds[0]), sky_visibility)
        self.estimator = NavEstimator(config.estimator, np.random.default_rng(seeds[1]))
        self.gimbal = Gimbal(config.gimbal)
        self.wind = WindModel(config.wind, int(seeds[2].generate_state(1)[0]))
        self.s = QuadrotorDynamics.initial_state(np.zeros(3), config.start_yaw_enu_rad)
        self._ds = self.dynamics.derivative(self.s, self.s[ROTORS])
        self._accel = StateDerivative(np.zeros(3), np.zeros(3))
        self._rotation: Rotation | None = None  # built on demand, once per step
        self.R_world_body = quat_to_matrix(self.s[6:10])
        self.t_s = 0.0
        self._steps = 0
        self._slow_dt = 0.0
        self.p_est, self.v_est = self.estimator.estimate(self.s[0:3], self.s[3:6])
        self._prev_target: PositionTarget | None = None

    # ------------------------------------------------------------------ state access
    @property
    def p_world(self) -> np.ndarray:
        return self.s[0:3]

    @property
    def v_world(self) -> np.ndarray:
        return self.s[3:6]

    @property
    def rotation(self) -> Rotation:
        """Body FLU -> world ENU."""
        if self._rotation is None:
            self._rotation = Rotation.from_quat(self.s[6:10])
        return self._rotation

    @property
    def yaw_rad(self) -> float:
        """ENU heading of the body x axis (counter-clockwise from east)."""
        R = self.R_world_body
        return math.atan2(R[1, 0], R[0, 0])

    @property
    def on_ground(self) -> bool:
        return self.dynamics.on_ground(self.s)

    @property
    def rotor_thrusts_n(self) -> np.ndarray:
        return self.dynamics._k_eta * self.s[ROTORS] ** 2

    def vehicle_state(self) -> VehicleState:
        """True rigid-body state, consistent with the integrated dynamics."""
        return VehicleState(
            p_world=self.s[0:3].copy(),
            v_world=self.s[3:6].copy(),
            a_world=self._accel.a_world.copy(),
            R_world_body=self.rotation,
            omega_body=self.s[10:13].copy(),
            alpha_body=self._accel.alpha_body.copy(),
        )

    def gimbal_state(self) -> GimbalState:
        return self.gimbal.state()

    # ------------------------------------------------------------------ stepping
    def step(self, dt_s: float, setpoint: FlightSetpoint) -> None:
        self.s[13:16] = self.wind.update(self.t_s)
        cmd = self._rotor_command(setpoint, dt_s)
        self.s, self._ds, self._accel = self.dynamics.step(self.s, cmd, dt_s, self._ds)
        self._rotation = None
        self.R_world_body = quat_to_matrix(self.s[6:10])
        self.t_s += dt_s
        self._slow_dt += dt_s
        self._steps += 1
        if self._steps % SLOW_EVERY == 0:  # battery, GPS and estimator error change slowly
            k_eta = self.dynamics._k_eta
            self.battery.update([k_eta * w * w for w in self.s[16:20].tolist()], self._slow_dt)
            fix = self.gps.update(self.t_s, self.s[0:3], self.s[3:6])
            if fix is not None and fix.has_3d_fix:
                self.estimator.on_gps(self.t_s, self.gps.latest_error)
            self.estimator.update(self.t_s, self._slow_dt)
            self._slow_dt = 0.0
        self.p_est, self.v_est = self.estimator.estimate(self.s[0:3], self.s[3:6])
        self.gimbal.step(dt_s)

    def _rotor_command(self, sp: FlightSetpoint, dt_s: float) -> np.ndarray:
        fc = self.controller
        if sp.kind is SetpointKind.MOTORS_OFF:
            fc.reset()
            return np.zeros(4)
        if sp.kind is SetpointKind.IDLE:
            fc.reset()
            return np.full(4, fc.idle_rotor_speed)
        R = self.R_world_body
        omega = self.s[10:13]
        if sp.kind is SetpointKind.LEVEL:
            return fc.level_command(sp.thrust_n, sp.yaw_rad, R, omega)
        assert sp.target is not None
        return fc.rotor_command(sp.target, self.p_est, self.v_est, R, omega, dt_s)
