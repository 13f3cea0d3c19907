"""The live verdict's phases: the pre-flight check on the ground, the hand-over, the landing.

Beyond the paper, which gives the in-flight margin (Eqs. (34)-(39)) from the online terms
(e~_p of Eq. (15), the EKF's SoC, Eq. (33)) without saying when they mean something.

* **On the ground** (before the first take-off) the live verdict is the pre-flight one:
  :func:`app.core.mission.evaluate.evaluate_mission` for the mission downloaded from the
  vehicle, from the rested voltage (SoC(OCV) with its one-sigma band,
  :func:`app.core.battery.initial.initial_soc`), exactly what ``flightmargin evaluate
  --rested-voltage-v`` gives. On the ground the online terms say nothing yet: the power
  error of Eq. (14) is the idle draw against a model of flight (-200 W on the paper's
  hexarotor), which made E^_R almost nothing and t_m thousands of seconds.
* **The hand-over** (:func:`hand_over`): airborne, the figure is the live one, but no more
  optimistic than the pre-flight check, element by element over (pessimistic, central,
  optimistic), until the in-flight terms are determined. The evidence that releases it is
  time in the air, :data:`HANDOVER_S`: e~_p's windows (Eq. (15) and the 30 s average fed
  to Eq. (16)) hold only airborne samples, and the EKF has had a minute of load after the
  take-off sag (its SoC error is within its aim after 60 s, ``bench/bench_soc_matrix.py``).
  Eq. (33) needs no release: until its fit is determined the live V_b,min is the profile's
  prior or V_b,s, as before take-off. So a GO the pre-flight check would call NO-GO comes
  only from a minute of flight data, never from the first estimates.
* **Landed** (airborne before, on the ground now): nothing is ahead; the margin is the
  hover margin left and the flight ends when the vehicle is disarmed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from app.core.battery.initial import initial_soc
from app.core.mission.evaluate import evaluate_mission
from app.core.mission.model import Mission
from app.core.mission.parse import MissionError
from app.core.vehicle import VehicleProfile

HANDOVER_S = 60.0
"""Seconds airborne before the live figure may be more optimistic than the pre-flight one."""

PHASES = ("pre-flight", "hand-over", "in flight", "landed")
"""``phase`` of a live estimate, in flight order."""

MIN_SOC = 1e-6
"""evaluate_mission needs SoC_0 > 0: an empty pack is flown from this (NO-GO)."""


@dataclass(frozen=True)
class PreflightCheck:
    """What ``evaluate`` says of the mission from the rested voltage (module docstring).

    Attributes
    ----------
    voltage_v, current_a : float
        The rested sample (V, A) the start charge comes from.
    soc0, soc0_std : float
        SoC(OCV) and its one-sigma uncertainty.
    flight_time_margin_s : float
        Central t_m on the battery circuit (s).
    band_s : (float, float)
        ``(pessimistic, optimistic)`` t_m (s).
    verdict : str
        ``"GO"``, ``"CAUTION"`` (only the central estimate fits) or ``"NO-GO"``.
    energy_required_j, energy_required_band_j, mission_time_s, mean_power_w : ...
        E_R (J) with its band, T (s) and P_m (W) of Eq. (17).
    soc_final, soc_min, hover_after_s, flight_time_margin_eq39_s : float
        SoC at the end on the circuit, SoC_min (Eq. (36)), the hover time after the
        mission (s) and Eq. (39)'s t_m (s).
    """

    voltage_v: float
    current_a: float
    soc0: float
    soc0_std: float
    flight_time_margin_s: float
    band_s: tuple[float, float]
    verdict: str
    energy_required_j: float
    energy_required_band_j: tuple[float, float]
    mission_time_s: float
    mean_power_w: float
    soc_final: float
    soc_min: float
    hover_after_s: float
    flight_time_margin_eq39_s: float

    @property
    def triple_s(self) -> tuple[float, float, float]:
        """``(pessimistic, central, optimistic)`` t_m (s)."""
        return (self.band_s[0], self.flight_time_margin_s, self.band_s[1])

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PreflightCheck:
        fields = dict(d)
        for k in ("band_s", "energy_required_band_j"):
            fields[k] = (float(fields[k][0]), float(fields[k][1]))
        return cls(**fields)


def preflight_check(
    mission: Mission, vehicle: VehicleProfile, voltage_v: float, current_a: float
) -> PreflightCheck | None:
    """``evaluate`` of ``mission`` from a rested sample; ``None`` if it cannot be evaluated.

    As ``app.services.evaluation.evaluate`` with ``rested_voltage_v``: SoC(OCV) of the
    sample (:func:`app.core.battery.initial.initial_soc`) with its sigma (0 for a full
    pack, whose SoC is clipped at 1).
    """
    if not (math.isfinite(voltage_v) and voltage_v > 0 and math.isfinite(current_a)):
        return None
    start = initial_soc(vehicle.battery, voltage_v, current_a)
    soc0 = max(start.soc, MIN_SOC)
    soc0_std = 0.0 if soc0 >= 1.0 else start.soc_std
    try:
        ev = evaluate_mission(mission, vehicle, soc0, soc0_std=soc0_std)
    except (MissionError, ValueError):
        return None
    verdict = "GO" if ev.feasible else ("CAUTION" if ev.feasible_central else "NO-GO")
    return PreflightCheck(
        voltage_v=float(voltage_v),
        current_a=float(current_a),
        soc0=float(soc0),
        soc0_std=float(soc0_std),
        flight_time_margin_s=float(ev.flight_time_margin_s),
        band_s=(float(ev.flight_time_margin_band_s[0]), float(ev.flight_time_margin_band_s[1])),
        verdict=verdict,
        energy_required_j=float(ev.energy_required_j),
        energy_required_band_j=(
            float(ev.energy_required_band_j[0]),
            float(ev.energy_required_band_j[1]),
        ),
        mission_time_s=float(ev.mission_time_s),
        mean_power_w=float(ev.mean_power_w),
        soc_final=float(ev.soc_final_circuit),
        soc_min=float(ev.soc_min),
        hover_after_s=float(ev.circuit.hover_time_s[0]),
        flight_time_margin_eq39_s=float(ev.flight_time_margin_eq39_s),
    )


def hand_over(
    live_s: tuple[float, float, float],
    preflight: PreflightCheck | None,
    airborne_s: float,
) -> tuple[tuple[float, float, float], bool]:
    """The ``(pessimistic, central, optimistic)`` t_m shown, and whether it was held.

    Until :data:`HANDOVER_S` in the air, each element is the lesser of the live one and
    the pre-flight one (module docstring); then the live figures. Ordered triples stay
    ordered: ``min(a1, b1) <= min(a2, b2)`` when ``a1 <= a2`` and ``b1 <= b2``.
    """
    if preflight is None or airborne_s >= HANDOVER_S:
        return live_s, False
    pre = preflight.triple_s
    shown = (min(live_s[0], pre[0]), min(live_s[1], pre[1]), min(live_s[2], pre[2]))
    return shown, shown != live_s


def capped_by_pack(verdict: str, pack_weaker: bool) -> str:
    """A pack measured weaker than its profile in flight never gets GO, at most CAUTION.

    The flag comes from the step resistance (:mod:`app.core.battery.health`); the margin
    uses that resistance but not a capacity, which the 1-RC reading cannot yet give without
    bias, and an aged pack loses both: 0 of 30 fresh flights raise the flag, 10 of 15 aged
    ones do (``bench/bench_soc_matrix.py --issue18``), whose margins stayed 80-90 s
    optimistic. The operator is told rather than shown a GO the data does not support."""
    return "CAUTION" if pack_weaker and verdict == "GO" else verdict


def verdict_of(triple_s: tuple[float, float, float], feasible_central: bool) -> str:
    """The decision at the pessimistic edge: ``"GO"`` only when it is a margin >= 0."""
    if not feasible_central or triple_s[1] < 0:
        return "NO-GO"
    return "GO" if triple_s[0] >= 0 else "CAUTION"
