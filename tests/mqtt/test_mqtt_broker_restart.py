"""A broker restart in the middle of a scan loses neither the scan nor the final state."""

from __future__ import annotations

import asyncio
import json

import aiomqtt

from edge.mqtt.config import MqttConfig
from edge.mqtt.messages import CommandReply, EventKind, LightDose, RigState, RigStatus
from edge.mqtt.publisher import FleetPublisher

TILES = 120


async def retained(broker, password: str, topic: str) -> bytes:
    async with aiomqtt.Client(
        broker.host, broker.port, username="dashboard", password=password
    ) as client:
        await client.subscribe(topic, qos=1)
        async with asyncio.timeout(5):
            async for message in client.messages:
                assert message.retain
                assert isinstance(message.payload, bytes)
                return message.payload
    raise AssertionError(f"nothing retained on {topic}")


async def test_broker_restart_mid_scan_keeps_publisher_and_final_state(
    private_broker, broker_users, rig_id
) -> None:
    cfg = MqttConfig(
        host=private_broker.host,
        port=private_broker.port,
        username=rig_id,
        password=broker_users[rig_id],
        site="mauritshuis",
        rig=rig_id,
        keepalive_s=2,
        heartbeat_s=0.5,
        reconnect_min_s=0.05,
        reconnect_max_s=0.4,
    )
    restarted = asyncio.Event()

    async def bounce_broker() -> None:
        await asyncio.sleep(0.3)
        await asyncio.to_thread(private_broker.stop)
        await asyncio.sleep(0.6)  # the scan keeps going while the broker is away
        await asyncio.to_thread(private_broker.start)
        restarted.set()

    async with FleetPublisher(cfg, software_version="0.1.0") as pub:
        await pub.wait_connected(5)
        pub.update_state(state=RigState.SCANNING, painting="View of Delft", tiles_total=TILES)
        bouncer = asyncio.create_task(bounce_broker())
        # The "scan": one status update per tile, never awaiting the broker.
        for tile in range(1, TILES + 1):
            pub.update_state(
                tile_index=tile, light_dose=LightDose(lux_hours=tile * 0.01, led_on_s=tile)
            )
            pub.event(EventKind.TILE_DONE, tile_index=tile)
            await asyncio.sleep(0.012)
        pub.update_state(state=RigState.IDLE)
        pub.event(EventKind.SCAN_FINISHED)
        await bouncer
        assert restarted.is_set()
        await pub.wait_drained(10)

        # The background task survived, reconnected, and the retained snapshot
        # on the restarted (empty, persistence off) broker is the last update.
        assert pub.connected and pub.stats.connects >= 2
        password = broker_users["dashboard"]
        final = RigStatus.model_validate_json(
            await retained(private_broker, password, pub.topics.state)
        )
        assert final == pub.status
        assert final.state is RigState.IDLE and final.tile_index == TILES
        assert final.light_dose.led_on_s == TILES
        # ...and availability was restored to online after the reconnect.
        assert await retained(private_broker, password, pub.topics.availability) == b"online"

        # The command subscription was restored too: an operator still gets answers.
        async with aiomqtt.Client(
            private_broker.host,
            private_broker.port,
            username="operator",
            password=broker_users["operator"],
        ) as op:
            await op.subscribe(pub.topics.cmd_reply, qos=1)
            await op.publish(
                pub.topics.cmd, b'{"correlation_id":"after-restart","command":"status"}', qos=1
            )
            async with asyncio.timeout(5):
                async for message in op.messages:
                    assert isinstance(message.payload, bytes)
                    reply = CommandReply.model_validate_json(message.payload)
                    break
        assert reply.correlation_id == "after-restart" and reply.ok
        assert reply.status == pub.status


async def test_outbox_buffers_while_the_broker_refuses_and_drains_after(
    private_broker, broker_users, rig_id, subscriber
) -> None:
    # The broker is up (so a dashboard can listen) but does not know the rig yet:
    # for the rig this is the same as an unreachable broker.
    without_rig = {u: p for u, p in broker_users.items() if u != rig_id}
    private_broker.set_users(without_rig)
    cfg = MqttConfig(
        host=private_broker.host,
        port=private_broker.port,
        username=rig_id,
        password=broker_users[rig_id],
        site="mauritshuis",
        rig=rig_id,
        outbox_size=50,
        reconnect_min_s=0.05,
        reconnect_max_s=0.2,
    )
    base = f"paintscan/{cfg.site}/{cfg.rig}"
    async with (
        aiomqtt.Client(
            private_broker.host,
            private_broker.port,
            username="dashboard",
            password=broker_users["dashboard"],
        ) as dash,
        FleetPublisher(cfg, software_version="0.1.0") as pub,
    ):
        await dash.subscribe(f"{base}/#", qos=1)
        for tile in range(1, 201):
            pub.update_state(state=RigState.SCANNING, tile_index=tile, tiles_total=200)
            pub.event(EventKind.TILE_DONE, tile_index=tile)
            await asyncio.sleep(0)
        async with asyncio.timeout(5):
            while pub.stats.connect_failures == 0:
                await asyncio.sleep(0.01)
        assert not pub.connected
        # Bounded: 50 events plus one retained snapshot, the 150 oldest events dropped.
        assert pub.queued == 51 and pub.dropped == 150

        private_broker.set_users(broker_users)  # now the rig gets in
        await pub.wait_drained(10)
        tiles: list[int] = []
        state: RigStatus | None = None
        async with asyncio.timeout(5):
            async for message in dash.messages:
                assert isinstance(message.payload, bytes)
                if message.topic.value == f"{base}/event":
                    tiles.append(json.loads(message.payload)["tile_index"])
                elif message.topic.value == f"{base}/state":
                    state = RigStatus.model_validate_json(message.payload)
                if len(tiles) == 50 and state is not None:
                    break
        assert tiles == list(range(151, 201))  # the newest 50, in order
        assert state == pub.status and state.tile_index == 200
