"""``make demo``: the server, the dashboard and two simulated vehicles, on SQLite.

One vehicle flies QGroundControl's sample mission on a full pack and lands with a margin; the
other flies the 42-waypoint validation mission on a pack at 60 % that loses 15 % rotor
efficiency two minutes in: it is NO-GO (red) from its first estimates, since 60 % is not
enough for that mission (the simulated pack reaches its cut-off about 225 s in).
Ctrl-C stops everything this script started.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
FLIGHTMARGIN = str(BIN / "flightmargin")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def api(base: str, method: str, path: str, body: Any = None) -> Any:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(base + path, data=data, method=method)
    req.add_header("Content-Type", "application/json")
    token = os.environ.get("FLIGHTMARGIN_API_TOKEN")
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=30) as resp:
            return json.loads(resp.read() or b"null")
    except urllib.error.HTTPError as exc:
        raise SystemExit(
            f"demo: {method} {path} failed: {exc.code} {exc.read().decode()}"
        ) from None


def wait_healthy(base: str, server: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise SystemExit(f"demo: the server exited with status {server.returncode}")
        try:
            with urllib.request.urlopen(base + "/api/health", timeout=2) as resp:
                if resp.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.3)
    raise SystemExit(f"demo: the server did not answer {base}/api/health in {timeout_s:.0f} s")


def main() -> int:
    host = os.environ.get("FLIGHTMARGIN_HOST", "127.0.0.1")
    port = int(os.environ.get("FLIGHTMARGIN_PORT", "8000"))
    speedup = os.environ.get("FLIGHTMARGIN_DEMO_SPEEDUP", "2")
    data_dir = Path(os.environ.get("FLIGHTMARGIN_DATA_DIR", ROOT / "data"))
    data_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.setdefault("DATABASE_URL", f"sqlite:///{data_dir / 'flightmargin.sqlite'}")
    env["FLIGHTMARGIN_DATA_DIR"] = str(data_dir)
    base = f"http://{host}:{port}"

    children: list[subprocess.Popen[bytes]] = []

    def stop(*_: object) -> None:
        for child in reversed(children):
            if child.poll() is None:
                child.terminate()
        for child in children:
            try:
                child.wait(10)
            except subprocess.TimeoutExpired:
                child.kill()

    signal.signal(signal.SIGTERM, lambda *_: (stop(), sys.exit(0)))
    try:
        subprocess.run([FLIGHTMARGIN, "db", "upgrade"], env=env, check=True, cwd=ROOT)
        server = subprocess.Popen(
            [FLIGHTMARGIN, "serve", "--host", host, "--port", str(port)], env=env, cwd=ROOT
        )
        children.append(server)
        wait_healthy(base, server)

        vehicles = {v["name"]: v for v in api(base, "GET", "/api/vehicles")}
        hexa = vehicles["paper-hexarotor"]
        second_name = "paper-hexarotor-2"
        if second_name not in vehicles:
            composed = api(
                base,
                "POST",
                "/api/vehicles/compose",
                {"name": second_name, "base_vehicle_id": hexa["id"]},
            )
            vehicles[second_name] = composed["vehicle"]
        second = vehicles[second_name]

        flights = [
            (
                hexa,
                [
                    str(ROOT / "tests/data/missions/MAVSDK__qgroundcontrol_sample.plan"),
                    "--sysid",
                    "1",
                ],
            ),
            (
                second,
                [
                    "validation",
                    "--sysid",
                    "2",
                    "--soc0",
                    "0.6",
                    "--fault",
                    "rotor-efficiency=0.85@120",
                ],
            ),
        ]
        for vehicle, sim_args in flights:
            udp = free_udp_port()
            api(
                base,
                "POST",
                f"/api/vehicles/{vehicle['id']}/connect",
                {"url": f"udpin://127.0.0.1:{udp}"},
            )
            children.append(
                subprocess.Popen(
                    [
                        FLIGHTMARGIN,
                        "sim",
                        *sim_args,
                        "--url",
                        f"udpout:127.0.0.1:{udp}",
                        "--speedup",
                        speedup,
                    ],
                    env=env,
                    cwd=ROOT,
                    stdout=subprocess.DEVNULL,
                )
            )
        print(
            f"\nFlightMargin is running: open {base}/ for the dashboard "
            f"(API docs at {base}/docs). Ctrl-C stops the server and both vehicles.\n",
            flush=True,
        )
        while server.poll() is None:
            time.sleep(0.5)
        return server.returncode or 0
    except KeyboardInterrupt:
        return 0
    finally:
        stop()


if __name__ == "__main__":
    sys.exit(main())
