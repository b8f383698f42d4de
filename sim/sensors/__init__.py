"""Sensor models on the gimbal-mounted sensor head: the ray-cast stereo camera (images, ground-truth
depth and defect labels) and the IMU with ADIS16448-like noise; the head's kinematics from a snapshot."""

from sim.sensors.camera import CameraRays, ExposureConfig, PinholeRadtan, StereoConfig
from sim.sensors.renderer import RenderedView, StereoRenderer

__all__ = ["CameraRays", "ExposureConfig", "PinholeRadtan", "RenderedView", "StereoConfig", "StereoRenderer"]
