"""The built-in paper profile evaluates the paper's printed tables as published."""

import json
from pathlib import Path

import numpy as np
import pytest

from app.core.battery.ocv import invert_ocv_model
from app.core.fuzzy import TrapezoidTS
from app.profiles import ProfileError, builtin_dict, builtin_names, load_vehicle

PAPER = load_vehicle("paper-hexarotor")


def invertible(soc, ocv):
    """Where the forward model is strictly monotone: above all earlier, below all later."""
    ok = np.ones(soc.size, bool)
    ok[1:] &= ocv[1:] > np.maximum.accumulate(ocv)[:-1]
    ok[:-1] &= ocv[:-1] < np.minimum.accumulate(ocv[::-1])[::-1][1:]
    return ok


def test_profile_carries_the_paper_constants():
    assert "paper-hexarotor" in builtin_names()
    assert PAPER.margin.delta_t_max == 0.78
    assert PAPER.margin.v_b_s_v == 9.6
    assert PAPER.margin.soc_s == 0.10
    ecm = PAPER.battery.ecm
    assert (ecm.r_i_ohm, ecm.r_d_ohm, ecm.c_d_f, ecm.c_t_f) == (0.0416, 0.0096, 1016.0, 14400.0)
    assert PAPER.battery.energy_total_j == pytest.approx(4.0 * 11.1 * 3600)  # Eq. (38)
    assert PAPER.power_model.subsystem1.n_clusters == 2
    assert PAPER.power_model.subsystem2.m == 1.0338
    assert PAPER.mass_kg == 1.8 and PAPER.rotors == 6


def test_table3_evaluates_as_published_errata_1_and_2():
    ocv = PAPER.battery.ocv_of_soc
    assert ocv(0.0) == pytest.approx(10.76, abs=0.005)  # rule 1 alone, membership 0.39
    np.testing.assert_allclose(ocv(np.array([0.1, 0.2, 0.3])), [11.12, 11.20, 11.32], atol=0.006)
    assert ocv(1.0) == pytest.approx(12.60, abs=0.01)  # a full 3S pack: 4.2 V per cell


def test_published_table4_fails_the_round_trip_and_the_profile_does_not_use_it():
    published = TrapezoidTS.from_dict(
        builtin_dict("paper-hexarotor")["battery"]["soc_of_ocv_published"]
    )
    ocv = PAPER.battery.ocv_of_soc
    back = published(ocv(np.array([0.1, 0.2, 0.3])))
    np.testing.assert_allclose(back, [0.34, 0.34, 0.33], atol=0.01)  # ERRATA 2
    assert np.max(np.abs(back - [0.1, 0.2, 0.3])) > 0.2  # the failure, found
    # Rule 2's consequent inside its own core: 0.1716 * 10.8 - 1.1852 = 0.67.
    assert 0.1716 * 10.8 - 1.1852 == pytest.approx(0.668, abs=1e-3)
    # Above SoC 0.5 the published tables agree: median 0.007, worst 0.025 at SoC 0.63.
    s = np.linspace(0.5, 1.0, 51)
    err = np.abs(published(ocv(s)) - s)
    assert np.median(err) < 0.01 and err.max() < 0.03
    # The profile's SoC(OCV) is not Table 4.
    assert PAPER.battery.soc_of_ocv.n_rules != published.n_rules


def test_profile_soc_of_ocv_is_fitted_from_table3_and_round_trips():
    ocv = PAPER.battery.ocv_of_soc
    refit = invert_ocv_model(ocv, PAPER.battery.soc_of_ocv.n_rules)
    np.testing.assert_allclose(refit.points, PAPER.battery.soc_of_ocv.points, atol=1e-9)
    s = np.linspace(0.0, 1.0, 1001)
    o = ocv(s)
    ok = invertible(s, o)
    # Table 3 itself dips near SoC 0.10-0.17 and 0.35-0.41: there no inverse exists.
    assert not ok[(s > 0.11) & (s < 0.16)].any() and not ok[(s > 0.36) & (s < 0.40)].any()
    err = np.abs(PAPER.battery.soc_of_ocv(o) - s)
    assert err[ok & (s >= 0.5)].max() < 0.01
    assert err[ok].max() < 0.035  # worst next to the dips, where OCV is nearly flat


def test_subsystem1_hover_power_matches_a_hand_evaluation_of_table5():
    # x = (0, 0): squared distances to the centres of Table 5, Eq. (5) with m = 1.4628.
    d2 = np.array([0.0069**2 + 4.0424**2, 0.0022**2 + 1.2231**2])
    w = d2 ** (-1 / (1.4628 - 1))
    u = w / w.sum()
    expected = u[0] * 262.2819 + u[1] * 258.4393  # a1 v_v + a2 v_h vanish at rest
    assert PAPER.power_model.power_now_w([0.0], [0.0])[0] == pytest.approx(expected, rel=1e-12)
    assert 255 < expected < 265


def test_load_vehicle_reports_bad_names_and_files(tmp_path: Path):
    with pytest.raises(ProfileError, match="no such profile"):
        load_vehicle("no-such-vehicle")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ProfileError, match="not valid JSON"):
        load_vehicle(bad)
    partial = tmp_path / "partial.json"
    data = PAPER.to_dict()
    del data["battery"]
    partial.write_text(json.dumps(data))
    with pytest.raises(ProfileError, match="field battery: is missing"):
        load_vehicle(partial)
    good = tmp_path / "good.json"
    good.write_text(json.dumps(PAPER.to_dict()))
    assert load_vehicle(good).power_model.power_now_w([0.0], [3.0]) == pytest.approx(
        PAPER.power_model.power_now_w([0.0], [3.0])
    )


def test_bad_profiles_are_refused_not_evaluated(tmp_path: Path, capsys):
    from app.cli import main

    with pytest.raises(ProfileError, match="not a file"):
        load_vehicle(tmp_path)  # a directory
    data = PAPER.to_dict()
    data["battery"]["capacity_ah"] = -4.0
    neg = tmp_path / "neg.json"
    neg.write_text(json.dumps(data))
    with pytest.raises(ProfileError, match=r"field battery\.capacity_ah: must be positive"):
        load_vehicle(neg)
    mission = Path(__file__).parents[1] / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"
    assert main(["evaluate", str(mission), "--vehicle", str(neg)]) == 2  # not a GO
    assert main(["evaluate", str(mission), "--vehicle", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "field battery.capacity_ah: must be positive" in err and "not a file" in err
