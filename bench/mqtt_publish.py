"""Benchmark of the fleet publisher against a local mosquitto it starts itself.

1. Caller cost per status update: µs of the scan's time spent in
   ``FleetPublisher.update_state`` / ``event`` (validate, serialise, queue), against a
   bare ``json.dumps`` of the same snapshot.
2. End-to-end latency rig → subscriber over the broker (median, p99 over N messages),
   against a raw aiomqtt publish → receive round trip measured the same way.
3. Burst: 10 000 updates in one go; time until the broker has the final snapshot.

Run: ``.venv/bin/python bench/mqtt_publish.py [--messages 2000]``
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import aiomqtt

from edge.mqtt.config import MqttConfig
from edge.mqtt.local_broker import LocalMosquitto
from edge.mqtt.messages import EventKind, LightDose, RigState, utc_now
from edge.mqtt.publisher import FleetPublisher

REPO = Path(__file__).resolve().parents[1]
USERS = {"rig1": "rig1-pw", "rig2": "rig2-pw", "dashboard": "dash-pw"}


def per_call_us(fn: Callable[[int], object], n: int) -> float:
    """Best of 5 runs of ``n`` calls, µs per call."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


async def latency_run(
    broker: LocalMosquitto, topic: str, send: Callable[[int], object], n: int, gap_s: float
) -> list[float]:
    """Send ``n`` stamped messages ``gap_s`` apart; latency in µs as the subscriber saw it."""
    latencies: list[float] = []
    done = asyncio.Event()
    async with aiomqtt.Client(
        broker.host, broker.port, username="dashboard", password=USERS["dashboard"]
    ) as sub:
        await sub.subscribe(topic, qos=1)

        async def receive() -> None:
            async for message in sub.messages:
                now = time.perf_counter_ns()
                assert isinstance(message.payload, bytes)
                sent = json.loads(message.payload)["data"]["t_ns"]
                latencies.append((now - sent) / 1e3)
                if len(latencies) == n:
                    done.set()
                    return

        receiver = asyncio.create_task(receive())
        await asyncio.sleep(0.2)
        for i in range(n):
            result = send(i)
            if asyncio.iscoroutine(result):
                await result
            await asyncio.sleep(gap_s)
        await asyncio.wait_for(done.wait(), 30)
        await receiver
    return latencies


async def main(n_messages: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        broker = LocalMosquitto(Path(tmp), users=USERS, acl_file=REPO / "docs/mosquitto/acl")
        broker.start()
        try:
            await run(broker, n_messages)
        finally:
            broker.stop()


async def run(broker: LocalMosquitto, n_messages: int) -> None:
    cfg = MqttConfig(
        host=broker.host,
        port=broker.port,
        username="rig1",
        password=USERS["rig1"],
        site="bench",
        rig="rig1",
        heartbeat_s=60,
        outbox_size=30_000,
    )
    async with FleetPublisher(cfg, software_version="bench") as pub:
        await pub.wait_drained(10)
        pub.update_state(state=RigState.SCANNING, painting="bench", tiles_total=10_000)

        # 1. caller cost (no await inside the loop: the drain task cannot run, so
        # this is purely the caller's time)
        n_calls = 5000
        snapshot = pub.status.model_dump(mode="json")
        baseline = per_call_us(lambda i: json.dumps(snapshot | {"tile_index": i + 1}), n_calls)
        update = per_call_us(
            lambda i: pub.update_state(
                tile_index=i + 1, light_dose=LightDose(lux_hours=i * 1e-3, led_on_s=i)
            ),
            n_calls,
        )
        event = per_call_us(lambda i: pub.event(EventKind.TILE_DONE, tile_index=i + 1), n_calls)
        await pub.wait_drained(60)
        print(f"caller cost per update_state : {update:8.1f} µs")
        print(f"caller cost per event        : {event:8.1f} µs")
        print(f"baseline bare json.dumps     : {baseline:8.1f} µs")
        print(f"ratio update_state / json    : {update / baseline:8.1f} x")

        # 2. end-to-end latency, rig -> broker -> subscriber, same process clock.
        # Rounds alternate ours and raw so that load from other processes hits both.
        gap, rounds = 0.002, 10
        ours: list[float] = []
        base: list[float] = []
        raw_topic = "paintscan/bench/rig2/event"
        async with aiomqtt.Client(
            broker.host, broker.port, username="rig2", password=USERS["rig2"]
        ) as raw:
            for r in range(rounds):
                per_round = -(-n_messages // rounds)
                for which in (0, 1) if r % 2 == 0 else (1, 0):
                    if which == 0:
                        ours += await latency_run(
                            broker,
                            pub.topics.event,
                            lambda i: pub.event(
                                EventKind.TILE_DONE, data={"t_ns": time.perf_counter_ns()}
                            ),
                            per_round,
                            gap,
                        )
                    else:
                        base += await latency_run(
                            broker,
                            raw_topic,
                            lambda i: raw.publish(
                                raw_topic,
                                json.dumps({"data": {"t_ns": time.perf_counter_ns()}}),
                                qos=1,
                            ),
                            per_round,
                            gap,
                        )
        for name, lat in (("FleetPublisher event", ours), ("raw aiomqtt publish", base)):
            print(
                f"latency {name:21s}: median {statistics.median(lat):7.0f} µs,"
                f" p99 {pct(lat, 0.99):7.0f} µs  (n={len(lat)})"
            )
        ratio_median = statistics.median(ours) / statistics.median(base)
        print(f"ratio median ours/raw        : {ratio_median:8.2f} x")
        print(f"ratio p99 ours/raw           : {pct(ours, 0.99) / pct(base, 0.99):8.2f} x")

        # 3. burst: the retained snapshot coalesces while the drain catches up
        published_before = pub.stats.published
        t0 = time.perf_counter()
        for i in range(10_000):
            pub.update_state(tile_index=i + 1)
        t_enqueue = time.perf_counter() - t0
        await pub.wait_drained(60)
        t_drain = time.perf_counter() - t0
        sent = pub.stats.published - published_before
        print(
            f"burst 10000 updates          : queued in {t_enqueue * 1e3:.0f} ms, broker has the"
            f" last after {t_drain * 1e3:.0f} ms; {sent} publishes (retained coalescing)"
        )
        print(f"dropped non-retained         : {pub.dropped}")
        print(f"snapshot at end              : tile {pub.status.tile_index}, {utc_now():%H:%M:%S}Z")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=2000, help="latency samples (>= 1000)")
    asyncio.run(main(parser.parse_args().messages))
