"""Fuzzy OCV fitting helpers added to app.core.battery.ocv."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.battery.ocv import arc_length_samples, fit_ocv_models


def _li_ion_curve(soc):
    """A Li-ion-like OCV: steep near empty, gentle slope above."""
    return 3.0 + 0.9 * soc + 0.5 * (1 - np.exp(-soc / 0.05)) + 0.1 * np.exp(-(1 - soc) / 0.05)


def test_arc_length_samples_crowd_the_steep_end() -> None:
    s = np.linspace(0, 1, 2001)
    xs, ys = arc_length_samples(s, _li_ion_curve(s), 400)
    assert xs[0] == 0 and xs[-1] == 1
    assert np.all(np.diff(xs) >= 0)
    assert np.mean(xs < 0.1) > 0.2  # 10 % of the SoC range, over 20 % of the samples
    np.testing.assert_allclose(ys, _li_ion_curve(xs), atol=1e-4)
    with pytest.raises(ValueError, match="increasing"):
        arc_length_samples([0, 0], [1, 2])


def test_fit_ocv_models_accuracy_monotone_round_trip() -> None:
    s = np.linspace(0, 1, 1001)
    fit = fit_ocv_models(s, _li_ion_curve(s), 8)
    assert fit.max_abs_error_v < 0.02
    assert fit.monotone
    assert fit.round_trip_max_abs_soc < 0.03
    assert np.all(np.diff(fit.ocv_of_soc.points, axis=1) >= 0)  # proper trapezoids
    assert np.all(np.diff(fit.soc_of_ocv.points, axis=1) >= 0)
    uniform_rules = fit_ocv_models(s, _li_ion_curve(s), 3)
    assert uniform_rules.max_abs_error_v > fit.max_abs_error_v  # more rules, better fit
