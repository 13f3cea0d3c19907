"""The live estimate of one vehicle: what ``/ws/vehicles/{id}`` sends and ``/live`` returns.

:class:`LiveEstimator` wraps :class:`app.core.online.OnlineEstimator` (EKF SoC, e~_p of
Eqs. (13)-(15), the RLS of Eq. (33)) and adds what a dashboard needs around it: coulomb
counting (Eq. (21)) beside the EKF, the mission's remaining segments, the uncertainty band
of E^_R and t_m (as :mod:`app.core.mission.evaluate` derives it from the power model's
validation), and a verdict with its reason. It is fed :class:`~app.vehicles.telemetry.Sample`
objects in order and asked for an :class:`Estimate` whenever one is due; the same
sequence of samples always gives the same estimates, so a recorded flight replays exactly.

Message format (JSON text frame, one object per estimate; ``null`` for unknown numbers)
--------------------------------------------------------------------------------------
``type``                 ``"estimate"``
``vehicle_id``           the vehicle's id (string)
``flight_id``            the recorded flight (``GET /api/flights/{id}``), or ``null``
``seq``                  estimate counter within the flight (0, 1, ...)
``time_s``               vehicle seconds since the session's first sample
``vehicle_time_s``       the vehicle's own clock (``time_boot_ms``; record time in a replay)
``wall_time``            server UNIX time of the estimate (s)
``received_at``          server UNIX time the last sample arrived (s; telemetry-in)
``sample_index``         index of the last sample fed (recorded sample ``k``), -1 none yet
``mission_seq``          ``MISSION_CURRENT.seq`` (PX4: item index - 1), -1 unknown
``mission_items``        number of mission items on the vehicle
``soc_ekf``, ``soc_cc``  SoC by the EKF (Algorithm 1) and by coulomb counting (Eq. (21)), 0..1
``soc0``                 initial SoC (:func:`app.core.battery.initial.initial_soc` of the
                         first battery sample)
``e_p_smoothed_w``       e~_p, Eq. (15) (W)
``power_w``, ``power_now_w``   measured power and subsystem 1's, Eq. (13) (W)
``energy_required_j``    E^_R over the remaining segments, Eq. (17) (J)
``energy_required_band_j``     ``[low, high]`` (J)
``mean_power_ahead_w``   P_m = E^_R / T_rest (W)
``time_ahead_s``         T_rest, mission time still ahead (s), from the position inside the
                         current item
``soc_final``, ``soc_min``, ``soc_s``   Eqs. (37), (36) and the operator's SoC_s
``flight_time_margin_s``       t_m on the battery circuit, as ``evaluate`` (s; negative = time
                         missing); ``flight_time_margin_eq39_s``: the paper's Eq. (39)
``flight_time_margin_band_s``  ``[pessimistic, optimistic]`` (s), around the central value
                         by construction (:func:`app.core.mission.evaluate.circuit_margin_band`
                         from the EKF's SoC, its sigma and polarisation)
``hover_after_s``        hover time left after the mission on the battery circuit (s)
``feasible``             SoC_f >= SoC_min for the central estimate (bool)
``verdict``              ``"GO"`` (feasible over the whole band), ``"CAUTION"`` (feasible,
                         but not at the band's pessimistic end), ``"NO-GO"``,
                         ``"UNKNOWN"`` (warming up, on the ground with nothing to check,
                         or the link is stale) or ``"LANDED"``
``phase``                ``"pre-flight"`` (before the first take-off: the figures are the
                         pre-flight check of the mission from the rested voltage),
                         ``"hand-over"`` (the first ``HANDOVER_S`` airborne: no more
                         optimistic than that check), ``"in flight"`` or ``"landed"``
                         (nothing ahead: t_m is the hover margin left); see
                         :mod:`app.core.verdict`
``armed``                the vehicle's armed flag (``HEARTBEAT``)
``flight_ended``         landed and disarmed: the flight is over
``reason``               one sentence saying why
``link``                 ``"live"`` or ``"stale"`` (no heartbeat for ``stale_after_s``)
``heartbeat_age_s``      wall seconds since the last heartbeat, ``null`` before the first
``degraded``             ``""`` or why values are held / predicted through (gap, NaN, drops)
``voltage_v``, ``current_a``, ``thrust``   last sample (V, A, 0..1)
``position``             ``{"lat_deg", "lon_deg", "alt_m"}`` (alt above home, m)
``in_air``               bool
``pack_weaker``          the pack's capacity or resistance, estimated in flight, is worse
                         than the profile's (:mod:`app.core.battery.health`); only in an
                         estimate with a prediction
``pack``                 the physical pack named at connect (issue 20), ``null`` without:
                         ``{"id", "name", "estimate", "pack_health"}``
                         (:func:`app.services.packs.pack_summary`); the figures are then
                         on its estimated capacity and resistance, and the t_m band is
                         widened by their doubt
``voltage_deficit_v``    the profile's circuit voltage along the coulomb path minus the
                         measured one (V, positive: the pack is lower; ``null`` before a
                         sample under load); a determined positive one raises V_b,min
                         (:mod:`app.core.battery.health`); only with a prediction
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from app.core.battery.initial import InitialSoc, initial_soc
from app.core.battery.pack_history import PackBatteries, widen_band
from app.core.mission.ahead import MissionAhead, SegmentsAhead
from app.core.mission.evaluate import circuit_margin_band
from app.core.mission.legs import local_ne_m
from app.core.mission.model import Mission
from app.core.mission.parse import mission_from_native, mission_to_native
from app.core.mission.timing import MissionTiming
from app.core.online import OnlineEstimator, OnlineSettings
from app.core.serial import json_safe
from app.core.vehicle import VehicleProfile
from app.core.verdict import (
    HANDOVER_S,
    PreflightCheck,
    capped_by_pack,
    hand_over,
    preflight_check,
    verdict_of,
)
from app.vehicles.telemetry import Sample

STATE_VERSION = 1
PX4_SEQ_OFFSET = 1
"""``item_index - MISSION_CURRENT.seq`` for PX4 (and the simulator): PX4 stores no home item."""


def mission_ahead(mission: Mission, vehicle: VehicleProfile) -> MissionAhead:
    """The mission's velocity profile as segments to predict the rest with (PX4 numbering)."""
    return MissionAhead.from_mission(
        mission, vehicle.navigation, flight=vehicle.flight_model, seq_offset=PX4_SEQ_OFFSET
    )


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _opt(x: Any) -> float | None:
    return None if x is None else float(x)


