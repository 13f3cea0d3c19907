"""The hub: bounded per-client queues (oldest dropped), and Redis pub/sub between hubs."""

from __future__ import annotations

import asyncio
import json

from app.live.hub import Hub


def _msg(vid: str, seq: int) -> dict:
    return {"type": "estimate", "vehicle_id": vid, "seq": seq, "soc_ekf": 0.5}


def test_a_client_that_never_reads_loses_its_oldest_updates_and_slows_nobody():
    async def main():
        hub = Hub(client_queue=8)
        stuck = hub.subscribe(None)
        fast = hub.subscribe("1")
        other = hub.subscribe("2")
        got: list[int] = []

        async def read_fast():
            while len(got) < 1000:
                got.append(json.loads(await fast.get())["seq"])

        reader = asyncio.create_task(read_fast())
        for k in range(1000):
            hub.publish(_msg("1", k))  # never awaits, whatever the clients do
            if k % 4 == 0:
                await asyncio.sleep(0)
        await asyncio.wait_for(reader, 5)
        return hub, stuck, got, other

    hub, stuck, got, other = asyncio.run(main())
    assert got == list(range(1000))  # the reading client got every update, in order
    assert stuck.dropped == 1000 - 8 and len(stuck._queue) == 8
    assert [json.loads(t)["seq"] for t in stuck._queue] == list(range(992, 1000))  # the newest
    assert len(other._queue) == 0  # another vehicle's client is not bothered
    assert hub.latest["1"]["seq"] == 999


def test_two_hubs_share_estimates_over_redis(redis_server):
    async def main():
        a, b = Hub(redis_url=redis_server.url), Hub(redis_url=redis_server.url)
        await a.start()
        await b.start()
        try:
            sub_b = b.subscribe("7")
            sub_a = a.subscribe(None)
            await asyncio.sleep(0.2)  # both subscribed on Redis
            a.publish(_msg("7", 1))
            got = json.loads(await asyncio.wait_for(sub_b.get(), 5))
            own = json.loads(await asyncio.wait_for(sub_a.get(), 5))
            await asyncio.sleep(0.2)
            # a hub does not deliver its own messages twice
            assert len(sub_a._queue) == 0
            latest_b = await b.get_latest("7")
            c = Hub(redis_url=redis_server.url)  # a process started later: from the kept copy
            await c.start()
            try:
                latest_c = await c.get_latest("7")
                fleet_c = await c.all_latest()
            finally:
                await c.stop()
            return got, own, latest_b, latest_c, fleet_c
        finally:
            await a.stop()
            await b.stop()

    got, own, latest_b, latest_c, fleet_c = asyncio.run(main())
    assert got["seq"] == own["seq"] == 1
    assert latest_b == latest_c == got
    assert fleet_c["7"]["seq"] == 1
