"""Sensor models of the simulated power module and estimator outputs.

* Current: Allegro ACS758LCB-050U Hall sensor in the Mauch HS-050-LV, "2 % accuracy":
  a per-flight gain error ~ N(0, 1 %) (so about 2 % at 2 sigma), a per-flight offset
  ~ N(0, 0.1 A), and white noise of 1 % of the reading plus 0.05 A.
* Voltage: 12-bit ADC of 3.3 V behind the module's ~1:10 divider, so a quantum of
  ~8 mV, with 5 mV noise before quantisation.
* Velocities: EKF2-like estimate noise of 0.03 m/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorSettings:
    current_gain_sigma: float = 0.01
    current_offset_sigma_a: float = 0.1
    current_noise_frac: float = 0.01
    current_noise_floor_a: float = 0.05
    voltage_quantum_v: float = 3.3 / 4096 * 10.1
    voltage_noise_v: float = 0.005
    velocity_noise_mps: float = 0.03


class PowerSensor:
    """Draws the per-flight calibration errors once, then measures arrays."""

    def __init__(self, settings: SensorSettings, rng: np.random.Generator) -> None:
        self.settings = settings
        self.rng = rng
        self.gain = 1.0 + settings.current_gain_sigma * float(rng.standard_normal())
        self.offset_a = settings.current_offset_sigma_a * float(rng.standard_normal())

    def current_a(self, true_a: FloatArray) -> FloatArray:
        """Measured current, shape like ``true_a``."""
        s = self.settings
        noise = self.rng.standard_normal(true_a.shape) * (
            s.current_noise_frac * np.abs(true_a) + s.current_noise_floor_a
        )
        return np.asarray(true_a * self.gain + self.offset_a + noise)

    def voltage_v(self, true_v: FloatArray) -> FloatArray:
        """Measured, quantised voltage, shape like ``true_v``."""
        s = self.settings
        noisy = true_v + s.voltage_noise_v * self.rng.standard_normal(true_v.shape)
        return np.asarray(np.round(noisy / s.voltage_quantum_v) * s.voltage_quantum_v)

    def velocity(self, true_v: FloatArray) -> FloatArray:
        return np.asarray(
            true_v + self.settings.velocity_noise_mps * self.rng.standard_normal(true_v.shape)
        )
