"""Real processes for the live tests: the server (uvicorn) and the simulator (``flightmargin sim``).

Both run on 127.0.0.1 on free ports and are killed by pid when the test ends.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import websockets

from tests.servers import free_port as free_tcp_port

ROOT = Path(__file__).resolve().parents[2]


class ServerProcess:
    """``flightmargin serve`` (uvicorn) with the given environment."""

    def __init__(self, env: dict[str, str], log_path: Path) -> None:
        self.port = free_tcp_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.ws_base = f"ws://127.0.0.1:{self.port}"
        self.log_path = log_path
        full_env = {**os.environ, **env, "PYTHONUNBUFFERED": "1"}
        self._log = open(log_path, "wb")  # closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app", "serve", "--host", "127.0.0.1",
             "--port", str(self.port), "--log-level", "warning"],
            cwd=ROOT, env=full_env, stdout=self._log, stderr=subprocess.STDOUT,
        )  # fmt: skip

    def wait_ready(self, timeout_s: float = 60.0) -> ServerProcess:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise AssertionError(f"the server exited ({self.proc.returncode}): {self.log()}")
            try:
                if httpx.get(self.base + "/api/health", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise AssertionError(f"the server was not ready within {timeout_s:g} s: {self.log()}")

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-3000:]

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.base, timeout=30)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._log.close()


class SimProcess:
    """``flightmargin sim MISSION --url udpout:127.0.0.1:PORT`` flying faster than real time."""

    def __init__(
        self, port: int, *, speedup: float, seed: int = 1, extra: tuple[str, ...] = (),
        log_csv: Path | None = None, mission: str = "validation", sysid: int = 1,
    ) -> None:  # fmt: skip
        cmd = [sys.executable, "-m", "app", "sim", mission, "--url",
               f"udpout:127.0.0.1:{port}", "--speedup", str(speedup), "--seed", str(seed),
               "--sysid", str(sysid), *extra]  # fmt: skip
        if log_csv is not None:
            cmd += ["--log", str(log_csv)]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)

    def wait(self, timeout_s: float) -> str:
        out, _ = self.proc.communicate(timeout=timeout_s)
        return out.decode(errors="replace")


def builtin_vehicle_id(client: httpx.Client) -> int:
    rows = client.get("/api/vehicles").json()
    return int(next(r["id"] for r in rows if r["name"] == "paper-hexarotor"))


def loads(frame: str) -> dict:
    return json.loads(frame)


async def collect(url: str, until, timeout_s: float, what: str) -> list[dict]:
    """JSON frames from the WebSocket ``url`` until ``until(messages)`` is true."""
    out: list[dict] = []
    async with websockets.connect(url, open_timeout=10) as ws:
        end = time.monotonic() + timeout_s
        while not until(out):
            left = end - time.monotonic()
            if left <= 0:
                last = out[-1] if out else None
                raise AssertionError(
                    f"timed out after {timeout_s:g} s waiting for {what}; last {last}"
                )
            try:
                frame = await asyncio.wait_for(ws.recv(), left)
            except TimeoutError:
                continue
            out.append(json.loads(frame))
    return out
