"""End to end on the simulator: training flights -> power model -> replayed validation flight.

The fast counterpart of ``bench/bench_sim_validation.py`` (4 training flights of ~150 s, a
6 x 6 PSO instead of the paper's 30 x 100). Bounds measured (train seeds 1, 3, 5 x
validation seeds 2, 7; subsystem 2 trained with the e_p lead, capped at ~35 s by these
short flights): max |E_R - E^_R| / P_m 8.5-25.9 s, mean 2.7-7.0 s, both predictions
(the paper's same-instant pairing gave 40-54 s and 11-17 s); EKF SoC against the
simulator's true SoC RMSE 0.073, max 0.13-0.145. The bounds leave about 50 % headroom;
they guard the pipeline (a broken unit, sign or sequence mapping gives hundreds of
seconds), not the paper's 7 s, which needs the full benchmark.
"""

import dataclasses

import numpy as np

from app.core.mission.legs import plan_legs
from app.core.mission.profile import velocity_profile
from app.core.power_training import TrainingSettings, train_power_model
from app.core.replay import MissionAhead, replay_flight
from app.logs.training import power_samples
from app.profiles import load_vehicle
from app.sim.simulator import SimConfig, Simulator
from app.sim.training import training_flights, validation_mission
from app.sim.vehicle import truth_vehicle
from app.sim.wind import WindSettings

MAX_ERROR_BOUND_S = 40.0
MEAN_ERROR_BOUND_S = 11.0
SOC_RMSE_BOUND = 0.11
SOC_MAX_BOUND = 0.22


def test_sim_train_replay_pipeline() -> None:
    paper = load_vehicle("paper-hexarotor")
    truth = truth_vehicle(paper.name)
    flights = training_flights(
        4, np.random.default_rng(3), vehicle=truth, nav=paper.navigation, duration_s=150.0
    )
    samples, sels = power_samples([f.record for f in flights])
    assert all(0 < s.kept < s.in_air for s in sels)  # ground, take-off and landing dropped
    model = train_power_model(
        samples, np.random.default_rng(0), settings=TrainingSettings(n_particles=6, n_iterations=6)
    )
    vehicle = dataclasses.replace(paper, power_model=model)

    rng = np.random.default_rng(2)
    mission = validation_mission()
    val = Simulator(
        mission, vehicle=truth, nav=paper.navigation, wind=WindSettings.paper(rng), rng=rng,
        config=SimConfig(compute_margin=False),
    ).run()  # fmt: skip
    assert val.end_reason == "mission_complete"
    prof = velocity_profile(plan_legs(mission, paper.navigation), paper.navigation)
    ahead = MissionAhead(
        prof.v_v_mps, prof.v_h_mps, prof.duration_s, np.asarray(prof.item_index, dtype=np.int64)
    )
    own = replay_flight(val.record, vehicle)
    planned = replay_flight(val.record, vehicle, mission=ahead)
    for r in (own, planned):
        assert r.timeline.time_s.size == 42  # one evaluation per mission item flown
        assert np.isfinite(r.max_abs_error_s)
        assert r.max_abs_error_s < MAX_ERROR_BOUND_S
        assert r.mean_abs_error_s < MEAN_ERROR_BOUND_S
        assert 340.0 < r.flight_time_s < 400.0
    # the simulator's record numbers items the PX4 way: no seq-offset warning, and the
    # last waypoint's prediction covers only the landing leg (seconds, not a whole leg)
    assert not any("autopilot" in w for w in planned.warnings)
    assert abs(planned.timeline.error_s[-1]) < 5.0

    air = np.flatnonzero(val.record["in_air"] == 1)
    true_soc = val.record["true_soc"][air[0] : air[-1] + 1]
    err = own.traces.soc_ekf - true_soc
    assert np.sqrt(np.mean(err**2)) < SOC_RMSE_BOUND
    assert np.max(np.abs(err)) < SOC_MAX_BOUND
    assert np.max(np.abs(own.traces.soc_cc - true_soc)) < 0.02  # coulomb counting reference
