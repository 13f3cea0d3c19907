"""Live monitoring capacity and latency: N simulated vehicles at 10 Hz, 100 dashboard clients.

Run: python bench/bench_live.py [--vehicles 10,25,50] [--clients 100] [--duration-s 20]
                                [--redis | --redis-only] [--router]

Everything is real and on 127.0.0.1: a server process (uvicorn, SQLite, flights recorded),
a simulator process flying N validation-mission vehicles in real time (one MAVLink system
and UDP port each; the server's sessions ask 10 Hz position/velocity and battery), and
this process holding the WebSocket clients (90 % on ``/ws/vehicles/{id}`` round-robin,
10 % on ``/ws/fleet``).

* **Sustained**: over the measurement window every vehicle gets >= 1.8 estimates/s (the
  target is 2 Hz) and its estimator is fed >= 9 samples/s, with no sample dropped by the
  thread-to-asyncio bridge.
* **Latency**: frame receive time in the client minus ``received_at`` (when the server
  received the last telemetry sample the estimate includes): telemetry in to WebSocket
  out. Estimates are made at 2 Hz, so this includes up to one sample period of waiting.
* **Baseline** (same run): the estimator alone in this process, per vehicle-second (10
  samples fed + 2 estimates); ``1 / cost`` is the most vehicles one core could estimate,
  and the sustained count is reported against it.
* ``--redis``: two server processes and a redis-server; vehicles alternate between A and
  B, all clients connect to B, so half the estimates cross Redis.
* ``--router``: every vehicle sends to one port and is connected as
  ``udpin://127.0.0.1:PORT?sysid=N`` (as behind a MAVLink router): one MAVSDK instance and
  link per server process instead of one per vehicle (MAVSDK allows 32 links per process).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def fleet_main(ports: list[int], max_wall_s: float) -> None:
    """Child process: fly one simulated vehicle per port, in real time."""
    from tests.sim_link import validation_vehicle

    vehicles = [
        validation_vehicle(p, sysid=1 + (k % 250), seed=k, speedup=1.0) for k, p in enumerate(ports)
    ]
    end = time.monotonic() + max_wall_s
    try:
        while time.monotonic() < end:
            now = time.monotonic()
            for v in vehicles:
                v.tick(now)
            time.sleep(0.03)  # ~30 ticks/s: enough for 10 Hz telemetry, cheap for 50 vehicles
    finally:
        for v in vehicles:
            v.close()


def baseline_cost_s() -> float:
    """CPU seconds per vehicle-second of the estimator alone (10 samples + 2 estimates)."""
    from app.profiles import load_vehicle
    from app.sim.training import validation_mission
    from app.vehicles.estimate import LiveEstimator
    from app.vehicles.session import record_samples
    from tests.sim_link import free_port, validation_vehicle

    sim = validation_vehicle(free_port(), speedup=1.0).sim
    samples = record_samples(sim.run().record)[600:1800]  # in the air
    est = LiveEstimator(load_vehicle("paper-hexarotor"))
    est.set_mission(validation_mission())
    t0 = time.process_time()
    for k, s in enumerate(samples):
        est.feed(s)
        if k % 5 == 0 and est.online is not None:
            est.estimate()
    return (time.process_time() - t0) / (len(samples) / 10.0)


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def _clients(ws_base: str, vids: list[int], n: int, duration_s: float, warmup_s: float):
    import websockets

    latencies: list[float] = []
    parts: list[tuple[float, float]] = []
    per_vehicle: dict[str, list[tuple[float, int]]] = {str(v): [] for v in vids}
    degraded_drops = 0
    t_start = time.monotonic() + warmup_s
    t_end = t_start + duration_s

    async def one(path: str, record: bool) -> None:
        nonlocal degraded_drops
        async with websockets.connect(ws_base + path, open_timeout=30, max_queue=None) as ws:
            while time.monotonic() < t_end:
                try:
                    frame = await asyncio.wait_for(ws.recv(), 1.0)
                except TimeoutError:
                    continue
                now_wall, now = time.time(), time.monotonic()
                if now < t_start:
                    continue
                m = json.loads(frame)
                if m.get("received_at") is not None:
                    latencies.append(now_wall - m["received_at"])
                    parts.append((m["wall_time"] - m["received_at"], now_wall - m["wall_time"]))
                if record:
                    per_vehicle[m["vehicle_id"]].append((now, m["sample_index"]))
                    if "dropped" in (m.get("degraded") or ""):
                        degraded_drops += 1

    n_fleet = max(1, n // 10)
    tasks = [one("/ws/fleet", k == 0) for k in range(n_fleet)]
    tasks += [one(f"/ws/vehicles/{vids[k % len(vids)]}", False) for k in range(n - n_fleet)]
    await asyncio.gather(*tasks)
    return latencies, parts, per_vehicle, degraded_drops


def run_case(
    n_vehicles: int, n_clients: int, duration_s: float, redis: bool, router: bool = False
) -> dict:
    from tests.live.procs import ServerProcess
    from tests.servers import start_redis
    from tests.sim_link import free_port as free_udp_port

    tmp = Path(tempfile.mkdtemp(prefix="bench-live-"))
    redis_server = start_redis() if redis else None
    env = {
        "DATABASE_URL": f"sqlite:///{tmp / 'bench.db'}",
        "REDIS_URL": redis_server.url if redis_server else "",
        "FLIGHTMARGIN_API_TOKEN": "",
    }
    servers = [ServerProcess(env, tmp / "a.log")]
    fleet = None
    try:
        servers[0].wait_ready()
        if redis:  # B starts after A has migrated the shared SQLite file
            servers.append(ServerProcess(env, tmp / "b.log"))
            servers[1].wait_ready()
        client = servers[0].client()
        base = next(r for r in client.get("/api/vehicles").json() if r["name"] == "paper-hexarotor")
        # --router: a process's vehicles on one port, told apart by system id (one link)
        shared = [free_udp_port() for _ in servers]
        ports = [shared[k % len(servers)] if router else free_udp_port() for k in range(n_vehicles)]
        vids = []
        for k in range(n_vehicles):
            body = {
                "name": f"bench-{k}", "battery_id": base["battery_id"],
                "power_model_id": base["power_model_id"], "margin": base["margin"],
                "navigation": base["navigation"],
            }  # fmt: skip
            r = client.post("/api/vehicles", json=body)
            r.raise_for_status()
            vids.append(int(r.json()["id"]))
        connected, refused = [], []
        for k, (vid, port) in enumerate(zip(vids, ports, strict=True)):
            srv = servers[k % len(servers)]
            url = f"udpin://127.0.0.1:{port}" + (f"?sysid={1 + k % 250}" if router else "")
            r = srv.client().post(f"/api/vehicles/{vid}/connect", json={"url": url})
            if r.status_code == 503:  # MAVSDK's links per process (MAX_MAVLINK_LINKS)
                refused.append(r.json()["message"])
                continue
            r.raise_for_status()
            connected.append(vid)
        vids = connected
        warmup_s = 8.0 + 0.1 * n_vehicles
        fleet = __import__("subprocess").Popen(
            [sys.executable, __file__, "--_fleet", ",".join(map(str, ports)),
             "--_max-wall-s", str(warmup_s + duration_s + 30)],
            cwd=ROOT,
        )  # fmt: skip
        cpu0 = [_cpu_s(s.proc.pid) for s in servers]
        wall0 = time.monotonic()
        latencies, parts, per_vehicle, drops = asyncio.run(
            _clients(servers[-1].ws_base, vids, n_clients, duration_s, warmup_s)
        )
        span = time.monotonic() - wall0
        cpu = [(_cpu_s(s.proc.pid) - c) / span for s, c in zip(servers, cpu0, strict=True)]
        fleet_cpu = _cpu_s(fleet.pid) / span
    finally:
        if fleet is not None:
            fleet.kill()
            fleet.wait()
        for s in servers:
            s.stop()
        if redis_server is not None:
            redis_server.stop()
    est_rates, sample_rates = [], []
    for rows in per_vehicle.values():
        if len(rows) < 2:
            est_rates.append(0.0)
            sample_rates.append(0.0)
            continue
        span = rows[-1][0] - rows[0][0]
        est_rates.append((len(rows) - 1) / span if span > 0 else 0.0)
        sample_rates.append((rows[-1][1] - rows[0][1]) / span if span > 0 else 0.0)
    lat = np.asarray(latencies) * 1000.0
    return {
        "vehicles": n_vehicles,
        "connected": len(vids),
        "refused": len(refused),
        "refused_why": refused[0] if refused else "",
        "clients": n_clients,
        "processes": len(servers),
        "router": router,
        "estimate_hz_min": float(np.min(est_rates)),
        "estimate_hz_median": float(np.median(est_rates)),
        "sample_hz_min": float(np.min(sample_rates)),
        "sample_hz_median": float(np.median(sample_rates)),
        "dropped_sample_reports": drops,
        "latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else float("nan"),
        "latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else float("nan"),
        "frames": int(lat.size),
        "estimate_delay_ms_p50": float(np.median([a for a, _ in parts])) * 1000 if parts else 0.0,
        "delivery_ms_p50": float(np.median([b for _, b in parts])) * 1000 if parts else 0.0,
        "delivery_ms_p99": float(np.percentile([b for _, b in parts], 99)) * 1000 if parts else 0.0,
        "server_cpu": [round(c, 2) for c in cpu],
        "fleet_cpu": round(fleet_cpu, 2),
        "sustained": bool(
            not refused and min(est_rates) >= 1.8 and min(sample_rates) >= 9.0 and drops == 0
        ),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--vehicles", default="10,25,50", help="comma-separated fleet sizes")
    p.add_argument("--clients", type=int, default=100)
    p.add_argument("--duration-s", type=float, default=20.0)
    p.add_argument("--redis", action="store_true", help="also two processes over Redis")
    p.add_argument("--redis-only", action="store_true", help="only two processes over Redis")
    p.add_argument(
        "--router", action="store_true",
        help="all vehicles on one port, by system id (as behind a MAVLink router)",
    )  # fmt: skip
    p.add_argument("--_fleet", help=argparse.SUPPRESS)
    p.add_argument("--_max-wall-s", type=float, default=120.0, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args._fleet:
        fleet_main([int(x) for x in args._fleet.split(",")], args._max_wall_s)
        return
    cost = baseline_cost_s()
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start")
    print(
        f"baseline: estimator alone {1000 * cost:.1f} ms CPU per vehicle-second "
        f"(10 samples + 2 estimates) -> at most {1 / cost:.0f} vehicles per core"
    )
    cases = [] if args.redis_only else [(int(n), False) for n in args.vehicles.split(",")]
    if args.redis or args.redis_only:
        cases += [(int(n), True) for n in args.vehicles.split(",")]
    print(
        f"{'procs':>5} {'veh':>4} {'clients':>7} {'est Hz min/med':>15} "
        f"{'samples Hz min/med':>19} {'lat p50':>8} {'lat p99':>8} {'frames':>7} "
        f"{'server CPU':>11} {'sustained':>9} {'vs baseline':>11}"
    )
    for n, redis in cases:
        r = run_case(n, args.clients, args.duration_s, redis, args.router)
        print(
            f"{r['processes']:>5} {n:>4} {r['clients']:>7} "
            f"{r['estimate_hz_min']:>7.2f}/{r['estimate_hz_median']:<7.2f} "
            f"{r['sample_hz_min']:>9.2f}/{r['sample_hz_median']:<9.2f} "
            f"{r['latency_ms_p50']:>6.0f}ms {r['latency_ms_p99']:>6.0f}ms {r['frames']:>7} "
            f"{','.join(f'{c:.0%}' for c in r['server_cpu']):>11} {r['sustained']!s:>9} "
            f"{n * cost:>10.2f}c",
            flush=True,
        )
        if r["refused"]:
            print(f"      {r['refused']} of {n} refused (503): {r['refused_why']}", flush=True)
        print(
            f"      sample-in to estimate p50 {r['estimate_delay_ms_p50']:.0f} ms; estimate to "
            f"client p50 {r['delivery_ms_p50']:.0f} ms, p99 {r['delivery_ms_p99']:.0f} ms; "
            f"simulator fleet CPU {r['fleet_cpu']:.0%}",
            flush=True,
        )
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    print(
        "vs baseline: CPU cores the estimators alone would need for that fleet "
        "(server CPU beside it: the rest is MAVSDK, JSON, WebSockets, recording)"
    )


if __name__ == "__main__":
    main()
