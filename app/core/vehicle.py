"""A vehicle profile: battery, power model, margin limits and navigation limits.

Navigation defaults are PX4 multicopter parameter defaults (parameter names given), so a
profile without them flies missions the way a stock PX4 would.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from app.core.battery.model import BatteryModel
from app.core.margin import MarginSettings
from app.core.power import PowerModel

if TYPE_CHECKING:
    from app.core.mission.flight_model import FlightModel


@dataclass(frozen=True)
class NavigationLimits:
    """How the autopilot flies a mission (all m, m/s, m/s^2, s)."""

    cruise_speed_mps: float = 5.0  # MPC_XY_CRUISE
    max_horizontal_speed_mps: float = 12.0  # MPC_XY_VEL_MAX
    climb_speed_mps: float = 3.0  # MPC_Z_V_AUTO_UP
    descent_speed_mps: float = 1.5  # MPC_Z_V_AUTO_DN
    takeoff_speed_mps: float = 1.5  # MPC_TKO_SPEED
    land_speed_mps: float = 0.7  # MPC_LAND_SPEED
    horizontal_accel_mps2: float = 3.0  # MPC_ACC_HOR
    up_accel_mps2: float = 4.0  # MPC_ACC_UP_MAX
    down_accel_mps2: float = 3.0  # MPC_ACC_DOWN_MAX
    acceptance_radius_m: float = 2.0  # NAV_ACC_RAD
    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT
    rtl_return_alt_m: float = 60.0  # RTL_RETURN_ALT

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not value > 0:
                raise ValueError(f"navigation limit {name} must be positive, got {value!r}")


@dataclass(frozen=True, eq=False)
class VehicleProfile:
    """Everything FlightMargin knows about one vehicle.

    ``thrust_voltage_alpha`` is a prior ``[alpha_1, alpha_2]`` for Eq. (33) from earlier
    flights, used before take-off when no RLS fit exists yet; ``None`` means
    V_b,min = V_b,s before take-off.

    ``flight_model`` (optional, JSON key ``"flight_model"``) is how this vehicle flies its
    legs, fitted from its logs (:mod:`app.core.mission.flight_model`, ``flightmargin
    fit-flight``); ``None``: the PX4-like velocity profile, with a wider time band.
    """

    name: str
    battery: BatteryModel
    power_model: PowerModel
    margin: MarginSettings = field(default_factory=MarginSettings)
    navigation: NavigationLimits = field(default_factory=NavigationLimits)
    mass_kg: float | None = None
    rotors: int | None = None
    thrust_voltage_alpha: tuple[float, float] | None = None
    description: str = ""
    flight_model: FlightModel | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "flightmargin.vehicle/1",
            "name": self.name,
            "description": self.description,
            "mass_kg": self.mass_kg,
            "rotors": self.rotors,
            "battery": self.battery.to_dict(),
            "power_model": self.power_model.to_dict(),
            "margin": asdict(self.margin),
            "navigation": asdict(self.navigation),
            "thrust_voltage_alpha": (
                None if self.thrust_voltage_alpha is None else list(self.thrust_voltage_alpha)
            ),
            "flight_model": None if self.flight_model is None else self.flight_model.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> VehicleProfile:
        from app.core.mission.flight_model import FlightModel  # mission imports this module

        alpha = data.get("thrust_voltage_alpha")
        flight = data.get("flight_model")
        return cls(
            name=str(data["name"]),
            description=str(data.get("description", "")),
            mass_kg=data.get("mass_kg"),
            rotors=data.get("rotors"),
            battery=BatteryModel.from_dict(data["battery"]),
            power_model=PowerModel.from_dict(data["power_model"]),
            margin=MarginSettings(**data.get("margin", {})),
            navigation=NavigationLimits(**data.get("navigation", {})),
            thrust_voltage_alpha=None if alpha is None else (float(alpha[0]), float(alpha[1])),
            flight_model=None if flight is None else FlightModel.from_dict(flight),
        )
