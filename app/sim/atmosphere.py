"""International Standard Atmosphere (ISA) troposphere, for the simulator's truth physics.

Source: ISO 2533:1975 / ICAO Doc 7488, troposphere layer (0-11 km geopotential):
T = T0 - L h, p = p0 (T/T0)^(g0/(R L)), rho = p/(R T).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

T0_K = 288.15
P0_PA = 101_325.0
LAPSE_K_PER_M = 0.0065
R_AIR = 287.053  # J/(kg K), dry air
G0_MPS2 = 9.80665
_EXPONENT = G0_MPS2 / (R_AIR * LAPSE_K_PER_M)  # 5.2559


def isa_density(alt_amsl_m: ArrayLike, temperature_offset_k: float = 0.0) -> NDArray[np.float64]:
    """Air density in kg/m^3 at geometric altitude (metres above mean sea level).

    Parameters
    ----------
    alt_amsl_m : array_like, shape (N,) or scalar
        Altitude above mean sea level; valid in the troposphere (-500 m to 11 km).
    temperature_offset_k : float
        ISA+dT day (the pressure profile stays ISA, the temperature is offset).

    Returns
    -------
    ndarray, shape like ``alt_amsl_m``
        1.225 kg/m^3 at sea level, 0.982 kg/m^3 at 2,245 m (the paper's test site).
    """
    h = np.asarray(alt_amsl_m, dtype=float)
    if np.any(h > 11_000.0) or np.any(h < -500.0):
        raise ValueError("ISA troposphere model is valid from -500 m to 11,000 m AMSL")
    t_isa = T0_K - LAPSE_K_PER_M * h
    p = P0_PA * (t_isa / T0_K) ** _EXPONENT
    return np.asarray(p / (R_AIR * (t_isa + temperature_offset_k)), dtype=float)
