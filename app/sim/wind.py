"""Wind: a mean vector plus Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797, low altitude).

Dryden shaping filters (frozen turbulence at reference speed V):

    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2
    H_w(s) likewise with L_w, sigma_w

Low-altitude scales (h in feet): ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``,
``sigma_u / sigma_w = 1 / (0.177 + 0.000823 h)^0.4``. The filters are discretised
(bilinear) and scaled by their exact discrete variance, so the gust standard deviations
are the ones asked for; white noise comes from a ``np.random.Generator`` and the filter
state is kept between chunks, so a flight can be generated piecewise.

Intensity: the paper reports winds of 3-8 km/h "with gusts of up to 22 km/h". We read a
gust figure G as the 3-sigma peak of the along-wind speed: ``sigma_u = (G - W) / 3``.
u is along the mean wind, v across it, w vertical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

FloatArray = NDArray[np.float64]
KMH = 1.0 / 3.6
FT = 0.3048


@dataclass(frozen=True)
class WindSettings:
    """Mean wind and gusts.

    Attributes
    ----------
    mean_kmh : float
        Mean wind speed.
    gust_kmh : float
        Peak gust (3-sigma of along-wind speed); ``<= mean_kmh`` means no turbulence.
    from_deg : float
        Direction the wind blows FROM (meteorological, 0 = from north).
    ref_alt_m : float
        Altitude for the Dryden length scales.
    ref_speed_mps : float
        Frozen-turbulence convection speed V (a hovering vehicle has none, so a fixed
        value sets the gust time scales: L_u / V ~ 13 s, L_w / V ~ 4 s at the defaults).
    """

    mean_kmh: float = 5.0
    gust_kmh: float = 22.0
    from_deg: float = 270.0
    ref_alt_m: float = 20.0
    ref_speed_mps: float = 5.0

    def __post_init__(self) -> None:
        if self.mean_kmh < 0 or self.gust_kmh < 0:
            raise ValueError("wind and gust speeds must be >= 0 km/h")
        if self.ref_alt_m <= 0 or self.ref_speed_mps <= 0:
            raise ValueError("Dryden reference altitude and speed must be positive")

    @classmethod
    def calm(cls) -> WindSettings:
        return cls(mean_kmh=0.0, gust_kmh=0.0)

    @classmethod
    def paper(cls, rng: np.random.Generator) -> WindSettings:
        """A draw of the paper's training conditions: 3-8 km/h mean, gusts to 22 km/h."""
        return cls(
            mean_kmh=float(rng.uniform(3.0, 8.0)),
            gust_kmh=22.0,
            from_deg=float(rng.uniform(0.0, 360.0)),
        )


def _dryden_filters(ws: WindSettings, dt_s: float) -> list[tuple[FloatArray, FloatArray, float]]:
    h_ft = max(ws.ref_alt_m / FT, 10.0)
    k = 0.177 + 0.000823 * h_ft
    lu = h_ft / k**1.2 * FT
    lw = h_ft * FT
    sigma_u = max(ws.gust_kmh - ws.mean_kmh, 0.0) * KMH / 3.0
    sigma_w = sigma_u * k**0.4
    v = ws.ref_speed_mps
    out = []
    for length, sigma, second in ((lu, sigma_u, False), (lu, sigma_u, True), (lw, sigma_w, True)):
        tau = length / v
        if second:
            num, den = [math.sqrt(3.0) * tau, 1.0], [tau * tau, 2.0 * tau, 1.0]
        else:
            num, den = [1.0], [tau, 1.0]
        bd, ad = signal.bilinear(num, den, fs=1.0 / dt_s)
        # Exact variance of the discrete filter driven by unit white noise.
        imp = signal.lfilter(bd, ad, np.r_[1.0, np.zeros(int(40 * tau / dt_s) + 100)])
        gain = sigma / math.sqrt(float(np.sum(imp * imp))) if sigma > 0 else 0.0
        out.append((np.asarray(bd * gain), np.asarray(ad), sigma))
    return out


class WindField:
    """Generates wind samples (NED, m/s) chunk by chunk.

    Parameters
    ----------
    settings : WindSettings
    dt_s : float
    rng : np.random.Generator
    """

    def __init__(self, settings: WindSettings, dt_s: float, rng: np.random.Generator) -> None:
        self.settings = settings
        self.dt_s = dt_s
        self.rng = rng
        self._filters = _dryden_filters(settings, dt_s)
        self._zi = [np.zeros(max(len(a), len(b)) - 1) for b, a, _ in self._filters]
        to = math.radians(settings.from_deg + 180.0)  # direction the air moves toward
        self._along = np.array([math.cos(to), math.sin(to), 0.0])
        self._across = np.array([-math.sin(to), math.cos(to), 0.0])
        self._mean = settings.mean_kmh * KMH * self._along

    @property
    def mean_ned_mps(self) -> FloatArray:
        return self._mean.copy()

    def sample(self, n: int) -> FloatArray:
        """The next ``n`` samples, shape (n, 3): mean plus gusts."""
        comps = []
        for i, (b, a, sigma) in enumerate(self._filters):
            if sigma <= 0:
                comps.append(np.zeros(n))
                continue
            y, self._zi[i] = signal.lfilter(b, a, self.rng.standard_normal(n), zi=self._zi[i])
            comps.append(y)
        u, v, w = comps
        return (
            self._mean[None, :]
            + u[:, None] * self._along[None, :]
            + v[:, None] * self._across[None, :]
            + w[:, None] * np.array([0.0, 0.0, 1.0])[None, :]
        )
