"""Independent replay of recorded live samples through the core's OnlineEstimator.

The live pipeline (MAVSDK threads, the bridge, the session loop, the recorder) must give
exactly what the core estimator gives for the samples it recorded: this module replays
them with nothing but :class:`app.core.online.OnlineEstimator`, the mission's velocity
profile (what is left of it from the vehicle's position, :class:`MissionAhead`) and the
phases of :mod:`app.core.verdict` (the pre-flight check on the ground, the hand-over cap,
nothing ahead once landed), and returns the expected values at given sample indices.
"""

import numpy as np

from app.core.battery.initial import InitialSoc, initial_soc
from app.core.mission.ahead import MissionAhead
from app.core.mission.legs import local_ne_m, plan_legs
from app.core.mission.profile import velocity_profile
from app.core.mission.timing import MissionTiming
from app.core.online import OnlineEstimator
from app.core.verdict import HANDOVER_S, preflight_check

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
    ahead = (
        None
        if mission is None
        else MissionAhead.from_mission(
            mission, vehicle.navigation, flight=vehicle.flight_model, seq_offset=1
        )
    )
    want: dict[int, set[bool]] = {}
    for k, with_mission in at:
        want.setdefault(k, set()).add(with_mission)
    out = {}
    airborne_since = rested = None
    checks = {}
    touchdown = {}
    for k, s in enumerate(samples):
        if s["in_air"]:
            airborne_since = s["time_s"] if airborne_since is None else airborne_since
        elif airborne_since is None and rested is None and s["battery_valid"]:
            rested = (_f(s["voltage_v"]), _f(s["current_a"]))
        est.update(
            time_s=s["time_s"], v_v_mps=s["v_v_mps"], v_h_mps=s["v_h_mps"],
            power_w=s["power_w"], voltage_v=_f(s["voltage_v"]), current_a=_f(s["current_a"]),
            thrust=_f(s["thrust"]), battery_valid=bool(s["battery_valid"]),
        )  # fmt: skip
        if s["mission_seq"] >= 0:
            est.observe_mission_item(s["time_s"], s["mission_seq"] + 1)  # PX4 numbering
        landed = airborne_since is not None and not s["in_air"]
        if s["in_air"]:
            touchdown.clear()
        for with_mission in want.get(k, ()):
            use = with_mission and ahead is not None and s["mission_seq"] >= 0 and not landed
            if use:
                pos = None
                if all(np.isfinite(_f(s[c])) for c in ("lat_deg", "lon_deg", "alt_m")):
                    h = mission.home
                    n, e = local_ne_m(h.lat_deg, h.lon_deg, np.array([s["lat_deg"]]),
                                      np.array([s["lon_deg"]]))  # fmt: skip
                    pos = [n[0], e[0], -s["alt_m"]]
                rest = ahead.remaining(s["mission_seq"], pos)
                p = est.predict(rest.v_v_mps, rest.v_h_mps, rest.duration_s)
            else:
                p = est.predict([], [], [])
            row = {
                "soc_ekf": est.soc, "e_p_smoothed_w": est.e_p_smoothed_w,
                "energy_required_j": p.energy_required_j, "soc_final": p.soc_final,
                "soc_min": p.soc_min, "flight_time_margin_s": p.flight_time_margin_s,
                "hover_after_s": p.hover_after_s,
            }  # fmt: skip
            pre = None
            if with_mission and mission is not None and rested is not None:
                if rested not in checks:
                    checks[rested] = preflight_check(mission, vehicle, *rested)
                pre = checks[rested]
            if airborne_since is None:  # on the ground: the pre-flight check, or nothing
                for key, value in _preflight_row(pre).items():
                    row[key] = value
            elif pre is not None and not landed and s["time_s"] - airborne_since < HANDOVER_S:
                row["flight_time_margin_s"] = min(
                    row["flight_time_margin_s"], pre.flight_time_margin_s
                )
            if landed:  # the prediction at touchdown is kept while landed
                td = touchdown.setdefault(with_mission, row)
                row = {**td, "soc_ekf": est.soc, "e_p_smoothed_w": est.e_p_smoothed_w}
            out[k, with_mission] = row
    return out


def _preflight_row(pre):
    keys = ("energy_required_j", "soc_final", "soc_min", "flight_time_margin_s", "hover_after_s")
    if pre is None:
        return dict.fromkeys(keys)
    return {
        "energy_required_j": pre.energy_required_j, "soc_final": pre.soc_final,
        "soc_min": pre.soc_min, "flight_time_margin_s": pre.flight_time_margin_s,
        "hover_after_s": pre.hover_after_s,
    }  # fmt: skip


def _f(x):
    return float("nan") if x is None else float(x)


def assert_matches_replay(estimates, expected, *, rel=1e-9, abs_=1e-9):
    """Every estimate with a replayed counterpart equals it, key by key."""
    checked = 0
    for m, k in zip(estimates, estimate_keys(estimates), strict=True):
        if k not in expected:
            continue
        warming_up = m["soc_ekf"] is None  # on the ground: the pre-flight figures only
        if warming_up and m["flight_time_margin_s"] is None:
            continue
        for key in KEYS:
            if warming_up and key in ("soc_ekf", "e_p_smoothed_w"):
                continue
            a, b = m[key], expected[k][key]
            if b is None:  # on the ground with nothing to check: no figure
                assert a is None, f"estimate at sample {k}: {key} {a!r}, expected none"
                continue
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
