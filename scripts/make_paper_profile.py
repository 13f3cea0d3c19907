"""Regenerates app/profiles/paper-hexarotor.json from the paper's transcribed tables.

Usage: python scripts/make_paper_profile.py ../shared/reference/paper-hexarotor.json

The published Table 4 (SoC(OCV)) does not invert Table 3 (ERRATA 2), so the profile's
``soc_of_ocv`` is fitted from Table 3 by ``invert_ocv_model``; Table 4 is kept, as
published, under ``battery.soc_of_ocv_published``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from app.core.battery.model import BatteryModel, EcmParameters
from app.core.battery.ocv import invert_ocv_model
from app.core.fuzzy import TrapezoidTS
from app.core.margin import MarginSettings
from app.core.power import FuzzySubsystem, PowerModel
from app.core.vehicle import NavigationLimits, VehicleProfile

PAPER_SOC_OF_OCV_RULES = 8
"""Rules of the fitted inverse: 8 keep the round trip within 0.006 above SoC 0.5."""


def main(source: str) -> None:
    paper = json.loads(Path(source).read_text())
    bat = paper["battery"]
    ocv_of_soc = TrapezoidTS.from_dict({"rules": bat["ocv_of_soc_rules"]})
    battery = BatteryModel(
        name=bat["name"],
        capacity_ah=bat["capacity_ah"],
        nominal_voltage_v=bat["nominal_voltage_v"],
        cells_series=bat["cells_series"],
        ecm=EcmParameters(**bat["ecm"]),
        ocv_of_soc=ocv_of_soc,
        soc_of_ocv=invert_ocv_model(ocv_of_soc, PAPER_SOC_OF_OCV_RULES),
        fit_stats={"source": "paper Table 2 (ECM), Table 3 (OCV), inverse fitted from Table 3"},
    )
    pm = paper["power_model"]
    power = PowerModel(
        subsystem1=FuzzySubsystem(
            centers=pm["subsystem1"]["centers"],
            m=pm["subsystem1"]["fcm_exponent_m"],
            consequents=pm["subsystem1"]["consequents"],
            inputs=("v_v_mps", "v_h_mps"),
        ),
        subsystem2=FuzzySubsystem(
            centers=pm["subsystem2"]["centers"],
            m=pm["subsystem2"]["fcm_exponent_m"],
            consequents=pm["subsystem2"]["consequents"],
            inputs=("v_v_mps", "v_h_mps", "e_p_w"),
        ),
        maf_window=50,
        sample_period_s=0.1,
        training={"source": "paper Tables 5 and 6", **pm["training"]},
    )
    airframe = paper["airframe"]
    profile = VehicleProfile(
        name="paper-hexarotor",
        description=(
            f"{airframe['name']}: {airframe['rotors']} x {airframe['propeller_in'][0]} in rotors, "
            f"{airframe['mass_kg']} kg, {bat['name']}; power model from flights at "
            f"{airframe['test_site_altitude_m']} m"
        ),
        mass_kg=airframe["mass_kg"],
        rotors=airframe["rotors"],
        battery=battery,
        power_model=power,
        margin=MarginSettings(**paper["margin"]),
        navigation=NavigationLimits(),
    )
    data = profile.to_dict()
    data["battery"]["soc_of_ocv_published"] = {"rules": bat["soc_of_ocv_rules"]}
    out = Path(__file__).resolve().parents[1] / "app" / "profiles" / "paper-hexarotor.json"
    out.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "../shared/reference/paper-hexarotor.json")
