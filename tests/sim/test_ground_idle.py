"""The simulated vehicle waits armed on the ground before take-off (``--ground-s``)."""

from pathlib import Path

import numpy as np
import pytest

from app.core.mission.parse import read_mission_file
from app.profiles import load_vehicle
from app.sim.simulator import SimConfig, Simulator
from app.sim.vehicle import truth_vehicle
from app.sim.wind import WindSettings

BOX = Path(__file__).parents[1] / "data" / "missions" / "PX4-Autopilot__MC_mission_box.plan"


@pytest.mark.parametrize("navigator", ["px4", "ardupilot"])
def test_take_off_after_the_ground_idle(navigator):
    p = load_vehicle("paper-hexarotor")
    sim = Simulator(
        read_mission_file(BOX), vehicle=truth_vehicle(p.name), nav=p.navigation,
        wind=WindSettings(), rng=np.random.default_rng(0),
        config=SimConfig(ground_idle_s=10.0), navigator=navigator,
    )  # fmt: skip
    rec = sim.run().record
    first_air = float(rec["time_s"][np.argmax(rec["in_air"] == 1)])
    assert first_air == pytest.approx(10.0, abs=0.2)
    ground = rec["in_air"][rec["time_s"] < 9.5] == 0
    assert ground.all() and (rec["armed"][rec["time_s"] < 9.5] == 1).all()


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_a_ground_idle_that_is_not_a_time_is_refused(bad):
    with pytest.raises(ValueError, match="ground_idle_s"):
        SimConfig(ground_idle_s=bad)
