"""A mixed load on one ``flightmargin serve``: does the server stay up for everyone?

What an operator's server meets on a busy day, all at once, for ``duration_s``:

* 20 readers of lists and live state (``GET /api/health``, ``/api/vehicles/{id}/live``,
  ``/api/live``, ``/api/evaluations``, ``/api/missions``, ``/api/flights``, ``/api/jobs``),
  with the viewer token;
* 5 writers, each uploading a 100-waypoint mission and evaluating it, over and over;
* a flood of 50 battery-fit jobs from 10 clients at once (the queue is bounded: 429 beyond
  it is an answer, not a failure);
* one 60 MB mission upload (100,000 waypoints);
* one simulated vehicle flying the validation mission over real MAVLink, monitored live.

It prints p50 / p99 / max latency per route, the 5xx count, /api/health during the 60 MB
upload, the server's peak memory (its process and the job workers it started), and the end
state of every accepted job. Aims (issue 19): p99 < 100 ms for health and live reads
throughout, no 5xx, every job in a true end state (succeeded, or failed with a reason; none
left queued or running).

Run through ``bench/bench_api.py --mixed [--engines sqlite,postgresql]``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "tests" / "data" / "missions" / "qgroundcontrol__100Waypoints.waypoints.txt"
HPPC = ROOT / "tests" / "data" / "battery" / "ornl-cell-hppc-25c.csv"
TOKEN = "bench-operator-token"
VIEWER = "bench-viewer-token"
TERMINAL = {"succeeded", "failed", "cancelled"}


@dataclass
class Log:
    """Every request: (route, status, seconds, start time since the load began)."""

    t0: float = field(default_factory=time.perf_counter)
    rows: list[tuple[str, int, float, float]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def call(self, route: str, fn, *args, **kwargs) -> httpx.Response | None:
        start = time.perf_counter()
        try:
            r = fn(*args, **kwargs)
            status = r.status_code
        except httpx.HTTPError:
            r, status = None, 0  # no answer at all (a timeout counts as a failure)
        with self.lock:
            self.rows.append((route, status, time.perf_counter() - start, start - self.t0))
        return r


def big_plan(path: Path, n_items: int = 100_000) -> int:
    """A QGroundControl plan of ``n_items`` waypoints, indented as QGC writes it."""
    items = []
    for k in range(n_items):
        lat = 47.3977 + 0.0005 * ((k // 100) % 20)
        lon = 8.5456 + 0.0005 * (k % 100)
        items.append({
            "AMSLAltAboveTerrain": None, "Altitude": 30, "AltitudeMode": 1, "autoContinue": True,
            "command": 16, "doJumpId": k + 1, "frame": 3,
            "params": [0, 0, 0, None, lat, lon, 30], "type": "SimpleItem",
        })  # fmt: skip
    plan = {
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "cruiseSpeed": 15, "firmwareType": 12, "hoverSpeed": 5, "vehicleType": 2,
            "plannedHomePosition": [47.3977, 8.5456, 488], "version": 2, "items": items,
        },
    }  # fmt: skip
    path.write_text(json.dumps(plan, indent=4))
    return path.stat().st_size


def tree_rss_bytes(pid: int) -> int:
    """Resident memory of ``pid`` and all its descendants (Linux /proc)."""
    children: dict[int, list[int]] = defaultdict(list)
    rss: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                parts = f.read().rsplit(")", 1)[1].split()
            children[int(parts[1])].append(int(entry))
            rss[int(entry)] = int(parts[21]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, IndexError, ValueError):
            continue
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        total += rss.get(p, 0)
        todo.extend(children.get(p, ()))
    return total


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))]


def run(database_url: str, *, duration_s: float, start_server, free_port) -> dict:
    """One mixed load against a fresh server on ``database_url``; prints and returns figures."""
    env_extra = {"FLIGHTMARGIN_API_TOKEN": TOKEN, "FLIGHTMARGIN_VIEWER_TOKEN": VIEWER}
    tmp = Path(tempfile.mkdtemp(prefix="flightmargin-mixed-"))
    port = free_port()
    server = start_server(database_url, port, tmp / "server.log", env_extra=env_extra)
    base = f"http://127.0.0.1:{port}"
    write = {"Authorization": f"Bearer {TOKEN}"}
    read = {"Authorization": f"Bearer {VIEWER}"}
    big = tmp / "big.plan"
    big_bytes = big_plan(big)
    sim = None
    log = Log()
    stop = threading.Event()
    peak = [0]
    try:
        with httpx.Client(base_url=base, timeout=120, headers=write) as c:
            vid = next(v["id"] for v in c.get("/api/vehicles").json() if v["builtin"])
            up = c.post("/api/missions", files={"file": (SMALL.name, SMALL.read_bytes())})
            up.raise_for_status()
            mission_id = up.json()["id"]
            c.post(
                f"/api/missions/{mission_id}/evaluations", json={"vehicle_id": vid, "soc0": 1.0}
            ).raise_for_status()
            sim_port = free_port()
            sim = subprocess.Popen(
                [sys.executable, "-m", "app", "sim", "validation", "--url",
                 f"udpout://127.0.0.1:{sim_port}", "--speedup", "1",
                 "--max-wall-s", str(duration_s + 120)],
                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=(tmp / "sim.log").open("wb"),
            )  # fmt: skip
            c.post(
                f"/api/vehicles/{vid}/connect", json={"url": f"udpin://127.0.0.1:{sim_port}"}
            ).raise_for_status()
            deadline = time.monotonic() + 90
            while time.monotonic() < deadline:
                live = c.get(f"/api/vehicles/{vid}/live")
                if live.status_code == 200 and (live.json() or {}).get("sample_index") is not None:
                    break
                time.sleep(0.5)
            else:
                raise SystemExit("the simulated vehicle sent no estimate within 90 s")

        reads = [
            ("GET /api/health", "/api/health"),
            ("GET /api/vehicles/{id}/live", f"/api/vehicles/{vid}/live"),
            ("GET /api/live", "/api/live"),
            ("GET /api/evaluations", "/api/evaluations?limit=50"),
            ("GET /api/missions", "/api/missions?limit=50"),
            ("GET /api/flights", "/api/flights?limit=20"),
            ("GET /api/jobs", "/api/jobs?limit=50"),
        ]

        def reader(k: int) -> None:
            with httpx.Client(base_url=base, timeout=60, headers=read) as c:
                i = k
                while not stop.is_set():
                    route, path = reads[i % len(reads)]
                    log.call(route, c.get, path)
                    i += 1

        def writer() -> None:
            data = SMALL.read_bytes()
            with httpx.Client(base_url=base, timeout=120, headers=write) as c:
                while not stop.is_set():
                    r = log.call("POST /api/missions", c.post, "/api/missions",
                                 files={"file": (SMALL.name, data)})  # fmt: skip
                    if r is None or r.status_code != 201:
                        continue
                    log.call("POST /api/missions/{id}/evaluations", c.post,
                             f"/api/missions/{r.json()['id']}/evaluations",
                             json={"vehicle_id": vid, "soc0": 0.9})  # fmt: skip

        jobs: list[str] = []
        flood_status: dict[int, int] = defaultdict(int)

        def flood(n: int) -> None:
            data = HPPC.read_bytes()
            with httpx.Client(base_url=base, timeout=120, headers=write) as c:
                for _ in range(n):
                    r = log.call("POST /api/batteries/fit", c.post, "/api/batteries/fit",
                                 files={"file": (HPPC.name, data)},
                                 data={"rules": "3", "name": "bench fit"})  # fmt: skip
                    status = 0 if r is None else r.status_code
                    with log.lock:
                        flood_status[status] += 1
                        if status == 202:
                            jobs.append(r.json()["id"])

        upload: dict[str, float] = {}

        def big_upload() -> None:
            with httpx.Client(base_url=base, timeout=600, headers=write) as c:
                upload["start"] = time.perf_counter() - log.t0
                r = log.call("POST /api/missions (60 MB)", c.post, "/api/missions",
                             files={"file": (big.name, big.read_bytes())})  # fmt: skip
                upload["end"] = time.perf_counter() - log.t0
                upload["status"] = 0 if r is None else r.status_code

        def memory() -> None:
            while not stop.is_set():
                peak[0] = max(peak[0], tree_rss_bytes(server.pid))
                time.sleep(0.25)

        threads = [threading.Thread(target=reader, args=(k,)) for k in range(20)]
        threads += [threading.Thread(target=writer) for _ in range(5)]
        threads.append(threading.Thread(target=memory))
        log.t0 = time.perf_counter()
        for t in threads:
            t.start()
        time.sleep(min(5.0, duration_s / 10))
        flooders = [threading.Thread(target=flood, args=(5,)) for _ in range(10)]
        for t in flooders:
            t.start()
        time.sleep(min(5.0, duration_s / 10))
        uploader = threading.Thread(target=big_upload)
        uploader.start()
        remaining = duration_s - (time.perf_counter() - log.t0)
        time.sleep(max(0.0, remaining))
        for t in flooders:
            t.join()
        uploader.join()
        stop.set()
        for t in threads:
            t.join()
        load_s = time.perf_counter() - log.t0

        # Every accepted job must come to a true end.
        ends: dict[str, str] = {}
        with httpx.Client(base_url=base, timeout=60, headers=read) as c:
            deadline = time.monotonic() + 600
            while time.monotonic() < deadline and len(ends) < len(jobs):
                for j in jobs:
                    if j in ends:
                        continue
                    r = c.get(f"/api/jobs/{j}")
                    if r.status_code == 200 and r.json()["state"] in TERMINAL:
                        job = r.json()
                        ok = job["state"] == "succeeded" or bool(job.get("error"))
                        ends[j] = job["state"] if ok else f"{job['state']} without a reason"
                time.sleep(1.0)
            for j in jobs:
                ends.setdefault(j, "still " + c.get(f"/api/jobs/{j}").json()["state"])
    finally:
        stop.set()
        if sim is not None:
            sim.terminate()
            sim.wait(timeout=30)
        server.terminate()
        server.wait(timeout=60)

    by_route: dict[str, list[tuple[int, float, float]]] = defaultdict(list)
    for route, status, dt, t in log.rows:
        by_route[route].append((status, dt, t))
    engine = database_url.split(":", 1)[0].split("+")[0]
    print(f"\n== mixed load on {engine}: {load_s:.0f} s, {os.cpu_count()} CPUs, "
          f"token auth on ==")  # fmt: skip
    print(f"{'route':40s} {'n':>6s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s} {'5xx':>5s} "
          f"{'none':>5s}  other statuses")  # fmt: skip
    out: dict = {"engine": engine, "routes": {}}
    for route in sorted(by_route):
        rows = by_route[route]
        ms = [dt * 1e3 for _, dt, _ in rows]
        n5xx = sum(1 for s, _, _ in rows if s >= 500)
        none = sum(1 for s, _, _ in rows if s == 0)
        other = defaultdict(int)
        for s, _, _ in rows:
            if s and not 200 <= s < 300:
                other[s] += 1
        print(f"{route:40s} {len(rows):6d} {statistics.median(ms):8.1f} {pct(ms, 99):8.1f} "
              f"{max(ms):8.1f} {n5xx:5d} {none:5d}  {dict(other) or ''}")  # fmt: skip
        out["routes"][route] = {"n": len(rows), "p99_ms": pct(ms, 99), "5xx": n5xx, "none": none}
    during = [dt * 1e3 for s, dt, t in by_route["GET /api/health"]
              if upload and upload["start"] <= t <= upload["end"]]  # fmt: skip
    print(f"60 MB upload: {big_bytes / 1e6:.1f} MB, status {upload.get('status')}, "
          f"{upload.get('end', 0) - upload.get('start', 0):.1f} s; /api/health meanwhile: "
          f"{len(during)} requests, p99 {pct(during, 99):.1f} ms, max "
          f"{max(during, default=float('nan')):.1f} ms")  # fmt: skip
    print(f"job flood: 50 submissions -> {dict(flood_status)}; accepted jobs end as "
          f"{dict(sorted(_count(ends.values()).items()))}")  # fmt: skip
    print(f"server peak memory (process + job workers): {peak[0] / 2**20:.0f} MiB")
    health = out["routes"].get("GET /api/health", {}).get("p99_ms", float("inf"))
    live = out["routes"].get("GET /api/vehicles/{id}/live", {}).get("p99_ms", float("inf"))
    n5xx = sum(r["5xx"] + r["none"] for r in out["routes"].values())
    untrue = [s for s in ends.values() if s not in ("succeeded", "failed", "cancelled")]
    print(
        f"aims: health p99 {health:.1f} ms (< 100: {'met' if health < 100 else 'NOT met'}), "
        f"live p99 {live:.1f} ms (< 100: {'met' if live < 100 else 'NOT met'}), "
        f"5xx or no answer {n5xx} ({'met' if n5xx == 0 else 'NOT met'}), jobs in a true end "
        f"state {len(ends) - len(untrue)}/{len(ends)} ({'met' if not untrue else 'NOT met'})"
    )
    out.update(health_p99_ms=health, live_p99_ms=live, failures=n5xx, untrue_jobs=len(untrue),
               peak_mib=peak[0] / 2**20, upload=upload)  # fmt: skip
    return out


def _count(values) -> dict[str, int]:
    out: dict[str, int] = defaultdict(int)
    for v in values:
        out[v] += 1
    return out
