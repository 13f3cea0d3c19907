"""Sensor models of the simulated power module and estimator outputs.

* Current: Allegro ACS758LCB-050U Hall sensor in the Mauch HS-050-LV, "2 % accuracy".
  Its gain and offset errors belong to the unit, not to the flight: the simulated power
  module reads 1.2 % high with a 0.05 A offset (one unit within the 2 % specification),
  the same on every flight of the vehicle, so a power model trained on the vehicle's own
  logs absorbs them as the paper's did. Each flight adds a small drift (temperature):
  gain ~ N(0, 0.2 %), offset ~ N(0, 0.02 A); and white noise of 1 % of the reading
  plus 0.05 A.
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
    current_gain: float = 1.012
    current_offset_a: float = 0.05
    current_gain_drift_sigma: float = 0.002
    current_offset_drift_sigma_a: float = 0.02
    current_noise_frac: float = 0.01
    current_noise_floor_a: float = 0.05
    voltage_quantum_v: float = 3.3 / 4096 * 10.1
    voltage_noise_v: float = 0.005
    velocity_noise_mps: float = 0.03


class PowerSensor:
    """The unit's calibration plus this flight's drift (drawn once), then measures arrays."""

    def __init__(self, settings: SensorSettings, rng: np.random.Generator) -> None:
        self.settings = settings
        self.rng = rng
        self.gain = settings.current_gain * (
            1.0 + settings.current_gain_drift_sigma * float(rng.standard_normal())
        )
        self.offset_a = settings.current_offset_a + settings.current_offset_drift_sigma_a * float(
            rng.standard_normal()
        )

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
