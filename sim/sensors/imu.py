"""The head IMU: true angular rate and specific force of the head plus ADIS16448-like noise.

Noise follows the EuRoC/Kalibr model: white noise of continuous density
sigma (discrete std sigma * sqrt(rate)) and a bias that random-walks with
density sigma_b (step std sigma_b * sqrt(dt)). Defaults are the EuRoC
ADIS16448 figures of shared/data/euroc_v101_micro/mav0/imu0/sensor.yaml.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from flightlog import ImuCalibration
from sim.sensors.head import HeadState


class ImuConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    rate_hz: float = Field(200.0, gt=0)
    gyroscope_noise_density: float = Field(1.6968e-04, ge=0)  # rad / s / sqrt(Hz)
    gyroscope_random_walk: float = Field(1.9393e-05, ge=0)  # rad / s^2 / sqrt(Hz)
    accelerometer_noise_density: float = Field(2.0e-3, ge=0)  # m / s^2 / sqrt(Hz)
    accelerometer_random_walk: float = Field(3.0e-3, ge=0)  # m / s^3 / sqrt(Hz)
    initial_gyro_bias_std_rad_s: float = Field(0.002, ge=0)
    initial_accel_bias_std_m_s2: float = Field(0.03, ge=0)
    gravity_m_s2: float = Field(9.81, gt=0)
    noise: bool = True  # False: exact measurements, zero bias

    def calibration(self) -> ImuCalibration:
        return ImuCalibration(
            gyroscope_noise_density=self.gyroscope_noise_density,
            gyroscope_random_walk=self.gyroscope_random_walk,
            accelerometer_noise_density=self.accelerometer_noise_density,
            accelerometer_random_walk=self.accelerometer_random_walk,
            rate_hz=self.rate_hz,
            comment=f"bridgescan simulated head IMU (ADIS16448-like), gravity {self.gravity_m_s2} m/s^2",
        )


@dataclass
class ImuSample:
    t_ns: int
    gyro_rad_s: np.ndarray  # measured
    accel_m_s2: np.ndarray  # measured
    gyro_true_rad_s: np.ndarray
    accel_true_m_s2: np.ndarray  # true specific force in the head frame
    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray


class ImuModel:
    def __init__(self, config: ImuConfig | None = None, seed: int = 0):
        self.config = config or ImuConfig()
        c = self.config
        self._rng = np.random.default_rng([seed, 0x1D0])
        on = 1.0 if c.noise else 0.0
        self.gyro_bias = on * self._rng.normal(0.0, c.initial_gyro_bias_std_rad_s, 3)
        self.accel_bias = on * self._rng.normal(0.0, c.initial_accel_bias_std_m_s2, 3)
        dt = 1.0 / c.rate_hz
        self._sd = on * np.array(
            [
                c.gyroscope_noise_density / np.sqrt(dt),
                c.accelerometer_noise_density / np.sqrt(dt),
                c.gyroscope_random_walk * np.sqrt(dt),
                c.accelerometer_random_walk * np.sqrt(dt),
            ]
        )
        self.gravity_world = np.array([0.0, 0.0, -c.gravity_m_s2])

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.config.rate_hz)

    def true_values(self, head: HeadState) -> tuple[np.ndarray, np.ndarray]:
        """(angular velocity, specific force) of the head in its own frame."""
        f_world = head.a_world - self.gravity_world
        return head.omega_head.copy(), head.R_world_head.inv().apply(f_world)

    def sample(self, head: HeadState) -> ImuSample:
        """One measurement at the head state; the biases then take one random-walk step."""
        w, f = self.true_values(head)
        n = self._rng.standard_normal(12) if self.config.noise else np.zeros(12)
        bg, ba = self.gyro_bias.copy(), self.accel_bias.copy()
        out = ImuSample(head.t_ns, w + bg + self._sd[0] * n[0:3], f + ba + self._sd[1] * n[3:6], w, f, bg, ba)
        self.gyro_bias = bg + self._sd[2] * n[6:9]
        self.accel_bias = ba + self._sd[3] * n[9:12]
        return out
