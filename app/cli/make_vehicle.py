"""``flightmargin make-vehicle --out VEHICLE.json``: compose a vehicle profile.

Starts from a base profile (default the built-in ``paper-hexarotor``) and replaces what
is given: a battery from ``fit-battery --json``, a power model from ``train-power``, the
pack's cell arrangement, its capacity, the margin limits of Section 3.4 and some
navigation limits. Everything is validated before anything is written, and the file is
written atomically, so a failed run leaves no output (and keeps an older file intact).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from app.cli import UserError
from app.core.battery.model import BatteryModel, EcmParameters
from app.core.battery.pack import rescale_pack
from app.core.margin import MarginSettings
from app.core.power import PowerModel
from app.core.vehicle import VehicleProfile
from app.profiles import MAX_PROFILE_BYTES, ProfileError, load_vehicle, profile_from_dict

POWER_MODEL_KIND = "flightmargin.power_model/1"
VEHICLE_KIND = "flightmargin.vehicle/1"

# A Li-ion / LiPo / LiFePO4 cell's nominal voltage lies well inside this range; outside it
# the battery's cells_series is probably not the number of cells in series.
CELL_NOMINAL_RANGE_V = (1.8, 4.5)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "make-vehicle",
        help="compose a vehicle profile from a base profile, a battery and a power model",
        description=(
            "Write a vehicle profile JSON for evaluate/replay/sim: start from --from "
            "(default paper-hexarotor) and replace the battery (from fit-battery --json), "
            "the power model (from train-power), the cell arrangement, the capacity, the "
            "margin limits or navigation limits given. V_b,s scales with the cells in "
            "series unless --v-b-s is given."
        ),
    )
    p.add_argument("--out", required=True, metavar="VEHICLE.json", help="profile JSON to write")
    p.add_argument(
        "--from",
        dest="base",
        default="paper-hexarotor",
        metavar="PROFILE",
        help="base profile: built-in name or profile JSON (default paper-hexarotor)",
    )
    p.add_argument("--name", help="profile name (default: the --out file name without .json)")
    p.add_argument(
        "--battery", metavar="BATTERY.json", help="battery model from fit-battery --json"
    )
    p.add_argument("--power-model", metavar="MODEL.json", help="power model from train-power")
    p.add_argument(
        "--cells-series", type=int, metavar="S", help="rearrange the battery's cells: S in series"
    )
    p.add_argument(
        "--cells-parallel",
        type=int,
        metavar="P",
        help="rearrange the battery's cells: P in parallel",
    )
    p.add_argument(
        "--capacity-ah",
        type=float,
        metavar="Q",
        help="pack capacity Q_B in Ah (C_T scales with it; R_i, R_d, C_d are kept)",
    )
    p.add_argument("--delta-t-max", type=float, metavar="D", help="delta_T,max, 0-1 (paper 0.78)")
    p.add_argument("--v-b-s", type=float, metavar="V", help="V_b,s in volts (paper 9.6 V for 3S)")
    p.add_argument("--soc-s", type=float, metavar="SOC", help="SoC_s, 0-1 (paper 0.10)")
    p.add_argument("--cruise-speed-mps", type=float, metavar="V", help="mission cruise speed")
    p.add_argument("--mass-kg", type=float, metavar="M", help="take-off mass")
    p.add_argument(
        "--flight-model", metavar="FLIGHT.json", help="flight-time model from fit-flight"
    )
    p.set_defaults(func=run)


# --- reading inputs ---------------------------------------------------------------------


def _read_json(path: str, flag: str) -> dict[str, Any]:
    where = f"{flag} {path}"
    try:
        size = os.stat(path).st_size
        if size > MAX_PROFILE_BYTES:
            raise UserError(f"{where}: file is larger than {MAX_PROFILE_BYTES} bytes")
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise UserError(f"{where}: no such file") from None
    except OSError as exc:
        raise UserError(f"{where}: cannot read: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a JSON object, got a JSON {type(data).__name__}")
    return data


def _kind_of(data: dict[str, Any]) -> str:
    """What a JSON object looks like: 'vehicle', 'power model', 'battery' or ''."""
    kind = data.get("kind")
    if kind == VEHICLE_KIND or ("battery" in data and "power_model" in data):
        return "vehicle profile"
    if kind == POWER_MODEL_KIND or "subsystem1" in data:
        return "power model"
    if "ecm" in data or "ocv_of_soc" in data:
        return "battery model"
    return ""


def _load_battery(path: str) -> BatteryModel:
    data = _read_json(path, "--battery")
    where = f"--battery {path}"
    kind = _kind_of(data)
    if kind == "power model":
        raise UserError(f"{where}: is a power model JSON, not a battery model (use --power-model)")
    if kind == "vehicle profile":
        raise UserError(f"{where}: is a vehicle profile, not a battery model (use --from)")
    for key in ("cells_series", "cells_parallel"):
        n = data.get(key, 1)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise UserError(f"{where}: {key} must be an integer >= 1, got {n!r}")
    try:
        battery = BatteryModel.from_dict(data)
    except KeyError as exc:
        raise UserError(
            f"{where}: not a battery model JSON (missing field {exc.args[0]!r}; "
            "make one with fit-battery --json)"
        ) from None
    except (TypeError, ValueError, AttributeError, IndexError) as exc:
        raise UserError(f"{where}: not a usable battery model ({exc})") from None
    _check_battery(battery, where)
    return battery


def _load_power_model(path: str) -> PowerModel:
    data = _read_json(path, "--power-model")
    where = f"--power-model {path}"
    kind = _kind_of(data)
    if kind == "battery model":
        raise UserError(f"{where}: is a battery model JSON, not a power model (use --battery)")
    if kind == "vehicle profile":
        raise UserError(f"{where}: is a vehicle profile, not a power model (use --from)")
    try:
        model = PowerModel.from_dict(data)
        hover = float(model.power_now_w(0.0, 0.0)[0])
        ahead = float(model.power_ahead_w(0.0, 0.0, 0.0)[0])
    except KeyError as exc:
        raise UserError(
            f"{where}: not a power model JSON (missing field {exc.args[0]!r}; "
            "make one with train-power)"
        ) from None
    except (TypeError, ValueError, AttributeError, IndexError) as exc:
        raise UserError(f"{where}: not a usable power model ({exc})") from None
    if model.maf_window < 1 or not (
        math.isfinite(model.sample_period_s) and model.sample_period_s > 0
    ):
        raise UserError(
            f"{where}: maf_window must be >= 1 and sample_period_s positive, got "
            f"{model.maf_window} and {model.sample_period_s}"
        )
    if not (math.isfinite(hover) and math.isfinite(ahead)):
        raise UserError(f"{where}: the model's hover power is not a finite number")
    return model


def _load_base(name_or_path: str) -> VehicleProfile:
    try:
        return load_vehicle(name_or_path)
    except ProfileError as exc:
        kind = ""
        if os.path.isfile(name_or_path):
            with contextlib.suppress(OSError, UnicodeDecodeError, ValueError):
                with open(name_or_path, encoding="utf-8") as fh:
                    data = json.load(fh)
                kind = _kind_of(data) if isinstance(data, dict) else ""
        if kind == "battery model":
            raise UserError(
                f"--from {name_or_path}: is a battery model, not a vehicle profile (use --battery)"
            ) from None
        if kind == "power model":
            raise UserError(
                f"--from {name_or_path}: is a power model, not a vehicle profile "
                "(use --power-model)"
            ) from None
        raise UserError(f"--from {exc}") from None


def _check_battery(battery: BatteryModel, where: str) -> None:
    """Checks BatteryModel itself does not make: positive sizes, a usable OCV curve."""
    for label, value in (
        ("capacity_ah", battery.capacity_ah),
        ("nominal_voltage_v", battery.nominal_voltage_v),
    ):
        if not (math.isfinite(value) and value > 0):
            raise UserError(f"{where}: {label} must be a positive number, got {value!r}")
    try:
        ocv_lo = float(battery.ocv_of_soc(0.0))
        ocv_hi = float(battery.ocv_of_soc(1.0))
        soc_mid = float(battery.soc_of_ocv(float(battery.ocv_of_soc(0.5))))
    except (TypeError, ValueError, IndexError) as exc:
        raise UserError(f"{where}: cannot evaluate the OCV models ({exc})") from None
    if not (math.isfinite(ocv_lo) and math.isfinite(ocv_hi) and ocv_hi > ocv_lo > 0):
        raise UserError(
            f"{where}: OCV(SoC) must rise from SoC 0 to 1, got {ocv_lo:g} V to {ocv_hi:g} V"
        )
    if not math.isfinite(soc_mid):
        raise UserError(f"{where}: SoC(OCV) is not finite inside the OCV range")
    if not 0.9 * ocv_lo <= battery.nominal_voltage_v <= 1.1 * ocv_hi:
        raise UserError(
            f"{where}: nominal voltage {battery.nominal_voltage_v:g} V does not fit the "
            f"battery's OCV range {ocv_lo:.2f}-{ocv_hi:.2f} V"
        )


def _finite(value: float | None, flag: str) -> None:
    if value is not None and not math.isfinite(value):
        raise UserError(f"{flag} must be a finite number, got {value}")


# --- composing --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Composed:
    profile: VehicleProfile
    base: VehicleProfile
    changes: tuple[str, ...]
    v_b_s_note: str
    cell_note: str


def _with_capacity(battery: BatteryModel, capacity_ah: float) -> BatteryModel:
    # Same cells, more or less charge: C_T = 3600 Q_B eta (Eq. 20) keeps its eta.
    ratio = capacity_ah / battery.capacity_ah
    ecm = battery.ecm
    return dataclasses.replace(
        battery,
        capacity_ah=capacity_ah,
        ecm=EcmParameters(
            r_i_ohm=ecm.r_i_ohm, r_d_ohm=ecm.r_d_ohm, c_d_f=ecm.c_d_f, c_t_f=ecm.c_t_f * ratio
        ),
    )


def compose(args: argparse.Namespace) -> _Composed:
    """The profile the flags describe, fully validated; raises UserError."""
    for flag in ("capacity_ah", "delta_t_max", "v_b_s", "soc_s", "cruise_speed_mps", "mass_kg"):
        _finite(getattr(args, flag), "--" + flag.replace("_", "-"))
    base = _load_base(args.base)
    changes: list[str] = []

    battery = base.battery
    if args.battery:
        battery = _load_battery(args.battery)
        changes.append(f"battery from {args.battery}")
    if args.cells_series is not None or args.cells_parallel is not None:
        s = battery.cells_series if args.cells_series is None else args.cells_series
        p = battery.cells_parallel if args.cells_parallel is None else args.cells_parallel
        if s < 1 or p < 1:
            raise UserError(f"--cells-series and --cells-parallel must be >= 1, got {s} and {p}")
        if (s, p) != (battery.cells_series, battery.cells_parallel):
            old = f"{battery.cells_series}S{battery.cells_parallel}P"
            try:
                battery = rescale_pack(battery, s, p)
            except ValueError as exc:
                raise UserError(f"cannot rescale the battery: {exc}") from None
            changes.append(f"cells rearranged {old} -> {s}S{p}P")
    if args.capacity_ah is not None:
        if not args.capacity_ah > 0:
            raise UserError(f"--capacity-ah must be positive, got {args.capacity_ah}")
        battery = _with_capacity(battery, args.capacity_ah)
        changes.append(f"capacity {args.capacity_ah:g} Ah")
    _check_battery(battery, "the battery")

    per_cell_v = battery.nominal_voltage_v / battery.cells_series
    cell_note = ""
    if not CELL_NOMINAL_RANGE_V[0] <= per_cell_v <= CELL_NOMINAL_RANGE_V[1]:
        cell_note = (
            f"note: {per_cell_v:.2f} V nominal per cell is not a lithium cell's; check that "
            f"the battery's cells_series ({battery.cells_series}) is right"
        )

    power_model = base.power_model
    if args.power_model:
        power_model = _load_power_model(args.power_model)
        changes.append(f"power model from {args.power_model}")

    s0, s1 = base.battery.cells_series, battery.cells_series
    margin = base.margin
    v_b_s_note = ""
    if args.v_b_s is not None:
        v_b_s = args.v_b_s
        v_b_s_note = "(given)"
    elif s1 != s0:
        v_b_s = margin.v_b_s_v * s1 / s0
        v_b_s_note = (
            f"(scaled from {margin.v_b_s_v:.2f} V with the cells in series, {s0}S -> {s1}S)"
        )
        changes.append(f"V_b,s scaled to {v_b_s:.2f} V")
    else:
        v_b_s = margin.v_b_s_v
    try:
        margin = MarginSettings(
            delta_t_max=margin.delta_t_max if args.delta_t_max is None else args.delta_t_max,
            v_b_s_v=v_b_s,
            soc_s=margin.soc_s if args.soc_s is None else args.soc_s,
        )
    except ValueError as exc:
        flags = {"delta_t_max": "--delta-t-max", "v_b_s_v": "--v-b-s", "soc_s": "--soc-s"}
        which = next((f for k, f in flags.items() if str(exc).startswith(k)), "margin")
        raise UserError(f"{which}: {exc}") from None
    ocv_full = float(battery.ocv_of_soc(1.0))
    if not margin.v_b_s_v < ocv_full:
        raise UserError(
            f"V_b,s {margin.v_b_s_v:.2f} V is not below the battery's full-charge OCV "
            f"{ocv_full:.2f} V: no charge would be usable (set --v-b-s)"
        )
    for flag in ("delta_t_max", "v_b_s", "soc_s"):
        if getattr(args, flag) is not None:
            changes.append(f"--{flag.replace('_', '-')} {getattr(args, flag):g}")

    navigation = base.navigation
    if args.cruise_speed_mps is not None:
        if args.cruise_speed_mps > navigation.max_horizontal_speed_mps:
            raise UserError(
                f"--cruise-speed-mps {args.cruise_speed_mps:g} exceeds the profile's maximum "
                f"horizontal speed {navigation.max_horizontal_speed_mps:g} m/s"
            )
        try:
            navigation = dataclasses.replace(navigation, cruise_speed_mps=args.cruise_speed_mps)
        except ValueError as exc:
            raise UserError(f"--cruise-speed-mps: {exc}") from None
        changes.append(f"cruise speed {args.cruise_speed_mps:g} m/s")
    mass_kg = base.mass_kg
    if args.mass_kg is not None:
        if not args.mass_kg > 0:
            raise UserError(f"--mass-kg must be positive, got {args.mass_kg}")
        mass_kg = args.mass_kg
        changes.append(f"mass {args.mass_kg:g} kg")

    flight_model = base.flight_model
    if getattr(args, "flight_model", None):
        from app.core.mission.flight_model import FlightModel

        data = _read_json(args.flight_model, "--flight-model")
        try:
            flight_model = FlightModel.from_dict(data)
        except (TypeError, ValueError) as exc:
            raise UserError(f"--flight-model {args.flight_model}: {exc}") from None
        changes.append(f"flight model from {args.flight_model}")

    name = (args.name if args.name is not None else Path(args.out).stem).strip()
    if not name:
        raise UserError("--name must not be empty")
    description = base.description
    if changes:
        description = f"made by make-vehicle from {base.name}: " + "; ".join(changes)
    try:
        profile = VehicleProfile(
            name=name,
            battery=battery,
            power_model=power_model,
            margin=margin,
            navigation=navigation,
            mass_kg=mass_kg,
            rotors=base.rotors,
            # Eq. (33)'s prior was fitted to the base battery's voltages.
            thrust_voltage_alpha=base.thrust_voltage_alpha if s1 == s0 else None,
            description=description,
            flight_model=flight_model,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return _Composed(profile, base, tuple(changes), v_b_s_note, cell_note)


# --- writing ----------------------------------------------------------------------------


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same directory."""
    if path.is_dir():
        raise UserError(f"--out {path}: is a directory")
    directory = path.parent
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise UserError(
            f"--out {path}: cannot write in {directory}: {exc.strerror or exc}"
        ) from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise UserError(f"--out {path}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def run(args: argparse.Namespace) -> int:
    composed = compose(args)
    out = Path(args.out)
    text = json.dumps(composed.profile.to_dict(), indent=1) + "\n"
    try:
        # What evaluate/replay will do with the file, before it exists.
        profile_from_dict(json.loads(text), source=str(out))
    except ProfileError as exc:  # pragma: no cover - compose() validated everything
        raise UserError(f"the composed profile does not load back: {exc}") from None
    _write_atomic(out, text)
    print(format_summary(composed, str(out)))
    return 0


def format_summary(c: _Composed, out: str) -> str:
    v = c.profile
    b = v.battery
    e = b.ecm
    pm = v.power_model
    s1, s2 = pm.subsystem1, pm.subsystem2
    hover_now = float(pm.power_now_w(0.0, 0.0)[0])
    hover_ahead = float(pm.power_ahead_w(0.0, 0.0, 0.0)[0])
    lines = [
        f"wrote vehicle profile {v.name!r} to {out}",
        f"  based on              {c.base.name}"
        + (f"; {'; '.join(c.changes)}" if c.changes else " (unchanged)"),
        f"battery {b.name!r}, {b.cells_series}S{b.cells_parallel}P",
        f"  capacity Q_B          {b.capacity_ah:.3f} Ah",
        f"  nominal voltage       {b.nominal_voltage_v:.3f} V "
        f"({b.nominal_voltage_v / b.cells_series:.3f} V per cell)",
        f"  energy E_T (Eq. 38)   {b.energy_total_j / 1e3:.2f} kJ "
        f"({b.energy_total_j / 3600:.1f} Wh)",
        f"  OCV over SoC 0-1      {float(b.ocv_of_soc(0.0)):.2f}-{float(b.ocv_of_soc(1.0)):.2f} V",
        "  1-RC model (Eqs. 20-23):",
        f"    R_i                 {e.r_i_ohm * 1e3:.3f} mOhm",
        f"    R_d                 {e.r_d_ohm * 1e3:.3f} mOhm",
        f"    C_d                 {e.c_d_f:.1f} F  (tau = R_d C_d = {e.tau_s:.2f} s)",
        f"    C_T                 {e.c_t_f:.0f} F  (Q_B eta = {e.usable_capacity_ah:.3f} Ah)",
    ]
    if c.cell_note:
        lines.append(f"  {c.cell_note}")
    lines += [
        "power model (Section 3.2.2):",
        f"  subsystem 1 (Eq. 13)  M1 = {s1.n_clusters} clusters, m1 = {s1.m:.4f}",
        f"  subsystem 2 (Eq. 16)  M2 = {s2.n_clusters} clusters, m2 = {s2.m:.4f}",
        f"  hover power           {hover_now:.1f} W now (Eq. 13), "
        f"{hover_ahead:.1f} W ahead with e_p = 0 (Eq. 16)",
        f"  MAF window j (Eq. 15) {pm.maf_window} samples x {pm.sample_period_s:g} s",
    ]
    val = pm.validation
    if "mean_abs_error_w" in val:
        lines.append(
            f"  validation |e_p|      mean {val['mean_abs_error_w']:.2f} W, "
            f"max {val.get('max_abs_error_w', float('nan')):.2f} W"
        )
    m = v.margin
    lines += [
        "margin limits (Section 3.4):",
        f"  delta_T,max           {m.delta_t_max:.3f}",
        f"  V_b,s                 {m.v_b_s_v:.2f} V ({m.v_b_s_v / b.cells_series:.3f} V per cell)"
        + (f" {c.v_b_s_note}" if c.v_b_s_note else ""),
        f"  SoC_s                 {m.soc_s:.3f}",
        f"navigation: cruise {v.navigation.cruise_speed_mps:g} m/s, "
        f"max horizontal {v.navigation.max_horizontal_speed_mps:g} m/s, "
        f"climb {v.navigation.climb_speed_mps:g} m/s; mass "
        + ("unknown" if v.mass_kg is None else f"{v.mass_kg:g} kg"),
    ]
    fm = v.flight_model
    lines.append(
        "flight model: none (evaluate uses the PX4-like profile and a wider time band)"
        if fm is None
        else f"flight model: fitted on {fm.source.get('n_flights', '?')} flight(s), "
        f"time error {100 * fm.time_error_rel:.1f} % RMS"
    )
    if v.thrust_voltage_alpha is None and c.base.thrust_voltage_alpha is not None:
        lines.append("  the base profile's Eq. (33) prior was dropped: it belongs to its battery")
    return "\n".join(lines)
