"""Truth parameters of the simulated vehicles (airframe, rotors, motors, battery).

These are the *simulator's* parameters, chosen from physics and component data, never
from the estimator's fitted models: the estimator (fuzzy power model, 1-RC battery)
must be measured against data it did not generate. ``app/sim/MODEL.md`` gives the
equations and how each number was chosen.

The default vehicle is the reference paper's hexarotor (Table 1): 1.8 kg, six
T-motor Air 2213 920 KV motors with 9.45 x 4.5 in propellers, Air 20A ESCs and a
Turnigy graphene 4 Ah 3S pack, calibrated to draw about 260 W in hover at the
2,245 m test site (Table 5, b_i = 258-262 W).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

INCH_M = 0.0254


@dataclass(frozen=True)
class RotorParams:
    """One rotor (propeller) for blade-element / momentum theory.

    Attributes
    ----------
    radius_m : float
        Tip radius R.
    solidity : float
        sigma = N_b c / (pi R).
    lift_slope_per_rad : float
        Blade section lift-curve slope a.
    collective_rad : float
        Effective blade pitch theta_0 (at 3/4 radius, including twist), used by the
        blade-element thrust relation that sets the rotor speed.
    profile_drag_coeff : float
        Mean blade profile drag coefficient C_d0 (calibrated, see MODEL.md).
    induced_factor : float
        kappa, induced power over ideal momentum-theory power (tip losses, non-uniform
        inflow).
    advance_ratio_k : float
        K in the profile-power term (1 + K mu^2).
    """

    radius_m: float = 9.45 * INCH_M / 2.0
    solidity: float = 0.106
    lift_slope_per_rad: float = 5.7
    collective_rad: float = 0.255
    profile_drag_coeff: float = 0.0692
    induced_factor: float = 1.15
    advance_ratio_k: float = 4.65

    @property
    def disc_area_m2(self) -> float:
        return math.pi * self.radius_m**2


@dataclass(frozen=True)
class MotorParams:
    """Brushless motor and ESC (DC-motor equivalent model).

    Attributes
    ----------
    kv_rpm_per_v : float
        Speed constant (920 KV for the T-motor Air 2213).
    resistance_ohm : float
        Winding plus ESC on-resistance R_m.
    no_load_current_a : float
        I_0.
    esc_efficiency : float
        Switching losses of the ESC (battery power = motor input power / eta_esc).
    """

    kv_rpm_per_v: float = 920.0
    resistance_ohm: float = 0.12
    no_load_current_a: float = 0.4
    esc_efficiency: float = 0.95

    @property
    def kv_rad_per_s_per_v(self) -> float:
        return self.kv_rpm_per_v * 2.0 * math.pi / 60.0

    @property
    def torque_constant_nm_per_a(self) -> float:
        return 1.0 / self.kv_rad_per_s_per_v


@dataclass(frozen=True)
class TruthBatteryParams:
    """A LiPo pack of ``cells_series`` identical cells, each a 2-RC equivalent circuit.

    Resistances are per cell at mid state of charge; each is multiplied by
    ``1 + low_soc_rise * exp(-soc / low_soc_scale)`` (resistance rises toward empty,
    the shape of Chen & Rincon-Mora 2006). Time constants tau = R C are fixed.

    Attributes
    ----------
    capacity_ah : float
        Usable capacity of each cell (series pack: the pack capacity).
    r0_ohm, r1_ohm, r2_ohm : float
        Ohmic, short-term and long-term polarisation resistances per cell.
    tau1_s, tau2_s : float
        Time constants of the two RC pairs.
    """

    name: str = "Turnigy graphene 4Ah 3S (truth)"
    cells_series: int = 3
    capacity_ah: float = 4.0
    nominal_voltage_v: float = 11.1
    r0_ohm: float = 0.0110
    r1_ohm: float = 0.0025
    tau1_s: float = 12.0
    r2_ohm: float = 0.0025
    tau2_s: float = 220.0
    low_soc_rise: float = 1.0
    low_soc_scale: float = 0.08

    def aged(
        self, capacity_fraction: float = 0.85, resistance_factor: float = 1.5
    ) -> TruthBatteryParams:
        """The same pack after cycling: less capacity, more resistance."""
        return replace(
            self,
            name=f"{self.name}, aged ({capacity_fraction:.0%} capacity)",
            capacity_ah=self.capacity_ah * capacity_fraction,
            r0_ohm=self.r0_ohm * resistance_factor,
            r1_ohm=self.r1_ohm * resistance_factor,
            r2_ohm=self.r2_ohm * resistance_factor,
        )


@dataclass(frozen=True)
class TruthVehicle:
    """Airframe-level truth parameters.

    Attributes
    ----------
    mass_kg : float
        Take-off mass including battery.
    rotors : int
    drag_area_xy_m2, drag_area_z_m2 : float
        Body parasitic drag area C_D * S for horizontal and vertical airflow.
    avionics_power_w : float
        Flight controller, GNSS, telemetry radio, receiver, BEC losses.
    idle_duty : float
        ESC duty while armed on the ground (PX4 idle spin).
    battery : TruthBatteryParams
    v_b_s_v : float
        Voltage at which the flight is ended (the paper's V_b,s = 9.6 V).
    home_alt_amsl_m : float
        Default home altitude (the paper's test site, 2,245 m).
    """

    name: str = "paper-hexarotor"
    mass_kg: float = 1.8
    rotors: int = 6
    rotor: RotorParams = field(default_factory=RotorParams)
    motor: MotorParams = field(default_factory=MotorParams)
    drag_area_xy_m2: float = 0.045
    drag_area_z_m2: float = 0.12
    avionics_power_w: float = 5.0
    idle_duty: float = 0.12
    battery: TruthBatteryParams = field(default_factory=TruthBatteryParams)
    v_b_s_v: float = 9.6
    home_alt_amsl_m: float = 2245.0


TRUTH_VEHICLES: dict[str, TruthVehicle] = {
    "paper-hexarotor": TruthVehicle(),
    "paper-hexarotor-aged": TruthVehicle(
        name="paper-hexarotor-aged", battery=TruthBatteryParams().aged()
    ),
}


def truth_vehicle(name: str) -> TruthVehicle:
    """The simulator's truth parameters for a vehicle name.

    Raises
    ------
    ValueError
        If the name has no truth model.
    """
    try:
        return TRUTH_VEHICLES[name]
    except KeyError:
        raise ValueError(
            f"no simulator truth model for vehicle {name!r}; known: {', '.join(TRUTH_VEHICLES)}"
        ) from None
