"""The mission still ahead of a flying vehicle: the segments of Eq. (17) left to fly.

Replay (:func:`app.core.replay.replay_flight`) and live monitoring
(:mod:`app.vehicles.mavsdk_monitor`) both predict the rest of the flight from the mission's
velocity profile (:func:`app.core.mission.profile.velocity_profile`). This module is the one
place that builds it (:meth:`MissionAhead.from_mission`) and chooses what remains at a
given mission sequence number (:meth:`MissionAhead.remaining`).

Sequence numbers. ``item_index`` is the mission file's ``source_index`` (home = 0, first
item = 1). The autopilot reports ``mission_seq`` in its own numbering: PX4 (and the
simulator, which speaks PX4) counts from the first item because it stores no home item, so
``item_index = seq + 1``; ArduPilot counts home as 0, so ``item_index = seq``. That
difference is ``seq_offset``. At sequence ``s`` the segments flying towards items
``>= s + seq_offset`` remain: the one being flown and all later ones.

Position. With the vehicle's position (local NED at home, as the legs are planned), the
leg being flown is shortened to what is left of it: its moving segments are cut from the
front so that their 3-D path length equals the distance from the position to the leg's
target (the hold at the target is kept). Without a position the whole current leg remains,
which overestimates the energy by at most one leg.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.mission.flight_model import FlightModel
from app.core.mission.legs import Leg, plan_legs
from app.core.mission.model import Mission
from app.core.mission.profile import VelocityProfile, velocity_profile
from app.core.vehicle import NavigationLimits

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class SegmentsAhead:
    """Constant-velocity segments to predict with (Eq. (17)), arrays of shape (S,)."""

    v_v_mps: FloatArray
    v_h_mps: FloatArray
    duration_s: FloatArray

    @property
    def total_time_s(self) -> float:
        return float(np.sum(self.duration_s))


@dataclass(frozen=True, eq=False)
class MissionAhead:
    """A mission's velocity profile (segments of Eq. (17)) to predict the rest with.

    Attributes
    ----------
    v_v_mps, v_h_mps, duration_s : ndarray, shape (S,)
    item_index : ndarray of int, shape (S,)
        ``MissionItem.source_index`` (home = 0, first item = 1) of the item each segment
        flies towards, as :class:`app.core.mission.profile.VelocityProfile` gives it.
    seq_offset : int or None
        ``item_index`` of the current target minus the autopilot's ``mission_seq`` (module
        docstring); ``None`` when unknown (replay infers it from the record's metadata,
        :func:`app.core.replay.mission_seq_offset`; :meth:`remaining` takes 0).
    distance_m : ndarray, shape (S,), optional
        3-D path length of each segment (needed for ``position`` in :meth:`remaining`).
    target_ned_m : ndarray, shape (S, 3), optional
        North, east, down of the target of each segment's leg, m.
    """

    v_v_mps: FloatArray
    v_h_mps: FloatArray
    duration_s: FloatArray
    item_index: IntArray
    seq_offset: int | None = None
    distance_m: FloatArray | None = None
    target_ned_m: FloatArray | None = None

    @classmethod
    def from_profile(
        cls,
        profile: VelocityProfile,
        legs: Sequence[Leg] | None = None,
        *,
        seq_offset: int | None = None,
    ) -> MissionAhead:
        """From a velocity profile (and the legs it was built from, for positions)."""
        target = None
        if legs is not None:
            ned = np.array([[leg.north_m, leg.east_m, leg.down_m] for leg in legs], dtype=float)
            target = ned[np.asarray(profile.leg_index, dtype=np.int64)].reshape(-1, 3)
        return cls(
            v_v_mps=np.asarray(profile.v_v_mps, dtype=float),
            v_h_mps=np.asarray(profile.v_h_mps, dtype=float),
            duration_s=np.asarray(profile.duration_s, dtype=float),
            item_index=np.asarray(profile.item_index, dtype=np.int64),
            seq_offset=seq_offset,
            distance_m=np.asarray(profile.distance_m, dtype=float),
            target_ned_m=target,
        )

    @classmethod
    def from_mission(
        cls,
        mission: Mission,
        navigation: NavigationLimits,
        *,
        flight: FlightModel | None = None,
        seq_offset: int | None = None,
    ) -> MissionAhead:
        """Plan the mission's legs and velocity profile with the vehicle's navigation limits
        (and its fitted flight model, ``VehicleProfile.flight_model``, when it has one).

        Raises
        ------
        app.core.mission.parse.MissionError
            As :func:`app.core.mission.legs.plan_legs` does for a mission it cannot fly.
        """
        legs = plan_legs(mission, navigation)
        prof = velocity_profile(legs, navigation, flight)
        return cls.from_profile(prof, legs, seq_offset=seq_offset)

    def remaining(
        self,
        seq: float,
        position_ned_m: ArrayLike | None = None,
        *,
        seq_offset: int | None = None,
    ) -> SegmentsAhead:
        """The segments left at mission sequence ``seq`` (module docstring).

        Parameters
        ----------
        seq : int or float
            The autopilot's current mission sequence number (negative: before the first).
        position_ned_m : array_like, shape (3,), optional
            The vehicle's north, east, down at home, m: shortens the leg being flown.
        seq_offset : int, optional
            Overrides :attr:`seq_offset` (default 0 when that is ``None`` too).
        """
        off = seq_offset if seq_offset is not None else self.seq_offset
        first = max(float(seq), 0.0) + (0 if off is None else int(off))
        sel = self.item_index >= first
        v_v, v_h, dur = self.v_v_mps[sel], self.v_h_mps[sel], self.duration_s[sel].copy()
        if position_ned_m is not None and self.distance_m is not None and dur.size:
            if self.target_ned_m is None:
                raise ValueError("this MissionAhead has no leg targets: build it from_mission")
            pos = np.asarray(position_ned_m, dtype=float).ravel()
            if pos.shape != (3,) or not np.all(np.isfinite(pos)):
                raise ValueError(f"position_ned_m must be 3 finite numbers, got {pos!r}")
            dist, target = self.distance_m[sel], self.target_ned_m[sel]
            current = np.all(target == target[0], axis=1) & (
                self.item_index[sel] == self.item_index[sel][0]
            )
            current &= np.logical_and.accumulate(current)
            left = float(np.linalg.norm(target[0] - pos))
            # Walk the current leg's moving segments from its end back to its start.
            moving = np.flatnonzero(current & (dist > 0))
            for k in moving[::-1]:
                if left >= dist[k]:
                    left -= dist[k]
                    continue
                dur[k] *= left / dist[k]  # constant speed within a segment
                left = 0.0
        return SegmentsAhead(v_v_mps=v_v, v_h_mps=v_h, duration_s=dur)
