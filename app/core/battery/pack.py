"""A pack of identical cells from a cell model (``S`` in series, ``P`` in parallel).

With identical, balanced cells every cell sees the current ``I / P`` and the pack
voltage is ``S`` times a cell's, so the 1-RC model of Eqs. (20)-(23) scales as

* voltages (OCV, nominal): ``x S``
* resistances R_i, R_d: ``x S / P``
* transient capacitance C_d: ``x P / S`` (so ``tau = R_d C_d`` is unchanged)
* charge capacitance C_T (coulomb per unit SoC, Eq. (20)) and capacity Q_B: ``x P``
  (SoC is the same for the pack and each cell).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from app.core.battery.model import BatteryModel, EcmParameters
from app.core.fuzzy import TrapezoidTS


def scale_to_pack(
    cell: BatteryModel, series: int, parallel: int, name: str | None = None
) -> BatteryModel:
    """Scale a cell (or smaller pack) model to ``series`` x ``parallel`` of it.

    The OCV(SoC) consequents are multiplied by ``series``; SoC(OCV) gets its premises
    (voltages) multiplied by ``series`` and its slopes divided by it, so both models
    stay exact transforms of the cell's. ``fit_stats`` keeps the cell's statistics under
    ``cell_fit_stats`` and, at top level, the voltage errors (numeric keys ending in
    ``_v``, e.g. ``rmse_v``) multiplied by ``series``: what identical cells in series
    would show.

    Parameters
    ----------
    cell : BatteryModel
    series, parallel : int
        >= 1.
    name : str, optional
        Default ``"<cell name> <S>S<P>P"``.
    """
    for label, n in (("series", series), ("parallel", parallel)):
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"{label} must be an integer >= 1, got {n!r}")
    s, p = int(series), int(parallel)
    ecm = cell.ecm
    pack_ecm = EcmParameters(
        r_i_ohm=ecm.r_i_ohm * s / p,
        r_d_ohm=ecm.r_d_ohm * s / p,
        c_d_f=ecm.c_d_f * p / s,
        c_t_f=ecm.c_t_f * p,
    )
    fwd = cell.ocv_of_soc
    inv = cell.soc_of_ocv
    stats: dict[str, Any] = {
        k: v * s
        for k, v in cell.fit_stats.items()
        if k.endswith("_v") and isinstance(v, int | float) and not isinstance(v, bool)
    }
    if cell.fit_stats:
        stats["cell_fit_stats"] = dict(cell.fit_stats)
    stats.update({"scaled_from": cell.name, "series": s, "parallel": p})
    return BatteryModel(
        name=name if name is not None else f"{cell.name} {s}S{p}P",
        capacity_ah=cell.capacity_ah * p,
        nominal_voltage_v=cell.nominal_voltage_v * s,
        ecm=pack_ecm,
        ocv_of_soc=TrapezoidTS(
            points=fwd.points, slopes=fwd.slopes * s, intercepts=fwd.intercepts * s
        ),
        soc_of_ocv=TrapezoidTS(
            points=inv.points * s, slopes=inv.slopes / s, intercepts=inv.intercepts
        ),
        cells_series=cell.cells_series * s,
        cells_parallel=cell.cells_parallel * p,
        fit_stats=stats,
        resistance_scale=cell.resistance_scale,
    )


def cell_of_pack(pack: BatteryModel, name: str | None = None) -> BatteryModel:
    """One cell of a pack of identical cells: the inverse of :func:`scale_to_pack`.

    Divides by the pack's ``cells_series`` x ``cells_parallel`` with the scaling rules of
    the module docstring (Eqs. (20)-(23) per cell). ``fit_stats`` are the pack's
    ``cell_fit_stats`` when it was built by :func:`scale_to_pack`, else the pack's with
    the voltage errors (numeric keys ending in ``_v``) divided by ``cells_series``.

    Parameters
    ----------
    pack : BatteryModel
        ``cells_series``, ``cells_parallel`` >= 1.
    name : str, optional
        Default: the name the pack was scaled from, else ``"<pack name> cell"``.
    """
    s, p = pack.cells_series, pack.cells_parallel
    for label, n in (("cells_series", s), ("cells_parallel", p)):
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"battery {pack.name!r}: {label} must be an integer >= 1, got {n!r}")
    ecm = pack.ecm
    cell_ecm = EcmParameters(
        r_i_ohm=ecm.r_i_ohm * p / s,
        r_d_ohm=ecm.r_d_ohm * p / s,
        c_d_f=ecm.c_d_f * s / p,
        c_t_f=ecm.c_t_f / p,
    )
    cell_stats = pack.fit_stats.get("cell_fit_stats")
    if isinstance(cell_stats, dict):
        stats = dict(cell_stats)
    else:
        stats = {
            k: (
                v / s
                if k.endswith("_v") and isinstance(v, int | float) and not isinstance(v, bool)
                else v
            )
            for k, v in pack.fit_stats.items()
        }
    fwd = pack.ocv_of_soc
    inv = pack.soc_of_ocv
    default_name = pack.fit_stats.get("scaled_from")
    return BatteryModel(
        name=name if name is not None else str(default_name or f"{pack.name} cell"),
        capacity_ah=pack.capacity_ah / p,
        nominal_voltage_v=pack.nominal_voltage_v / s,
        ecm=cell_ecm,
        ocv_of_soc=TrapezoidTS(
            points=fwd.points, slopes=fwd.slopes / s, intercepts=fwd.intercepts / s
        ),
        soc_of_ocv=TrapezoidTS(
            points=inv.points / s, slopes=inv.slopes * s, intercepts=inv.intercepts
        ),
        cells_series=1,
        cells_parallel=1,
        fit_stats=stats,
        resistance_scale=pack.resistance_scale,
    )


def rescale_pack(
    battery: BatteryModel, series: int, parallel: int, name: str | None = None
) -> BatteryModel:
    """The same cells as ``battery``, arranged ``series`` x ``parallel``.

    Pack -> cell (:func:`cell_of_pack`) -> pack (:func:`scale_to_pack`), so a 3S1P pack
    rescaled to 4S1P has 4/3 the voltages, R_i and R_d, 3/4 the C_d, and the same
    capacity, C_T and tau. ``fit_stats`` records the pack it came from under
    ``rescaled_from``.

    Parameters
    ----------
    battery : BatteryModel
        A pack (or cell) with its ``cells_series`` and ``cells_parallel``.
    series, parallel : int
        >= 1, of the new pack.
    name : str, optional
        Default ``"<battery name> as <S>S<P>P"``.
    """
    cell = cell_of_pack(battery)
    pack = scale_to_pack(
        cell,
        series,
        parallel,
        name=name if name is not None else f"{battery.name} as {series}S{parallel}P",
    )
    stats = dict(pack.fit_stats)
    stats["rescaled_from"] = {
        "name": battery.name,
        "cells_series": battery.cells_series,
        "cells_parallel": battery.cells_parallel,
    }
    return replace(pack, fit_stats=stats)
