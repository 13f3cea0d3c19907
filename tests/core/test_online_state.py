"""OnlineEstimator.state_dict / from_state, the EKF - coulomb counting flag, the covariance."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from app.core.battery.ekf import SocEkf, robust_noise
from app.core.battery.initial import initial_soc
from app.core.online import OnlineEstimator
from app.profiles import load_vehicle
from app.sim.simulator import SimConfig, Simulator
from app.sim.training import validation_mission
from app.sim.vehicle import truth_vehicle
from app.sim.wind import WindSettings

PAPER = load_vehicle("paper-hexarotor")


@pytest.fixture(scope="module")
def flight():
    """The first 120 s of a simulated validation flight from true SoC 0.8 (seed 3)."""
    rng = np.random.default_rng(3)
    sim = Simulator(
        validation_mission(), vehicle=truth_vehicle(PAPER.name), nav=PAPER.navigation,
        wind=WindSettings.paper(rng), rng=rng, config=SimConfig(soc0=0.8, max_time_s=120.0),
    )  # fmt: skip
    return sim.run().record


def _feed(est: OnlineEstimator, rec, ks) -> list:
    out = []
    for k in ks:
        v, i = float(rec["voltage_v"][k]), float(rec["current_a"][k])
        sample = {
            "time_s": float(rec["time_s"][k]),
            "v_v_mps": float(rec["v_v_mps"][k]),
            "v_h_mps": float(rec["v_h_mps"][k]),
            "power_w": float(rec["power_w"][k]),
            "voltage_v": v,
            "current_a": i,
            "thrust": float(rec["thrust"][k]),
            "battery_valid": bool(np.isfinite(v) and np.isfinite(i)),
        }
        out.append(est.update(**sample))
    return out


def test_restored_estimator_continues_identically(flight) -> None:
    rec = flight
    n = len(rec["time_s"])
    start = initial_soc(PAPER.battery, float(rec["voltage_v"][0]), float(rec["current_a"][0]))
    a = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=start)
    _feed(a, rec, range(n // 2))
    saved = json.loads(json.dumps(a.state_dict(), allow_nan=False))  # JSON-safe, no NaN
    b = OnlineEstimator.from_state(PAPER, saved)
    rest = range(n // 2, n)
    sa, sb = _feed(a, rec, rest), _feed(b, rec, rest)
    for x, y in zip(sa, sb, strict=True):
        assert x.soc == y.soc and x.soc_cc == y.soc_cc and x.soc_std == y.soc_std
        assert x.e_p_smoothed_w == y.e_p_smoothed_w
        np.testing.assert_array_equal(x.alpha, y.alpha)
        assert x.soc_disagreement_growing == y.soc_disagreement_growing
    pa = a.predict([0.0, -1.0], [5.0, 0.0], [60.0, 10.0])
    pb = b.predict([0.0, -1.0], [5.0, 0.0], [60.0, 10.0])
    np.testing.assert_equal(dataclasses.asdict(pa), dataclasses.asdict(pb))
    assert a.state_dict() == b.state_dict()
    # A state for another vehicle, or of another version, is refused.
    other = dataclasses.replace(PAPER, name="other")
    with pytest.raises(ValueError, match="saved for vehicle"):
        OnlineEstimator.from_state(other, saved)
    with pytest.raises(ValueError, match="version"):
        OnlineEstimator.from_state(PAPER, {**saved, "version": 99})


def test_covariance_stays_symmetric_psd_and_consistent_on_a_simulated_flight(flight) -> None:
    # Stepped over the simulator's record (a 2-RC pack the 1-RC paper model does not match):
    # P symmetric positive semi-definite at every step, and the true SoC inside 3 sigma.
    rec = flight
    b = PAPER.battery
    start = initial_soc(b, float(rec["voltage_v"][0]), float(rec["current_a"][0]))
    ekf = SocEkf(b, robust_noise(b), soc0=start.soc, p0=start.covariance, v_d0=start.v_d_v)
    t, i, v, truth = rec["time_s"], rec["current_a"], rec["voltage_v"], rec["true_soc"]
    inside = 0
    for k in range(1, t.size):
        s = ekf.step(
            float(i[k]), float(v[k]), float(t[k] - t[k - 1]), input_current_a=float(i[k - 1])
        )
        p = s.covariance
        np.testing.assert_array_equal(p, p.T)
        assert np.linalg.eigvalsh(p).min() >= -1e-15
        inside += abs(s.soc - truth[k]) <= 3 * np.sqrt(p[0, 0])
    assert inside == t.size - 1  # measured: every step


def test_a_capacity_the_model_gets_wrong_is_flagged_as_growing_disagreement() -> None:
    # A model fitted to the pack when it was new (fit statistics: 10 mV), and a pack that has
    # since lost 40 % of its capacity but still follows the model's OCV: coulomb counting
    # runs away at 1/0.6 of the true rate while the EKF follows the voltage, and the gap
    # grows beyond 3 sigma of the filter until it is flagged. With the right capacity the
    # same flight raises no flag.
    b = dataclasses.replace(PAPER.battery, fit_stats={"rmse_v": 0.01, "capacity_source": "fit"})
    small = dataclasses.replace(
        b, capacity_ah=0.6 * b.capacity_ah, ecm=dataclasses.replace(b.ecm, c_t_f=0.6 * b.ecm.c_t_f)
    )
    for pack_c_t, expect in ((small.ecm.c_t_f, True), (b.ecm.c_t_f, False)):
        est = OnlineEstimator(dataclasses.replace(PAPER, battery=b), sample_period_s=0.5, soc0=0.95)
        soc, flagged, k = 0.95, False, 0
        while soc > 0.3:
            i = 20.0
            v = float(b.ocv_of_soc(soc)) - (b.ecm.r_i_ohm + b.ecm.r_d_ohm) * i
            st = est.update(
                time_s=0.5 * k, v_v_mps=0.0, v_h_mps=0.0, power_w=v * i, voltage_v=v,
                current_a=i, thrust=float("nan"), battery_valid=True,
            )  # fmt: skip
            flagged |= st.soc_disagreement_growing
            soc -= i * 0.5 / pack_c_t
            k += 1
        assert flagged is expect
        assert abs(st.soc - soc) <= abs(st.soc_cc - soc) + 1e-3  # the EKF is the closer one


def test_the_pack_estimate_is_saved_and_a_version_3_state_still_loads(flight) -> None:
    rec = flight
    n = len(rec["time_s"])
    start = initial_soc(PAPER.battery, float(rec["voltage_v"][0]), float(rec["current_a"][0]))
    a = OnlineEstimator(PAPER, sample_period_s=0.1, soc0=start)
    _feed(a, rec, range(n // 2))
    saved = json.loads(json.dumps(a.state_dict(), allow_nan=False))
    assert saved["version"] == 4 and "pack_health" in saved
    b = OnlineEstimator.from_state(PAPER, saved)
    assert b.pack == a.pack
    rest = range(n // 2, n)
    for x, y in zip(_feed(a, rec, rest), _feed(b, rec, rest), strict=True):
        assert x.pack == y.pack and x.pack_weaker == y.pack_weaker
    assert np.isfinite(a.pack.resistance_factor)  # the take-off and manoeuvres are steps
    # A state saved before issue 18 (version 3: no pack, no new noise fields) resumes with
    # the noise it was saved with and a pack estimate that starts from there.
    old = json.loads(json.dumps(saved))
    old["version"] = 3
    del old["pack_health"]
    del old["settings"]["pack_health"]
    for key in ("resistance_rel_std", "monotone_ocv", "clip_soc"):
        del old["settings"]["ekf_noise"][key]
    for key in ("capacity_factor", "resistance_factor", "resistance_rel_std"):
        del old["ekf"][key]
    c = OnlineEstimator.from_state(PAPER, old)
    assert c.soc == pytest.approx(saved["soc"]) and c.pack == type(c.pack)()
    assert not c._ekf.noise.monotone_ocv  # as it was saved
    states = _feed(c, rec, rest)
    assert all(np.isfinite(s.soc) for s in states)
    assert np.isfinite(c.predict([0.0], [5.0], [60.0]).flight_time_margin_s)