def _nan(x: Any) -> float:
    return math.nan if x is None else float(x)


def _sample(d: dict[str, Any]) -> Sample:
    """A :class:`Sample` from its saved dict (``None`` for NaN)."""
    fields: dict[str, Any] = {k: (math.nan if v is None else v) for k, v in d.items()}
    return Sample(**fields)


@dataclass(frozen=True)
class LivePack:
    """The physical pack fitted for the flight (issue 20): its batteries (central and the
    edges of its estimate, :func:`app.core.battery.pack_history.pack_batteries`) and what
    the estimates say of it (``summary``, JSON)."""

    pack_id: int
    name: str
    batteries: PackBatteries
    summary: dict[str, Any]


@dataclass(frozen=True)
class LinkState:
    """What the link adds to an estimate."""

    link: str = "live"
    heartbeat_age_s: float | None = None
    degraded: str = ""


class LiveEstimator:
    """Samples in, estimates out, for one vehicle (see the module docstring).

    Parameters
    ----------
    vehicle : VehicleProfile
    warmup_samples : int
        Samples buffered before the estimator starts, to measure the sample period (the
        moving-average windows depend on it) and take SoC_0 from a battery sample.
    soc0 : float, optional
        Initial SoC instead of SoC(V + R_i I).
    settings : OnlineSettings, optional
    pack : LivePack, optional
        The physical pack fitted: the vehicle flies on its central battery (the EKF, E_T
        and the circuit), and the t_m band widens by the pack's estimate.
    """

    def __init__(
        self,
        vehicle: VehicleProfile,
        *,
        warmup_samples: int = 5,
        soc0: float | None = None,
        settings: OnlineSettings | None = None,
        pack: LivePack | None = None,
    ) -> None:
        self.pack = pack
        if pack is not None:
            vehicle = replace(vehicle, battery=pack.batteries.central)
        self.vehicle = vehicle
        self.warmup_samples = max(2, warmup_samples)
        self.soc0_given = soc0
        self.settings = settings
        self.online: OnlineEstimator | None = None
        self.sample_period_s: float | None = None
        self.soc0: float | None = None
        self.soc_cc = math.nan
        self.mission: Mission | None = None
        self.mission_native: dict[str, Any] | None = None  # the mission, JSON-safe
        self.ahead: MissionAhead | None = None
        self.mission_items = 0
        self.n_samples = 0
        self.n_estimates = 0
        self.last: Sample | None = None
        self._pending: list[Sample] = []
        self._cc_last: tuple[float, float] | None = None
        self._power_now_w = math.nan
        self._seq_changes: list[tuple[float, int]] = []  # (time_s, mission_seq) as it changed
        # The phases of app.core.verdict: the first take-off, the rested sample before it,
        # and the pre-flight check of the mission from that sample.
        self.airborne_since_s: float | None = None
        self._rested: tuple[float, float] | None = None
        # The prediction at touchdown, kept while landed: on the ground the power error of
        # Eq. (14) is the idle draw against a model of flight, which would inflate the hover
        # margin left by the minute (app.core.verdict).
        self._touchdown: dict[str, Any] | None = None
        self.preflight: PreflightCheck | None = None
        self._preflight_done = False  # preflight is for self.mission (None: cannot be)
        self._mission_known = False  # a mission was set once (later ones replace it)

    # ------------------------------------------------------------------ inputs

    def set_mission(self, mission: Mission | None, n_items: int = 0) -> None:
        """The mission the vehicle flies (``None``: predict hover at the current state)."""
        native = None if mission is None else json_safe(mission_to_native(mission))
        if native != self.mission_native or mission is None:
            # Before take-off: checked again lazily. The first mission known, even if its
            # download ends after take-off, is the one the pack rested for: it is checked
            # (the hand-over cap only ever lowers the live figure). A mission replaced in
            # flight has no pre-flight check (the rested pack was for another one).
            replaced = self._mission_known and native != self.mission_native
            self.preflight = None
            self._preflight_done = self.airborne_since_s is not None and replaced
            self._mission_known = self._mission_known or mission is not None
        self.mission = mission
        self.mission_items = n_items
        # saved with the state every batch: converted once
        self.mission_native = native
        self.ahead = None if mission is None else mission_ahead(mission, self.vehicle)
        if self.online is not None:
            self.online.timing = self._timing()

    def _timing(self) -> MissionTiming | None:
        """The in-flight mission-time correction for the mission (app.core.mission.timing)."""
        a = self.ahead
        if a is None:
            return None
        fm = self.vehicle.flight_model
        timing = MissionTiming.for_profile(
            a.item_index, a.v_v_mps, a.v_h_mps, a.duration_s,
            flight_model_error_rel=None if fm is None else fm.time_error_rel,
        )  # fmt: skip
        # The items seen before the mission was known count too: replay their changes.
        offset = PX4_SEQ_OFFSET if a.seq_offset is None else a.seq_offset
        for t, seq in self._seq_changes:
            timing.observe(t, seq + offset)
        return timing

    def feed(self, sample: Sample) -> None:
        """One sample, in order (buffered until the warm-up is complete)."""
        self.n_samples += 1
        self.last = sample
        self._track_phase(sample)
        if self.online is None:
            self._pending.append(sample)
            if len(self._pending) < self.warmup_samples:
                return
            self._start()
            pending, self._pending = self._pending, []
            for s in pending:
                self._update(s)
            return
        self._update(sample)

    def _track_phase(self, s: Sample) -> None:
        """The first take-off, and the first battery sample on the ground before it.

        A link reports ``in_air`` from ``EXTENDED_SYS_STATE`` and says "not in the air"
        until then; the rested sample is the first battery sample before the take-off (for
        a vehicle connected in flight, a loaded one: initial_soc corrects it by R_i I, and
        the hand-over only ever takes the lesser of that check and the live figure).
        """
        if s.in_air:
            self._touchdown = None  # airborne (again): no landed figure
            if self.airborne_since_s is None:
                self.airborne_since_s = s.time_s
        elif self.airborne_since_s is None and self._rested is None and s.battery_valid:
            self._rested = (float(s.voltage_v), float(s.current_a))

    @property
    def phase(self) -> str:
        """One of :data:`app.core.verdict.PHASES` at the last sample."""
        s = self.last
        if s is None or self.airborne_since_s is None:
            return "pre-flight"
        if not s.in_air:
            return "landed"
        if self._preflight() is not None and s.time_s - self.airborne_since_s < HANDOVER_S:
            return "hand-over"
        return "in flight"

    def _preflight(self) -> PreflightCheck | None:
        """The pre-flight check of the mission from the rested sample (once per mission)."""
        if not self._preflight_done and self.mission is not None and self._rested is not None:
            self._preflight_done = True
            self.preflight = preflight_check(self.mission, self.vehicle, *self._rested)
            if self.preflight is not None and self.pack is not None:
                self.preflight = self._pack_preflight(self.mission, self.preflight)
        return self.preflight

    def _pack_preflight(self, mission: Mission, pre: PreflightCheck) -> PreflightCheck:
        """The check with its band widened by the pack's estimate (as ``evaluate --pack``)."""
        assert self.pack is not None
        b = self.pack.batteries
        edges = [
            preflight_check(mission, replace(self.vehicle, battery=x), *self._rested_or_nan())
            for x in (b.pessimistic, b.optimistic)
        ]
        if any(e is None for e in edges):
            return pre
        p_s, o_s = (e.flight_time_margin_s for e in edges if e is not None)
        band = widen_band(pre.flight_time_margin_s, pre.band_s, p_s, o_s)
        verdict = pre.verdict
        if verdict == "GO" and band[0] < 0:
            verdict = "CAUTION"
        return replace(pre, band_s=band, verdict=verdict)

    def _rested_or_nan(self) -> tuple[float, float]:
        return self._rested if self._rested is not None else (math.nan, math.nan)

    def _start(self) -> None:
        times = np.array([s.time_s for s in self._pending])
        steps = np.diff(times)
        steps = steps[steps > 0]
        self.sample_period_s = float(np.median(steps)) if steps.size else 0.1
        first = next((s for s in self._pending if s.battery_valid), None)
        start: float | InitialSoc
        if self.soc0_given is not None:
            start = float(self.soc0_given)
        elif first is not None:
            # The core's start (as replay's): SoC(OCV) with the covariance of the OCV slope.
            start = initial_soc(self.vehicle.battery, first.voltage_v, first.current_a)
        else:
            start = 1.0
        self.soc0 = start.soc if isinstance(start, InitialSoc) else start
        self.soc_cc = self.soc0
        self.online = OnlineEstimator(
            self.vehicle,
            sample_period_s=self.sample_period_s,
            soc0=start,
            settings=self.settings,
            timing=self._timing(),
        )

    def _update(self, s: Sample) -> None:
        assert self.online is not None
        state = self.online.update(
            time_s=s.time_s, v_v_mps=s.v_v_mps, v_h_mps=s.v_h_mps, power_w=s.power_w,
            voltage_v=s.voltage_v, current_a=s.current_a, thrust=s.thrust,
            battery_valid=s.battery_valid,
        )  # fmt: skip
        self._power_now_w = state.power_now_w
        if s.mission_seq >= 0:
            if not self._seq_changes or self._seq_changes[-1][1] != s.mission_seq:
                self._seq_changes.append((s.time_s, s.mission_seq))
            if self.ahead is not None:
                offset = PX4_SEQ_OFFSET if self.ahead.seq_offset is None else self.ahead.seq_offset
                self.online.observe_mission_item(s.time_s, s.mission_seq + offset)
        if s.battery_valid:
            # Eq. (21) with the same held input as the EKF (u[k-1] over the interval).
            if self._cc_last is not None:
                t_prev, i_prev = self._cc_last
                self.soc_cc -= i_prev * (s.time_s - t_prev) / self.vehicle.battery.ecm.c_t_f
            self._cc_last = (s.time_s, s.current_a)

    # ------------------------------------------------------------------ saved state

    def state_dict(self) -> dict[str, Any]:
        """Everything carried between samples, JSON-safe (NaN as ``None``), to resume from.

        Saved with every batch of a recorded flight (:mod:`app.live.recorder`), so that a
        restarted server goes on from the last batch rather than from a new SoC_0.
        """
        state = json_safe(
            {
                "version": STATE_VERSION,
                "vehicle": self.vehicle.name,
                "online": None if self.online is None else self.online.state_dict(),
                "warmup_samples": self.warmup_samples,
                "soc0_given": self.soc0_given,
                "sample_period_s": self.sample_period_s,
                "soc0": self.soc0,
                "soc_cc": self.soc_cc,
                "mission_items": self.mission_items,
                "n_samples": self.n_samples,
                "n_estimates": self.n_estimates,
                "last": None if self.last is None else self.last.to_dict(),
                "pending": [p.to_dict() for p in self._pending],
                "cc_last": None if self._cc_last is None else list(self._cc_last),
                "power_now_w": self._power_now_w,
                "seq_changes": [[t, q] for t, q in self._seq_changes],
                "airborne_since_s": self.airborne_since_s,
                "rested": None if self._rested is None else list(self._rested),
                "preflight": None if self.preflight is None else self.preflight.to_dict(),
                "preflight_done": self._preflight_done,
                "touchdown": self._touchdown,
            }
        )
        state["mission"] = self.mission_native  # JSON-safe already (set_mission)
        return state

    @classmethod
    def from_state(
        cls,
        vehicle: VehicleProfile,
        state: dict[str, Any],
        *,
        settings: OnlineSettings | None = None,
        pack: LivePack | None = None,
    ) -> LiveEstimator:
        """The estimator :meth:`state_dict` saved, for ``vehicle`` (of the same name).

        Raises
        ------
        ValueError
            Another version, another vehicle, or a state that does not load.
        """
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"live estimator state version {state.get('version')!r}")
        if state.get("vehicle") != vehicle.name:
            raise ValueError(
                f"live estimator state was saved for {state.get('vehicle')!r}, not {vehicle.name!r}"
            )
        est = cls(
            vehicle,
            warmup_samples=int(state["warmup_samples"]),
            soc0=None if state["soc0_given"] is None else float(state["soc0_given"]),
            settings=settings,
            pack=pack,
        )
        est.sample_period_s = _opt(state["sample_period_s"])
        est.soc0 = _opt(state["soc0"])
        est.soc_cc = _nan(state["soc_cc"])
        est.n_samples = int(state["n_samples"])
        est.n_estimates = int(state["n_estimates"])
        est.last = None if state["last"] is None else _sample(state["last"])
        est._pending = [_sample(p) for p in state["pending"]]
        cc = state["cc_last"]
        est._cc_last = None if cc is None else (float(cc[0]), _nan(cc[1]))
        est._power_now_w = _nan(state["power_now_w"])
        est._seq_changes = [(float(t), int(q)) for t, q in state["seq_changes"]]
        if state["online"] is not None:
            est.online = OnlineEstimator.from_state(est.vehicle, state["online"])
        est.airborne_since_s = _opt(state.get("airborne_since_s"))
        rested = state.get("rested")
        est._rested = None if rested is None else (float(rested[0]), float(rested[1]))
        mission = state["mission"]
        # set_mission rebuilds the time correction from the item changes seen (as live)
        est.set_mission(
            None if mission is None else mission_from_native(mission, source="saved state"),
            int(state["mission_items"]),
        )
        est._touchdown = state.get("touchdown")
        pre = state.get("preflight")
        est.preflight = None if pre is None else PreflightCheck.from_dict(pre)
        est._preflight_done = bool(state.get("preflight_done", est.airborne_since_s is not None))
        return est

    # ------------------------------------------------------------------ outputs

    def estimate(
        self, link: LinkState | None = None, *, vehicle_id: str = "", flight_id: int | None = None
    ) -> dict[str, Any]:
        """The current estimate as the JSON-ready message of the module docstring."""
        link = link or LinkState()
        s = self.last
        msg: dict[str, Any] = {
            "type": "estimate",
            "vehicle_id": vehicle_id,
            "flight_id": flight_id,
            "seq": self.n_estimates,
            "time_s": None if s is None else s.time_s,
            "wall_time": time.time(),
            "sample_index": self.n_samples - 1,
            "mission_seq": -1 if s is None else s.mission_seq,
            "mission_items": self.mission_items,
            "link": link.link,
            "heartbeat_age_s": link.heartbeat_age_s,
            "degraded": link.degraded or ("" if s is None else s.degraded),
            "soc_s": self.vehicle.margin.soc_s,
            "soc0": self.soc0,
            "pack": None if self.pack is None else self.pack.summary,
        }
        self.n_estimates += 1
        if s is not None:
            msg.update(
                voltage_v=_num(s.voltage_v), current_a=_num(s.current_a), thrust=_num(s.thrust),
                power_w=_num(s.power_w), in_air=s.in_air, vehicle_time_s=_num(s.vehicle_time_s),
                received_at=_num(s.received_at),
                position={"lat_deg": _num(s.lat_deg), "lon_deg": _num(s.lon_deg),
                          "alt_m": _num(s.alt_m)},
            )  # fmt: skip
        msg["phase"] = self.phase
        if s is None:
            msg.update(_EMPTY)
            msg["reason"] = "waiting for telemetry"
            return msg
        msg["armed"] = s.armed
        msg["flight_ended"] = msg["phase"] == "landed" and not s.armed
        if msg["phase"] == "pre-flight":
            msg.update(_EMPTY if self.online is None else self._predict(s, "pre-flight"))
            msg.update(self._on_the_ground())
        elif self.online is None:
            msg.update(_EMPTY)
            msg["reason"] = "estimator warming up"
            return msg
        else:
            msg.update(self._predict(s, msg["phase"]))
        if link.link == "stale":
            age = "?" if link.heartbeat_age_s is None else f"{link.heartbeat_age_s:.1f}"
            if msg["verdict"] == "LANDED":  # it has landed, whatever the link does now
                msg["reason"] += f"; link stale: no heartbeat for {age} s"
            else:
                msg["verdict"] = "UNKNOWN"
                msg["reason"] = f"link stale: no heartbeat for {age} s; last estimate shown"
        return msg

    def _on_the_ground(self) -> dict[str, Any]:
        """Before the first take-off: the pre-flight check, or no verdict (app.core.verdict)."""
        pre = self._preflight()
        if pre is None:
            why = (
                "no mission on the vehicle"
                if self.mission is None
                else "no rested battery sample before take-off"
            )
            return {
                **{k: None for k in _FIGURES if k not in _STATE_FIGURES},
                "energy_required_band_j": [None, None],
                "flight_time_margin_band_s": [None, None],
                "feasible": False,
                "verdict": "UNKNOWN",
                "reason": f"on the ground: {why}, nothing to judge before take-off",
            }
        return {
            "energy_required_j": pre.energy_required_j,
            "energy_required_band_j": list(pre.energy_required_band_j),
            "mean_power_ahead_w": pre.mean_power_w,
            "time_ahead_s": pre.mission_time_s,
            "soc_final": pre.soc_final,
            "soc_min": pre.soc_min,
            "flight_time_margin_s": pre.flight_time_margin_s,
            "flight_time_margin_eq39_s": pre.flight_time_margin_eq39_s,
            "flight_time_margin_band_s": list(pre.band_s),
            "hover_after_s": pre.hover_after_s,
            "feasible": pre.verdict != "NO-GO",
            "verdict": pre.verdict,
            "reason": (
                f"on the ground: the pre-flight check of the mission on the vehicle from the "
                f"rested voltage {pre.voltage_v:.2f} V (SoC {pre.soc0:.3f} +/- "
                f"{pre.soc0_std:.3f}): margin {pre.flight_time_margin_s:.0f} s (band "
                f"{pre.band_s[0]:.0f} s to {pre.band_s[1]:.0f} s)"
            ),
        }

    def _position_ned_m(self, s: Sample) -> list[float] | None:
        """The vehicle's north, east, down at the mission's home (m), if known."""
        if self.mission is None or not all(map(math.isfinite, (s.lat_deg, s.lon_deg, s.alt_m))):
            return None
        home = self.mission.home
        north, east = local_ne_m(
            home.lat_deg, home.lon_deg, np.array([s.lat_deg]), np.array([s.lon_deg])
        )
        return [float(north[0]), float(east[0]), -float(s.alt_m)]

    def _segments_ahead(self, s: Sample, phase: str) -> SegmentsAhead:
        """What is left to fly: from the position inside the current item (the core's
        :meth:`MissionAhead.remaining`, as replay), nothing once landed."""
        if phase == "landed" or self.ahead is None or s.mission_seq < 0:
            return SegmentsAhead(np.zeros(0), np.zeros(0), np.zeros(0))
        return self.ahead.remaining(s.mission_seq, self._position_ned_m(s))

    def _predict(self, s: Sample, phase: str) -> dict[str, Any]:
        est = self.online
        assert est is not None
        if phase == "landed":
            if self._touchdown is None:
                self._touchdown = self._prediction(s, phase)
            state = {k: _num(v) for k, v in self._state_figures().items()}
            return {**self._touchdown, **state, "reason": self._landed_reason(s)}
        return self._prediction(s, phase)

    def _state_figures(self) -> dict[str, float]:
        est = self.online
        assert est is not None
        return {
            "soc_ekf": est.soc, "soc_cc": self.soc_cc, "e_p_smoothed_w": est.e_p_smoothed_w,
            "e_p_ahead_w": est.e_p_ahead_w, "power_now_w": self._power_now_w,
        }  # fmt: skip

    def _landed_reason(self, s: Sample) -> str:
        t_m = None if self._touchdown is None else self._touchdown["flight_time_margin_s"]
        left = "?" if t_m is None else f"{t_m:.0f}"
        ended = "; the flight has ended (disarmed)" if not s.armed else ""
        return f"landed: {left} s of hover margin left at touchdown{ended}"

    def _prediction(self, s: Sample, phase: str) -> dict[str, Any]:
        est = self.online
        assert est is not None
        v = self.vehicle
        seg = self._segments_ahead(s, phase)
        vv, vh, dur = seg.v_v_mps, seg.v_h_mps, seg.duration_s
        p = est.predict(vv, vh, dur)
        # T_rest at the pace flown so far, as predict() used it
        t_rest = float(np.sum(dur if est.timing is None else est.timing.scale(vv, vh, dur)))
        e_r, p_m = p.energy_required_j, p.mean_power_ahead_w
        # t_m and its band from the one state (app.core.mission.evaluate.circuit_margin_band),
        # on the pack as the margin sees it (a weaker pack's resistance, as predict() used)
        pack_v = replace(v, battery=est.margin_battery)
        mb = circuit_margin_band(
            pack_v, soc0=est.soc, soc0_std=est.soc_std, energy_j=max(e_r, 0.0),
            mission_time_s=t_rest, mean_power_w=p_m, hover_power_w=p.hover_power_w,
            v_b_min_v=p.v_b_min_v, v_d0_v=p.v_d0_v,
            pack_v_b_min_shift_v=p.voltage_deficit_growth_v,
        )  # fmt: skip
        live = (mb.band_s[0], mb.flight_time_margin_s, mb.band_s[1])
        if self.pack is not None:
            # the pack's estimate as one more source of the band (app.core.battery.pack_history)
            edges = [
                circuit_margin_band(
                    replace(v, battery=x), soc0=est.soc, soc0_std=est.soc_std,
                    energy_j=max(e_r, 0.0), mission_time_s=t_rest, mean_power_w=p_m,
                    hover_power_w=p.hover_power_w, v_b_min_v=p.v_b_min_v, v_d0_v=p.v_d0_v,
                ).flight_time_margin_s
                for x in (self.pack.batteries.pessimistic, self.pack.batteries.optimistic)
            ]  # fmt: skip
            lo, hi = widen_band(live[1], (live[0], live[2]), edges[0], edges[1])
            live = (lo, live[1], hi)
        airborne_s = 0.0 if self.airborne_since_s is None else s.time_s - self.airborne_since_s
        shown, held = (live, False)
        if phase == "hand-over":
            shown, held = hand_over(live, self._preflight(), airborne_s)
        feasible = mb.feasible and shown[1] >= 0
        verdict = verdict_of(shown, feasible)
        reason = _reason(verdict, shown, p.v_b_min_v, v.margin.soc_s)
        if held:
            reason += (
                f"; held at the pre-flight check until {HANDOVER_S:.0f} s airborne "
                f"(live: {live[1]:.0f} s, band {live[0]:.0f} s to {live[2]:.0f} s)"
            )
        capped = capped_by_pack(verdict, est.pack.pack_weaker)
        if capped != verdict:
            verdict = capped
            reason += (
                f"; the pack is weaker than its profile (resistance x"
                f"{est.pack.resistance_factor:.2f}, voltage "
                f"{est.pack.voltage_deficit_v:.2f} V below the profile's in flight)"
            )
        if p.voltage_deficit_v > 0:
            reason += f"; V_b,min raised by the pack's voltage deficit {p.voltage_deficit_v:.2f} V"
        if phase == "landed":
            verdict = "LANDED"
        elif t_rest <= 0:
            reason += "; no mission segments ahead: hover assumed"
        return {
            **{k: _num(v) for k, v in self._state_figures().items()},
            "pack_weaker": bool(est.pack.pack_weaker),  # app.core.battery.health
            "voltage_deficit_v": _num(est.pack.voltage_deficit_v),
            "energy_required_j": _num(e_r),
            "energy_required_band_j": [_num(x) for x in mb.energy_required_band_j],
            "mean_power_ahead_w": _num(p_m),
            "time_ahead_s": t_rest,
            "soc_final": _num(p.soc_final),
            "soc_min": _num(p.soc_min),
            "flight_time_margin_s": _num(shown[1]),
            "flight_time_margin_eq39_s": _num(p.flight_time_margin_eq39_s),
            "flight_time_margin_band_s": [_num(shown[0]), _num(shown[2])],
            "hover_after_s": _num(p.hover_after_s),
            "feasible": bool(feasible),
            "verdict": verdict,
            "reason": reason,
        }


