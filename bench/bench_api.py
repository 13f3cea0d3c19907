"""Throughput and latency of ``POST /api/missions/{id}/evaluations`` against the
in-process evaluation of the same mission: what the service adds, as a ratio.

Starts ``flightmargin serve`` (uvicorn, one process) in a subprocess on a free loopback
port with a fresh SQLite database (or ``--database-url``), uploads the 100-waypoint
QGroundControl mission, and has ``--clients`` threads (default 20), each with its own
keep-alive HTTP connection, post evaluations of it on the built-in ``paper-hexarotor``
until ``--requests`` are done. Beside it, the same mission evaluated in this process
with ``app.services.evaluation.evaluate`` (the mission parsed once), and the whole of
what the endpoint computes in process (parse the stored file, evaluate, report JSON).

    python bench/bench_api.py [--requests 600] [--clients 20] [--database-url URL]

``--mixed`` runs the mixed load of ``bench/api_mixed.py`` instead (readers, writers, a job
flood, a 60 MB upload and a live vehicle at once) on each of ``--engines`` (a fresh SQLite
file; a throw-away PostgreSQL cluster started from the Debian binaries):

    python bench/bench_api.py --mixed [--engines sqlite,postgresql] [--duration-s 60]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "tests" / "data" / "missions" / "qgroundcontrol__100Waypoints.waypoints.txt"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(
    database_url: str, port: int, log: Path, env_extra: dict[str, str] | None = None
) -> subprocess.Popen[bytes]:
    env = {**os.environ, "DATABASE_URL": database_url, "FLIGHTMARGIN_API_TOKEN": ""}
    env.update(env_extra or {})
    env.pop("REDIS_URL", None)
    cmd = [sys.executable, "-m", "app", "serve", "--host", "127.0.0.1", "--port", str(port),
           "--log-level", "warning"]  # fmt: skip
    process = subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=log.open("wb"))
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise SystemExit(f"the server exited with {process.returncode}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                return process
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    process.kill()
    raise SystemExit("the server did not answer /api/health within 60 s")


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    k = min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))
    return ordered[k]


def in_process_times(repeat: int) -> tuple[float, float]:
    """Median seconds of (evaluate on a parsed mission, parse + evaluate + report JSON)."""
    from app.services.evaluation import evaluate
    from app.services.missions import parse_mission
    from app.services.vehicles import builtin_vehicle

    vehicle = builtin_vehicle("paper-hexarotor")
    raw = MISSION.read_bytes()
    mission = parse_mission(raw, filename=MISSION.name)
    evaluate(mission, vehicle, soc0=1.0)  # warm caches
    core, whole = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        evaluate(mission, vehicle, soc0=1.0)
        core.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        evaluate(parse_mission(raw, filename=MISSION.name), vehicle, soc0=1.0).to_json()
        whole.append(time.perf_counter() - t0)
    return statistics.median(core), statistics.median(whole)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=600)
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--database-url", default=None, help="default: a fresh SQLite file")
    parser.add_argument("--repeat", type=int, default=50, help="in-process repetitions")
    parser.add_argument("--mixed", action="store_true", help="the mixed load (api_mixed.py)")
    parser.add_argument("--engines", default="sqlite,postgresql", help="with --mixed")
    parser.add_argument("--duration-s", type=float, default=60.0, help="with --mixed")
    args = parser.parse_args()
    if args.mixed:
        mixed(args)
        return

    with tempfile.TemporaryDirectory(prefix="flightmargin-bench-") as tmp:
        url = args.database_url or f"sqlite:///{tmp}/bench.db"
        port = free_port()
        log = Path(tmp) / "server.log"
        server = start_server(url, port, log)
        base = f"http://127.0.0.1:{port}"
        try:
            with httpx.Client(base_url=base, timeout=60) as c:
                vehicle = next(
                    v for v in c.get("/api/vehicles").json() if v["name"] == "paper-hexarotor"
                )
                mission = c.post(
                    "/api/missions", files={"file": (MISSION.name, MISSION.read_bytes())}
                )
                mission.raise_for_status()
                path = f"/api/missions/{mission.json()['id']}/evaluations"
                body = {"vehicle_id": vehicle["id"], "soc0": 1.0}
                first = c.post(path, json=body)
                first.raise_for_status()
                n_waypoints = len(first.json()["waypoints"])
                for _ in range(10):  # warm-up
                    c.post(path, json=body).raise_for_status()

            latencies: list[float] = []
            errors: list[str] = []
            lock = threading.Lock()
            remaining = [args.requests]

            def client_loop() -> None:
                with httpx.Client(base_url=base, timeout=120) as c:
                    while True:
                        with lock:
                            if remaining[0] <= 0:
                                return
                            remaining[0] -= 1
                        t0 = time.perf_counter()
                        r = c.post(path, json=body)
                        dt = time.perf_counter() - t0
                        with lock:
                            if r.status_code == 201:
                                latencies.append(dt)
                            else:
                                errors.append(f"{r.status_code} {r.text[:100]}")

            threads = [threading.Thread(target=client_loop) for _ in range(args.clients)]
            started = time.perf_counter()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            wall = time.perf_counter() - started
        finally:
            server.terminate()
            server.wait(timeout=30)
            server_log = log.read_text(errors="replace")

    core_s, whole_s = in_process_times(args.repeat)
    rps = len(latencies) / wall
    p50, p99 = percentile(latencies, 50), percentile(latencies, 99)
    engine = url.split(":", 1)[0]
    print(f"mission: {MISSION.name} ({n_waypoints} legs), vehicle paper-hexarotor, soc0 1.0")
    print(f"server: flightmargin serve (uvicorn, 1 process), {engine}, loopback")
    print(
        f"load: {args.clients} concurrent clients, {args.requests} requests, {os.cpu_count()} CPUs"
    )
    print(f"  throughput            {rps:8.1f} requests/s  ({len(errors)} errors)")
    print(f"  latency p50           {p50 * 1e3:8.1f} ms")
    print(f"  latency p99           {p99 * 1e3:8.1f} ms")
    print(
        f"  service time / req    {wall / max(len(latencies), 1) * 1e3:8.1f} ms  (wall / requests)"
    )
    print("in process (this process, one thread):")
    print(f"  evaluate()            {core_s * 1e3:8.1f} ms  (mission parsed once)")
    print(f"  parse+evaluate+JSON   {whole_s * 1e3:8.1f} ms  (what the endpoint computes)")
    print("ratios:")
    print(f"  service time / evaluate()          {wall / max(len(latencies), 1) / core_s:6.2f} x")
    print(f"  service time / parse+evaluate+JSON {wall / max(len(latencies), 1) / whole_s:6.2f} x")
    print(
        f"  p50 latency / evaluate()           {p50 / core_s:6.2f} x  (clients queue for the CPUs)"
    )
    if errors:
        print("first errors:", *errors[:3], sep="\n  ")
        print("server log (end):", server_log[-3000:], sep="\n")


def mixed(args: argparse.Namespace) -> None:
    sys.path.insert(0, str(ROOT))
    from bench.api_mixed import run
    from tests.servers import start_postgres

    failed = False
    for engine in args.engines.split(","):
        with tempfile.TemporaryDirectory(prefix="flightmargin-bench-") as tmp:
            pg = None
            if engine == "sqlite":
                url = f"sqlite:///{tmp}/bench.db"
            elif engine == "postgresql":
                pg = start_postgres()
                url = pg.create_database("bench")
            else:
                raise SystemExit(f"--engines: {engine!r} is neither sqlite nor postgresql")
            try:
                out = run(url, duration_s=args.duration_s, start_server=start_server,
                          free_port=free_port)  # fmt: skip
            finally:
                if pg is not None:
                    pg.stop()
        failed |= out["failures"] > 0 or out["untrue_jobs"] > 0
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
