"""Issue 20: a pack's estimate across flights, its health flag, the batteries it is flown on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.core.battery.pack_history import (
    FlightPackEstimate,
    HealthThresholds,
    combine_flights,
    fit_trend,
    pack_batteries,
    widen_band,
)


def _flights(cap: list[float], res: list[float], rel: float = 0.05) -> list[FlightPackEstimate]:
    return [
        FlightPackEstimate(c, rel * c, False, r, rel * r, True, 100)
        for c, r in zip(cap, res, strict=True)
    ]


def test_the_trend_follows_a_linear_ageing_and_keeps_its_systematic_doubt() -> None:
    rng = np.random.default_rng(0)
    cycles = np.arange(1, 21)
    truth = 4.0 * (1 - 0.01 * cycles)
    stat = 0.02 * truth
    values = truth + rng.normal(0.0, stat)
    total = np.hypot(stat, 0.08 * values)
    t = fit_trend(cycles, values, total, systematic_rel=0.08)
    assert t is not None and t.n_flights == 20
    assert t.value == pytest.approx(truth[-1], abs=2 * 0.02 * 4.0)
    assert t.slope_per_cycle == pytest.approx(-0.04, abs=0.01)
    # the systematic part is not averaged away over 20 flights
    assert t.std >= 0.08 * t.value
    assert fit_trend([], [], [], systematic_rel=0.08) is None
    one = fit_trend([3], [3.5], [0.3], systematic_rel=0.0)
    assert one is not None and one.value == 3.5 and one.std == pytest.approx(0.3)


def test_the_flag_says_which_threshold_and_why() -> None:
    th = HealthThresholds(min_capacity_fraction=0.8, max_resistance_ratio=1.5)
    fresh = combine_flights([1, 2, 3], _flights([4.0] * 3, [0.04] * 3), nominal_capacity_ah=4.0,
                            nominal_resistance_ohm=0.04, thresholds=th)  # fmt: skip
    assert not fresh.health_flag and fresh.capacity_fraction == pytest.approx(1.0)
    weak = combine_flights([1, 2, 3], _flights([3.0] * 3, [0.04] * 3), nominal_capacity_ah=4.0,
                           nominal_resistance_ohm=0.04, thresholds=th)  # fmt: skip
    assert weak.health_flag and len(weak.health_reasons) == 1
    assert "capacity 3.00 Ah is 75 %" in weak.health_reasons[0]
    high = combine_flights([1, 2, 3], _flights([4.0] * 3, [0.07] * 3), nominal_capacity_ah=4.0,
                           nominal_resistance_ohm=0.04, thresholds=th)  # fmt: skip
    assert high.health_flag and "1.75 x" in high.health_reasons[0]
    none = combine_flights([], [], nominal_capacity_ah=4.0, nominal_resistance_ohm=0.04)
    assert none.capacity is None and none.resistance is None and not none.health_flag


def test_the_pack_is_never_flown_better_than_its_model(paper) -> None:
    r0 = paper.ecm.r_i_ohm
    better = combine_flights([1, 2, 3], _flights([4.6] * 3, [0.6 * r0] * 3),
                             nominal_capacity_ah=4.0, nominal_resistance_ohm=r0)  # fmt: skip
    b = pack_batteries(paper, better)
    assert b.central is paper and b.capacity_factor == 1.0 and b.resistance_factor == 1.0
    assert b.pessimistic.capacity_ah <= paper.capacity_ah
    worse = combine_flights([1, 2, 3], _flights([3.2] * 3, [1.4 * r0] * 3),
                            nominal_capacity_ah=4.0, nominal_resistance_ohm=r0)  # fmt: skip
    w = pack_batteries(paper, worse)
    assert w.capacity_factor == pytest.approx(0.8, abs=0.02)
    assert w.central.ecm.r_i_ohm == pytest.approx(1.4 * paper.ecm.r_i_ohm, rel=0.02)
    assert w.central.ecm.tau_s == pytest.approx(paper.ecm.tau_s)
    assert w.central.ecm.c_t_f == pytest.approx(w.capacity_factor * paper.ecm.c_t_f)
    assert w.pessimistic.capacity_ah < w.central.capacity_ah < w.optimistic.capacity_ah
    assert w.pessimistic.ecm.r_i_ohm > w.central.ecm.r_i_ohm


def test_the_band_widens_by_the_pack_as_one_more_source() -> None:
    lo, hi = widen_band(300.0, (260.0, 330.0), 240.0, 350.0)
    assert lo == pytest.approx(300.0 - math.hypot(40.0, 60.0))
    assert hi == pytest.approx(300.0 + math.hypot(30.0, 50.0))
    assert widen_band(300.0, (260.0, 330.0), 300.0, 300.0) == (260.0, 330.0)
