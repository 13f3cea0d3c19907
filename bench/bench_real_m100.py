"""Benchmark: real DJI Matrice 100 flights predicted before take-off and in flight (issue 21).

Data: the shared subset of Rodrigues et al., *Data Collected with Package Delivery Quadcopter
Drone*, Carnegie Mellon University (2020), doi:10.1184/R1/12683453, described in *In-flight
positional and energy use data set of a DJI Matrice 100 quadcopter for small package
delivery*, Scientific Data 8, 155 (2021); CC BY 4.0. Route R1 flights only (the triangle at
4-12 m/s, 25-100 m, 0 or 500 g); flights whose recording stops before the touchdown are left
out (said in the output).

Run::

    python bench/bench_real_m100.py [--quick] [--jobs 2] [--no-mass] [--no-flight-fit]
        [--json out.json]

The flight model (issue 21, "flight time from any log"): each fold fits one with ``fit-flight``
on its training flights' tracks (no mission progress in these logs: the route read from each
track, at its programmed speed) and predicts with it; the default navigation limits are
printed beside (``--no-flight-fit``: without it, as before).

Folds (each trains FlightMargin and the baselines on its training flights only):

* leave one date out: train on the other dates, predict every flight of the left-out date;
* payload: train on the 0 g flights, predict the 500 g flights.

Each predicted flight, as a user would: ``plan-from-log`` on its own log at its programmed
speed (``parameters.csv``) gives the route; ``evaluate`` with its payload gives the pre-flight
E_R, its band and the mission time; ``replay`` (the flight's own velocities, a waypoint every
10 s) gives the whole-flight energy predicted at take-off and the paper's metric
``max |E_R - E^_R| / P_m`` as a share of the flight time. Truth: the energy ``int V I dt`` and
the time from take-off to touchdown (``in_air`` of the M100 reader).

Baselines in the same run, fitted on the same training flights' in-flight samples:

* ``constant``: their mean power, times the plan's time (in flight: times the flight's time);
* ``mean P per (speed, payload)``: the mean power of the training flights with the same
  programmed speed and payload, times the plan's time (same speed, any payload when that
  payload was not trained);
* ``linear``: least squares of power on (1, v_h, v_v, v_h^2, payload) on the plan's segments
  (in flight: on the flight's own velocities).

With the mass model (default; ``--no-mass`` is the tool before it) FlightMargin is trained
with ``--mass-kg`` = :data:`M100_MASS_KG` and every model, the baselines too, is fitted on
the power normalised to the empty vehicle, ``P / ((m + payload) / m)^1.5``, and applied back
with the flight's payload (the mean-per-(speed, payload) baseline only where it has no flight
of that payload). Training settings are printed; they are compute settings (PSO size, the
FCM sample cap, fold count), not fitted to these flights.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import resource
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DATA_DIR = REPO.parent / "shared" / "data" / "flights" / "cmu-m100"
M100_MASS_KG = 3.1
"""Take-off mass without payload: DJI's maximum take-off weight of the M100 (3.6 kg) less the
500 g payload these flights carried at most. A stated assumption (the data set's article
gives no mass); the figures depend on it through the mass factor only."""
INTERVAL_S = 10.0


@dataclass(frozen=True)
class Flight:
    flight: str
    path: Path
    date: str
    payload_kg: float
    speed_mps: float
    altitude_m: float


def flights(data_dir: Path) -> tuple[list[Flight], list[str]]:
    """The R1 flights listed in ``parameters.csv``; and those left out (with the reason)."""
    from app.logs import load_flight_log

    rows = list(csv.DictReader((data_dir / "parameters.csv").read_text().splitlines()))
    out, left = [], []
    for r in rows:
        if r["route"].strip() != "R1":
            continue
        path = data_dir / f"{r['flight']}.csv.gz"
        rec = load_flight_log(path)
        air = np.flatnonzero(rec["in_air"] == 1)
        if air.size == 0 or air[-1] >= len(rec) - 10:
            left.append(f"{r['flight']} (recording ends before the touchdown)")
            continue
        out.append(Flight(r["flight"], path, r["date"], float(r["payload"]) / 1000.0,
                          float(r["speed"]), float(r["altitude"])))  # fmt: skip
    return out, left


def _factor(payload_kg: float | np.ndarray, mass_kg: float | None) -> Any:
    if mass_kg is None:
        return np.ones_like(np.asarray(payload_kg, dtype=float))
    return ((mass_kg + np.asarray(payload_kg, dtype=float)) / mass_kg) ** 1.5


def _linear_x(v_v: np.ndarray, v_h: np.ndarray, payload: np.ndarray) -> np.ndarray:
    return np.column_stack([np.ones_like(v_h), v_h, v_v, v_h * v_h, payload])


def _filled(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    ok = np.isfinite(y)
    return np.interp(t, t[ok], y[ok]) if not ok.all() else y


def _suffix_metric(t: np.ndarray, p_meas: np.ndarray, p_pred: np.ndarray) -> float:
    """max over waypoints every INTERVAL_S of |E_R - E^_R| / P_m, as a share of flight time."""
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    e_m = np.cumsum((p_meas * dt)[::-1])[::-1]
    e_p = np.cumsum((p_pred * dt)[::-1])[::-1]
    step = max(1, round(INTERVAL_S / float(np.median(dt))))
    wp = np.arange(0, t.size - 1, step)
    p_m = float(np.sum(p_meas * dt) / np.sum(dt))
    flight_s = float(np.sum(dt))
    return float(np.max(np.abs(e_m[wp] - e_p[wp])) / p_m / flight_s)


def run_fold(job: dict[str, Any]) -> dict[str, Any]:
    """Train on ``job["train"]``, predict ``job["test"]`` (flight lists)."""
    from app.core.mission.flight_model import fit_flight_model
    from app.core.mission.legs import plan_legs
    from app.core.mission.profile import velocity_profile
    from app.core.mission.track_fit import flight_log_from_track
    from app.core.power_training import TrainingSettings
    from app.logs import load_flight_log
    from app.logs.training import power_samples
    from app.services.evaluation import evaluate
    from app.services.plan_from_log import plan_from_log
    from app.services.power_models import LogInput, train_power
    from app.services.replay import replay
    from app.services.vehicles import builtin_names, builtin_vehicle, compose_vehicle

    mass_kg: float | None = job["mass_kg"]
    train: list[Flight] = job["train"]
    test: list[Flight] = job["test"]
    settings = TrainingSettings(**job["settings"])
    started = time.perf_counter()
    report = train_power([LogInput(f.path.name, f.path, payload_kg=f.payload_kg) for f in train],
                         settings=settings, seed=0, vehicle_mass_kg=mass_kg)  # fmt: skip
    train_s = time.perf_counter() - started
    model = report.model

    # baselines on the same training flights' in-flight samples
    recs = [load_flight_log(f.path, payload_kg=f.payload_kg) for f in train]
    samples, _ = power_samples(recs)
    pay = np.array([f.payload_kg for f in train])[samples.log_id]
    p_norm = samples.power_w / _factor(pay, mass_kg)
    const_w = float(np.mean(p_norm))
    coef, *_ = np.linalg.lstsq(_linear_x(samples.v_v_mps, samples.v_h_mps, pay), p_norm,
                               rcond=None)  # fmt: skip
    per_flight: dict[tuple[float, float], list[float]] = {}
    per_speed: dict[float, list[float]] = {}
    for k, f in enumerate(train):
        sel = samples.log_id == k
        if sel.any():
            per_flight.setdefault((f.speed_mps, f.payload_kg), []).append(
                float(np.mean(samples.power_w[sel]))
            )
            per_speed.setdefault(f.speed_mps, []).append(float(np.mean(p_norm[sel])))

    def mean_power(f: Flight) -> float:
        same = per_flight.get((f.speed_mps, f.payload_kg))
        if same:
            return float(np.mean(same))
        near = per_speed.get(f.speed_mps) or [const_w]
        return float(np.mean(near)) * float(_factor(f.payload_kg, mass_kg))

    base = builtin_vehicle(builtin_names()[0])
    # the flight model from the training flights' tracks (fit-flight on logs without
    # mission progress), at their programmed speeds
    flight_model = None
    fit_s = 0.0
    if job.get("fit_flight", True):
        started = time.perf_counter()
        flight_model = fit_flight_model(
            [flight_log_from_track(load_flight_log(f.path), base.navigation,
                                   speed_mps=f.speed_mps) for f in train],
            base.navigation,
        )  # fmt: skip
        fit_s = time.perf_counter() - started
    vehicle = compose_vehicle(base=base, power_model=model, cells_series=6, capacity_ah=4.5,
                              mass_kg=mass_kg, name="m100",
                              flight_model=flight_model).vehicle  # fmt: skip
    default_vehicle = dataclasses.replace(vehicle, flight_model=None)
    rows = []
    for f in test:
        rec = load_flight_log(f.path, payload_kg=f.payload_kg)
        air = rec["in_air"] == 1
        t = rec["time_s"][air]
        dt = 1.0 / float(rec.metadata["rate_hz"])
        p = rec["power_w"][air]
        ok = np.isfinite(p)
        p = np.interp(t, t[ok], p[ok])
        true_e = float(np.sum(p) * dt)
        true_t = float(air.sum() * dt)
        plan = plan_from_log(f.path.name, f.path, speed_mps=f.speed_mps)
        ev = evaluate(plan.mission, vehicle, soc0=1.0,
                      payload_kg=f.payload_kg if mass_kg is not None else None)  # fmt: skip
        e_hat = ev.evaluation.energy_required_j
        band = ev.evaluation.energy_required_band_j
        t_hat = ev.evaluation.mission_time_s
        ev0 = evaluate(plan.mission, default_vehicle, soc0=1.0,
                       payload_kg=f.payload_kg if mass_kg is not None else None)  # fmt: skip
        nav = vehicle.navigation
        prof = velocity_profile(plan_legs(plan.mission, nav), nav, vehicle.flight_model)
        fac = float(_factor(f.payload_kg, mass_kg))
        seg_x = _linear_x(prof.v_v_mps, prof.v_h_mps, np.full(prof.v_h_mps.size, f.payload_kg))
        lin_plan = float(np.sum(seg_x @ coef * fac * prof.duration_s))
        # in flight, the flight's own velocities
        pm = model.for_payload(f.payload_kg) if mass_kg is not None else model
        rp = replay(rec, dataclasses.replace(vehicle, power_model=pm), interval_s=INTERVAL_S)
        r = rp.result
        vv, vh = (_filled(t, rec[c][air]) for c in ("v_v_mps", "v_h_mps"))
        own_x = _linear_x(vv, vh, np.full(t.size, f.payload_kg))
        lin_own = own_x @ coef * fac
        e_p = r.traces.e_p_smoothed_w
        rows.append({
            "flight": f.flight, "date": f.date, "payload_kg": f.payload_kg,
            "speed_mps": f.speed_mps, "true_energy_j": true_e, "true_time_s": true_t,
            "pre": {"fm": e_hat, "constant": const_w * fac * t_hat,
                    "mean_speed_payload": mean_power(f) * t_hat, "linear": lin_plan},
            "band_j": list(band), "plan_time_s": t_hat,
            "default_flight_model": {"energy_j": ev0.evaluation.energy_required_j,
                                     "band_j": list(ev0.evaluation.energy_required_band_j),
                                     "plan_time_s": ev0.evaluation.mission_time_s},
            "inflight": {"fm": float(r.timeline.energy_predicted_j[0]),
                       "constant": const_w * fac * true_t,
                       "mean_speed_payload": mean_power(f) * true_t,
                       "linear": float(np.sum(lin_own) * dt)},
            "flight_truth_j": float(r.timeline.energy_measured_j[0]),
            "paper_share": {"fm": r.max_abs_error_share,
                            "constant": _suffix_metric(t, p, np.full(t.size, const_w * fac)),
                            "mean_speed_payload": _suffix_metric(
                                t, p, np.full(t.size, mean_power(f))),
                            "linear": _suffix_metric(t, p, lin_own)},
            "e_p_at_10s_w": float(e_p[min(int(10 / dt), e_p.size - 1)]),
            "e_p_median_w": float(np.median(e_p)),
        })  # fmt: skip
    return {
        "fold": job["name"], "kind": job["kind"], "train_s": train_s, "flight_fit_s": fit_s,
        "flight_model": None if flight_model is None else {
            k: v for k, v in flight_model.to_dict().items() if k not in ("residuals", "source")},
        "n_train_samples": report.n_samples, "model": model.training.get("baselines", {})
        .get("model", "fuzzy"),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "rows": rows,
    }  # fmt: skip


MODELS = (
    ("fm", "FlightMargin"),
    ("constant", "constant"),
    ("mean_speed_payload", "mean P per (speed, payload)"),
    ("linear", "linear + payload"),
)


def _pct(x: np.ndarray) -> str:
    a = np.abs(x)
    return f"{np.median(a):5.1f} / {np.percentile(a, 90):5.1f} / {np.max(a):5.1f}"


def summarise(results: list[dict[str, Any]], kind: str) -> list[str]:
    rows = [r for res in results if res["kind"] == kind for r in res["rows"]]
    if not rows:
        return []
    truth = np.array([r["true_energy_j"] for r in rows])
    out = [f"{len(rows)} flights predicted"]
    out.append(f"{'figure, % (|err| median / p90 / max; signed median)':58s}"
               + "".join(f"{name:>30s}" for _, name in MODELS))  # fmt: skip

    def line(label: str, key: str, ref: np.ndarray) -> str:
        cells = []
        for m, _ in MODELS:
            pred = np.array([r[key][m] for r in rows])
            err = 100.0 * (pred - ref) / ref
            cells.append(f"{_pct(err)}; {np.median(err):+5.1f}")
        return f"{label:58s}" + "".join(f"{c:>30s}" for c in cells)

    out.append(line("pre-flight mission energy (plan-from-log route)", "pre", truth))
    band = np.array([r["band_j"] for r in rows])
    inside = (truth >= band[:, 0]) & (truth <= band[:, 1])
    optimistic = truth > band[:, 1]
    out.append(f"  FlightMargin: truth inside the E_R band in {inside.mean():.0%} "
               f"({inside.sum()}/{inside.size}); optimistic misses (truth above the band) "
               f"{optimistic.sum()}, pessimistic {(~inside & ~optimistic).sum()}")  # fmt: skip
    fitted = any(res.get("flight_model") for res in results if res["kind"] == kind)
    t_err = np.array([100 * (r["plan_time_s"] - r["true_time_s"]) / r["true_time_s"]
                      for r in rows])  # fmt: skip
    out.append(f"  mission time (plan vs take-off to touchdown), "
               f"{'flight model fitted on the training tracks' if fitted else 'default'}: "
               f"{_pct(t_err)} %, signed median {np.median(t_err):+.1f} %")  # fmt: skip
    if fitted:
        d = [r["default_flight_model"] for r in rows]
        t0 = np.array([100 * (x["plan_time_s"] - r["true_time_s"]) / r["true_time_s"]
                       for x, r in zip(d, rows, strict=True)])  # fmt: skip
        e0 = np.array([100 * (x["energy_j"] - r["true_energy_j"]) / r["true_energy_j"]
                       for x, r in zip(d, rows, strict=True)])  # fmt: skip
        b0 = np.array([x["band_j"] for x in d])
        in0 = (truth >= b0[:, 0]) & (truth <= b0[:, 1])
        out.append(f"  without the fitted flight model (default navigation): time {_pct(t0)} %, "
                   f"signed {np.median(t0):+.1f} %; FlightMargin energy {_pct(e0)} %, signed "
                   f"{np.median(e0):+.1f} %; band holds {in0.mean():.0%}, optimistic "
                   f"{(truth > b0[:, 1]).sum()}")  # fmt: skip
        fs = [res["flight_fit_s"] for res in results if res["kind"] == kind]
        out.append(f"  flight model fit: {np.median(fs):.0f} s median per fold")
    ftruth = np.array([r["flight_truth_j"] for r in rows])
    out.append(line("in flight, own velocities: whole-flight energy at take-off", "inflight",
                    ftruth))  # fmt: skip
    cells = []
    for m, _ in MODELS:
        share = 100 * np.array([r["paper_share"][m] for r in rows])
        cells.append(f"{np.median(share):5.1f} / {np.percentile(share, 90):5.1f} / "
                     f"{np.max(share):5.1f}")  # fmt: skip
    out.append(f"{'paper metric max|E_R - E^_R|/P_m, % of flight time':58s}"
               + "".join(f"{c:>30s}" for c in cells))  # fmt: skip
    e10 = np.array([r["e_p_at_10s_w"] for r in rows])
    out.append(
        f"  e~_p (Eq. 15) 10 s after take-off: median {np.median(e10):+.0f} W "
        f"(whole flight median {np.median([r['e_p_median_w'] for r in rows]):+.0f} W)"
    )
    folds = [res for res in results if res["kind"] == kind]
    tr = np.array([f["train_s"] for f in folds])
    out.append(f"  training: {np.median(tr):.0f} s median, {tr.max():.0f} s max per fold "
               f"({np.median([f['n_train_samples'] for f in folds]):.0f} samples); peak RSS "
               f"{max(f['peak_rss_mb'] for f in folds):.0f} MB; models written: "
               + ", ".join(sorted({str(f['model']) for f in folds})))  # fmt: skip
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=DATA_DIR)
    ap.add_argument("--quick", action="store_true", help="2 dates and a small swarm")
    ap.add_argument("--jobs", type=int, default=1, help="folds trained in parallel")
    ap.add_argument("--no-mass", action="store_true", help="the tool without the mass model")
    ap.add_argument(
        "--no-flight-fit",
        action="store_true",
        help="the default navigation limits, no flight model fitted on the tracks",
    )
    ap.add_argument("--particles", type=int, default=None)
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--json", type=Path, default=None, help="write every row here")
    args = ap.parse_args()
    if not args.data.is_dir():
        sys.exit(f"no M100 data at {args.data}")
    all_flights, left = flights(args.data)
    dates = sorted({f.date for f in all_flights})
    if args.quick:
        # the two dates with the most flights, so each fold still predicts several
        dates = sorted(dates, key=lambda d: -sum(f.date == d for f in all_flights))[:2]
    settings = {
        "n_particles": args.particles or 4,
        "n_iterations": args.iterations or (2 if args.quick else 3),
        "workers": 1, "max_folds": 4, "fcm_max_samples": 10_000,
    }  # fmt: skip
    mass = None if args.no_mass else M100_MASS_KG
    jobs = [
        {"name": f"date {d}", "kind": "date", "mass_kg": mass, "settings": settings,
         "fit_flight": not args.no_flight_fit,
         "train": [f for f in all_flights if f.date != d],
         "test": [f for f in all_flights if f.date == d]}
        for d in dates
    ]  # fmt: skip
    jobs.append({"name": "0 g -> 500 g", "kind": "payload", "mass_kg": mass, "settings": settings,
                 "fit_flight": not args.no_flight_fit,
                 "train": [f for f in all_flights if f.payload_kg == 0.0],
                 "test": [f for f in all_flights if f.payload_kg > 0.0]})  # fmt: skip
    print(
        f"M100 bench: {len(all_flights)} R1 flights over {len(dates)} dates used; left out "
        f"{len(left)}: {', '.join(left)}"
    )
    print(
        f"settings: {settings}; mass model: "
        f"{'none (--no-mass)' if mass is None else f'{mass} kg, exponent 1.5'}"
    )
    started = time.perf_counter()
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(run_fold, jobs))
    else:
        results = [run_fold(j) for j in jobs]
    for kind, title in (("date", "leave one date out"), ("payload", "train 0 g, predict 500 g")):
        print(f"\n== {title} ==")
        print("\n".join(summarise(results, kind)))
    print(f"\nwall time {time.perf_counter() - started:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=str))


if __name__ == "__main__":
    main()
