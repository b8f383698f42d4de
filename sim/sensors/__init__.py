"""Sensor models on the gimbal-mounted sensor head: the ray-cast stereo camera (images, ground-truth
depth and defect labels) and the IMU with ADIS16448-like noise; the head's kinematics from a snapshot;
a scripted smooth flight that drives them without the SITL."""

from sim.sensors.camera import CameraRays, ExposureConfig, PinholeRadtan, StereoConfig
from sim.sensors.head import HeadConfig, HeadState, head_state, interpolate_snapshot
from sim.sensors.imu import ImuConfig, ImuModel, ImuSample
from sim.sensors.renderer import RenderedView, StereoRenderer
from sim.sensors.trajectory import ScriptedTrajectory

__all__ = [
    "CameraRays",
    "ExposureConfig",
    "HeadConfig",
    "HeadState",
    "ImuConfig",
    "ImuModel",
    "ImuSample",
    "PinholeRadtan",
    "RenderedView",
    "ScriptedTrajectory",
    "StereoConfig",
    "StereoRenderer",
    "head_state",
    "interpolate_snapshot",
]
