"""The simulated quadrotor: rotorpy dynamics (RK4), ArduCopter-like cascaded controller,
battery, GPS, navigation estimate, gimbal, wind."""

from sim.vehicle.airframe import AirframeConfig
from sim.vehicle.battery import Battery, BatteryConfig
from sim.vehicle.control import ControlConfig, FlightController, PositionTarget
from sim.vehicle.dynamics import QuadrotorDynamics
from sim.vehicle.estimator import EstimatorConfig, NavEstimator
from sim.vehicle.geodesy import GeodeticOrigin
from sim.vehicle.gimbal import Gimbal, GimbalConfig
from sim.vehicle.gps import GpsConfig, GpsFix, GpsReceiver
from sim.vehicle.vehicle import FlightSetpoint, SetpointKind, Vehicle, VehicleConfig
from sim.vehicle.wind import WindConfig, WindModel

__all__ = [
    "AirframeConfig",
    "Battery",
    "BatteryConfig",
    "ControlConfig",
    "EstimatorConfig",
    "FlightController",
    "FlightSetpoint",
    "GeodeticOrigin",
    "Gimbal",
    "GimbalConfig",
    "GpsConfig",
    "GpsFix",
    "GpsReceiver",
    "NavEstimator",
    "PositionTarget",
    "QuadrotorDynamics",
    "SetpointKind",
    "Vehicle",
    "VehicleConfig",
    "WindConfig",
    "WindModel",
]