def _reason(
    verdict: str, triple_s: tuple[float, float, float], v_b_min_v: float, soc_s: float
) -> str:
    """One sentence saying why ``verdict`` (of :func:`app.core.verdict.verdict_of`)."""
    pess, t_m, opt = triple_s
    if verdict == "NO-GO":
        return (
            f"the battery reaches its limit (V_b,min {v_b_min_v:.2f} V or SoC_s "
            f"{100 * soc_s:.0f} %) before the mission ends: {-t_m:.0f} s of flight missing"
        )
    if verdict == "CAUTION":
        return f"margin {t_m:.0f} s, but the pessimistic end of the band is {pess:.0f} s"
    return f"margin {t_m:.0f} s (band {pess:.0f} s to {opt:.0f} s)"


_FIGURES = (
    "soc_ekf", "soc_cc", "e_p_smoothed_w", "e_p_ahead_w", "power_now_w", "energy_required_j",
    "mean_power_ahead_w", "time_ahead_s", "soc_final", "soc_min",
    "flight_time_margin_s", "flight_time_margin_eq39_s", "hover_after_s",
)  # fmt: skip


_STATE_FIGURES = ("soc_ekf", "soc_cc", "e_p_smoothed_w", "e_p_ahead_w", "power_now_w")
"""What the estimator's state says whatever the phase (the rest are predictions)."""
_EMPTY: dict[str, Any] = {k: None for k in _FIGURES}
_EMPTY.update(
    energy_required_band_j=[None, None],
    flight_time_margin_band_s=[None, None],
    feasible=False,
    verdict="UNKNOWN",
)
