"""Independent replay of recorded live samples through the core's OnlineEstimator.

The live pipeline (MAVSDK threads, the bridge, the session loop, the recorder) must give
exactly what the core estimator gives for the samples it recorded: this module replays
them with nothing but :class:`app.core.online.OnlineEstimator` and the mission's velocity
profile, and returns the expected values at given sample indices.
"""

import numpy as np

from app.core.battery.initial import InitialSoc, initial_soc
from app.core.mission.legs import plan_legs
from app.core.mission.profile import velocity_profile
from app.core.mission.timing import MissionTiming
from app.core.online import OnlineEstimator

KEYS = ("soc_ekf", "e_p_smoothed_w", "energy_required_j", "soc_final", "soc_min",
        "flight_time_margin_s", "hover_after_s")  # fmt: skip


def estimate_keys(estimates):
    """What identifies an estimate's inputs: its last sample, and whether it had the mission.

    A session predicts without a mission until the download completes, so two estimates
    of one sample may differ only in that.
    """
    return [(m["sample_index"], m["mission_items"] > 0) for m in estimates]


def replay_samples(samples, vehicle, *, soc0, sample_period_s, mission, at):
    """``{(k, with_mission): {key: value}}`` for each pair in ``at``.

    ``samples`` are dicts with the estimator's inputs (``time_s``, ``v_v_mps``, ...,
    ``battery_valid``, ``mission_seq``), in order from index 0.
    """
    prof = timing = None
    if mission is not None:
        nav = vehicle.navigation
        prof = velocity_profile(plan_legs(mission, nav), nav, vehicle.flight_model)
        item = np.asarray(prof.item_index)
        fm = vehicle.flight_model
        timing = MissionTiming.for_profile(
            item, prof.v_v_mps, prof.v_h_mps, prof.duration_s,
            flight_model_error_rel=None if fm is None else fm.time_error_rel,
        )  # fmt: skip
    # The estimator starts as the live one does (and replay): from the first battery
    # sample, through the core's initial_soc, whose SoC must be the soc0 the session sent.
    first = next((s for s in samples if s["battery_valid"]), None)
    start: float | InitialSoc = soc0
    if first is not None:
        start = initial_soc(vehicle.battery, _f(first["voltage_v"]), _f(first["current_a"]))
        if abs(start.soc - soc0) > 1e-12:
            start = soc0  # the session was given its soc0
    # The in-flight time correction sees every mission item change (app.core.mission.timing).
    est = OnlineEstimator(vehicle, sample_period_s=sample_period_s, soc0=start, timing=timing)
    want: dict[int, set[bool]] = {}
    for k, with_mission in at:
        want.setdefault(k, set()).add(with_mission)
    out = {}
    for k, s in enumerate(samples):
        est.update(
            time_s=s["time_s"], v_v_mps=s["v_v_mps"], v_h_mps=s["v_h_mps"],
            power_w=s["power_w"], voltage_v=_f(s["voltage_v"]), current_a=_f(s["current_a"]),
            thrust=_f(s["thrust"]), battery_valid=bool(s["battery_valid"]),
        )  # fmt: skip
        if s["mission_seq"] >= 0:
            est.observe_mission_item(s["time_s"], s["mission_seq"] + 1)  # PX4 numbering
        for with_mission in want.get(k, ()):
            if with_mission and prof is not None and s["mission_seq"] >= 0:
                sel = item >= s["mission_seq"] + 1  # PX4: seq = item index - 1
                p = est.predict(prof.v_v_mps[sel], prof.v_h_mps[sel], prof.duration_s[sel])
            else:
                p = est.predict([], [], [])
            out[k, with_mission] = {
                "soc_ekf": est.soc, "e_p_smoothed_w": est.e_p_smoothed_w,
                "energy_required_j": p.energy_required_j, "soc_final": p.soc_final,
                "soc_min": p.soc_min, "flight_time_margin_s": p.flight_time_margin_s,
                "hover_after_s": p.hover_after_s,
            }  # fmt: skip
    return out


def _f(x):
    return float("nan") if x is None else float(x)


def assert_matches_replay(estimates, expected, *, rel=1e-9, abs_=1e-9):
    """Every estimate with a replayed counterpart equals it, key by key."""
    checked = 0
    for m, k in zip(estimates, estimate_keys(estimates), strict=True):
        if k not in expected or m["soc_ekf"] is None:
            continue
        for key in KEYS:
            a, b = m[key], expected[k][key]
            assert a is not None, f"estimate at sample {k}: {key} is null"
            assert abs(a - b) <= abs_ + rel * abs(b), (
                f"estimate at sample {k}: {key} live {a!r} != replay {b!r}"
            )
        checked += 1
    return checked


_SESSION_MISSION = object()


def session_matches_replay(estimates, samples, vehicle, estimator, *, mission=_SESSION_MISSION):
    """How many of a session's ``estimates`` equal a replay of its ``samples``.

    ``samples``: dicts or :class:`app.vehicles.telemetry.Sample`. The replay starts as
    the session's :class:`app.vehicles.estimate.LiveEstimator` did (its SoC_0 and sample
    period) and flies ``mission`` (by default the estimator's own).
    """
    rows = [x if isinstance(x, dict) else x.to_dict() for x in samples]
    expected = replay_samples(
        rows, vehicle, soc0=estimator.soc0, sample_period_s=estimator.sample_period_s,
        mission=estimator.mission if mission is _SESSION_MISSION else mission,
        at=estimate_keys(estimates),
    )  # fmt: skip
    return assert_matches_replay(estimates, expected)
