"""Remote commands: broker-enforced authorisation, correlation ids, error replies."""

from __future__ import annotations

import asyncio
import json
import threading
from dataclasses import dataclass

import aiomqtt
import paho.mqtt.client as paho
from paho.mqtt.enums import CallbackAPIVersion

from edge.mqtt.messages import CommandKind, CommandReply, RigCommand, RigState
from edge.mqtt.publisher import FleetPublisher
from edge.mqtt.schema_check import SchemaName, validate_payload


@dataclass
class PahoOutcome:
    connack: str
    puback: str | None


def paho_publish_v5(broker, user: str | None, password: str | None, topic: str) -> PahoOutcome:
    """Publish one QoS 1 command with MQTT 5, so the broker's verdict is in the PUBACK."""
    client = paho.Client(CallbackAPIVersion.VERSION2, protocol=paho.MQTTv5)
    if user is not None:
        client.username_pw_set(user, password)
    connected, acked = threading.Event(), threading.Event()
    outcome = PahoOutcome(connack="none", puback=None)

    def on_connect(c, userdata, flags, reason, props) -> None:
        outcome.connack = str(reason)
        connected.set()

    def on_publish(c, userdata, mid, reason, props) -> None:
        outcome.puback = str(reason)
        acked.set()

    client.on_connect, client.on_publish = on_connect, on_publish
    client.connect(broker.host, broker.port, keepalive=5)
    client.loop_start()
    try:
        assert connected.wait(5)
        if outcome.connack == "Success":
            payload = json.dumps({"correlation_id": f"evil-{user}", "command": "abort"})
            client.publish(topic, payload, qos=1)
            assert acked.wait(5)
    finally:
        client.disconnect()
        client.loop_stop()
    return outcome


async def replies_for(got, topic: str, cid: str | None) -> list[CommandReply]:
    return [
        CommandReply.model_validate_json(p)
        for p in got.payloads(topic)
        if json.loads(p)["correlation_id"] == cid
    ]


async def test_only_the_operator_can_command_and_is_answered_by_correlation_id(
    broker, broker_users, rig_config, subscriber
) -> None:
    cfg = rig_config()
    async with FleetPublisher(cfg, software_version="0.1.0") as pub:
        await pub.wait_drained(5)
        cmd_topic, reply_topic = pub.topics.cmd, pub.topics.cmd_reply
        received: list[RigCommand] = []

        async def handler() -> None:  # what the edge would run
            async for cmd in pub.commands():
                received.append(cmd)
                pub.reply(cmd, ok=True, detail=f"{cmd.command.value} done")

        task = asyncio.create_task(handler())
        async with subscriber("operator", [reply_topic]) as got:
            # The dashboard is authenticated but read-only: the broker refuses the
            # publish (MQTT 5 PUBACK "Not authorized") and does not forward it.
            dash = await asyncio.to_thread(
                paho_publish_v5, broker, "dashboard", broker_users["dashboard"], cmd_topic
            )
            assert (dash.connack, dash.puback) == ("Success", "Not authorized")
            # Another rig may not command this one either.
            other = "rig12"
            assert other != cfg.rig
            peer = await asyncio.to_thread(
                paho_publish_v5, broker, other, broker_users[other], cmd_topic
            )
            assert peer.puback == "Not authorized"
            # An anonymous client is not even let in.
            anon = await asyncio.to_thread(paho_publish_v5, broker, None, None, cmd_topic)
            assert anon.connack == "Not authorized" and anon.puback is None
            wrong_pw = await asyncio.to_thread(
                paho_publish_v5, broker, "operator", "guess", cmd_topic
            )
            assert wrong_pw.connack in ("Not authorized", "Bad user name or password")

            async with aiomqtt.Client(
                broker.host, broker.port, username="operator", password=broker_users["operator"]
            ) as op:
                cmd = RigCommand(correlation_id="op-7f3a", command=CommandKind.PAUSE)
                await op.publish(cmd_topic, cmd.to_json(), qos=1)
                await got.wait_for(lambda r: len(r.on(reply_topic)) >= 1)

            replies = [CommandReply.model_validate_json(p) for p in got.payloads(reply_topic)]
            for p in got.payloads(reply_topic):
                validate_payload(SchemaName.CMD_REPLY, p)
        task.cancel()
        # Only the operator's command reached the handler; the refused ones never did.
        assert [c.correlation_id for c in received] == ["op-7f3a"]
        assert pub.stats.commands_received == 1
        assert [(r.correlation_id, r.ok, r.detail) for r in replies] == [
            ("op-7f3a", True, "pause done")
        ]


async def test_malformed_duplicate_and_status_commands(
    broker, broker_users, rig_config, subscriber
) -> None:
    cfg = rig_config()
    async with FleetPublisher(cfg, software_version="0.1.0") as pub:
        pub.update_state(state=RigState.SCANNING, tile_index=2, tiles_total=4)
        await pub.wait_drained(5)
        cmd_topic, reply_topic = pub.topics.cmd, pub.topics.cmd_reply
        async with (
            subscriber("operator", [reply_topic]) as got,
            aiomqtt.Client(
                broker.host, broker.port, username="operator", password=broker_users["operator"]
            ) as op,
        ):
            await op.publish(cmd_topic, b"{not json", qos=1)
            await op.publish(cmd_topic, b'{"correlation_id":"c-1","command":"explode"}', qos=1)
            status = RigCommand(correlation_id="c-2", command=CommandKind.STATUS)
            await op.publish(cmd_topic, status.to_json(), qos=1)
            abort = RigCommand(correlation_id="c-3", command=CommandKind.ABORT)
            await op.publish(cmd_topic, abort.to_json(), qos=1)
            # A re-delivery while the first is pending is ignored (one reply per id)...
            await op.publish(cmd_topic, abort.to_json(), qos=1)

            first = await asyncio.wait_for(anext(pub.commands()), 5)
            assert first == abort
            pub.reply(first, ok=False, detail="already finishing tile 2")
            await got.wait_for(lambda r: len(r.on(reply_topic)) >= 4)
            # ...and one after the reply is answered again from the reply log.
            await op.publish(cmd_topic, abort.to_json(), qos=1)
            await got.wait_for(lambda r: len(r.on(reply_topic)) >= 5)

            for p in got.payloads(reply_topic):
                validate_payload(SchemaName.CMD_REPLY, p)
            (garbage,) = await replies_for(got, reply_topic, None)
            assert not garbage.ok and "not JSON" in garbage.detail
            (unknown,) = await replies_for(got, reply_topic, "c-1")
            assert not unknown.ok and "command" in unknown.detail
            (snap,) = await replies_for(got, reply_topic, "c-2")
            assert snap.ok and snap.status is not None and snap.status.tile_index == 2
            # The duplicates did not reach the handler again; the late one got the
            # same answer.
            aborts = await replies_for(got, reply_topic, "c-3")
            assert aborts == [aborts[0], aborts[0]] and not aborts[0].ok
        assert pub._commands.empty()
        assert pub.stats.malformed_commands == 2
