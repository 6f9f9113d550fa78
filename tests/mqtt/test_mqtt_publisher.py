"""FleetPublisher against a real mosquitto: state, events, heartbeat, offline, discovery."""

from __future__ import annotations

import asyncio
import json
from datetime import UTC, datetime, timedelta

import aiomqtt

from edge.mqtt.messages import (
    ErrorInfo,
    EventKind,
    FringeExposureInfo,
    Heartbeat,
    LightDose,
    RigEvent,
    RigState,
    RigStatus,
)
from edge.mqtt.publisher import FleetPublisher
from edge.mqtt.schema_check import SchemaName, validate_payload


async def test_state_and_events_are_published_as_documented(rig_config, subscriber) -> None:
    cfg = rig_config()
    base = f"paintscan/{cfg.site}/{cfg.rig}"
    async with (
        subscriber("dashboard", [f"{base}/#"]) as got,
        FleetPublisher(cfg, software_version="0.1.0", firmware_version="1.2.0") as pub,
    ):
        await pub.wait_connected(5)
        eta = datetime.now(UTC) + timedelta(minutes=42)
        pub.update_state(state=RigState.HOMING, painting="Girl with a Pearl Earring")
        pub.event(EventKind.SCAN_STARTED, data={"tiles": 9})
        pub.update_state(state=RigState.SCANNING, tile_index=1, tiles_total=9, eta=eta)
        pub.event(EventKind.TILE_DONE, tile_index=1, data={"frames": 14})
        error = ErrorInfo(code="E_ALARM", message="Y limit", at=datetime.now(UTC))
        pub.update_state(state=RigState.ALARM, last_error=error)
        pub.event(EventKind.ALARM, tile_index=2, detail="Y limit")
        pub.event(EventKind.FAULT_RECOVERED, tile_index=2)
        metered = FringeExposureInfo(
            tile_id="r00_c01", base_s=0.087, brackets=(8.0,), metered_fraction=0.85,
            metered_share=0.62,
        )  # fmt: skip
        pub.update_state(
            state=RigState.SCANNING,
            tile_index=2,
            light_dose=LightDose(lux_hours=0.5, led_on_s=12.0, projector_on_s=30.0),
            fringe_exposure=metered,
        )
        await got.wait_for(lambda r: len(r.on(f"{base}/event")) == 4)
        await got.wait_for(
            lambda r: b'"tile_index":2' in (r.payloads(f"{base}/state") or [b""])[-1]
        )
        await got.wait_for(lambda r: len(r.on(f"{base}/heartbeat")) >= 2)

        for payload in got.payloads(f"{base}/state"):
            validate_payload(SchemaName.STATE, payload)
        for payload in got.payloads(f"{base}/event"):
            validate_payload(SchemaName.EVENT, payload)
        for payload in got.payloads(f"{base}/heartbeat"):
            validate_payload(SchemaName.HEARTBEAT, payload)
        assert got.payloads(f"{base}/availability")[0] == b"online"

        events = [RigEvent.model_validate_json(p) for p in got.payloads(f"{base}/event")]
        assert [e.kind for e in events] == [
            EventKind.SCAN_STARTED,
            EventKind.TILE_DONE,
            EventKind.ALARM,
            EventKind.FAULT_RECOVERED,
        ]
        assert len({e.event_id for e in events}) == 4
        assert events[1].painting == "Girl with a Pearl Earring"
        assert events[1].data == {"frames": 14}
        last = RigStatus.model_validate_json(got.payloads(f"{base}/state")[-1])
        assert last == pub.status
        assert last.last_error == error and last.eta == eta
        assert last.fringe_exposure == metered
        assert (
            json.loads(got.payloads(f"{base}/state")[-1])["fringe_exposure"]["metered_share"]
            == 0.62
        )
        assert last.firmware_version == "1.2.0" and last.software_version == "0.1.0"
        beats = [Heartbeat.model_validate_json(p) for p in got.payloads(f"{base}/heartbeat")]
        assert [b.seq for b in beats] == sorted(b.seq for b in beats)
        assert beats[-1].interval_s == cfg.heartbeat_s

    # A dashboard that connects later still gets the retained snapshot and heartbeat.
    async with subscriber("dashboard", [f"{base}/#"]) as late:
        await late.wait_for(lambda r: r.on(f"{base}/state") and r.on(f"{base}/heartbeat"))
        assert all(m.retain for m in late.on(f"{base}/state"))
        assert all(m.retain for m in late.on(f"{base}/heartbeat"))


async def test_clean_exit_publishes_offline_retained(rig_config, subscriber) -> None:
    cfg = rig_config()
    base = f"paintscan/{cfg.site}/{cfg.rig}"
    async with FleetPublisher(cfg, software_version="0.1.0") as pub:
        await pub.wait_connected(5)
        pub.update_state(state=RigState.SCANNING, tile_index=3, tiles_total=9)
    # The will does not fire on a clean DISCONNECT, so this is the publisher's own.
    async with subscriber("dashboard", [f"{base}/availability", f"{base}/state"]) as got:
        await got.wait_for(lambda r: r.on(f"{base}/availability") and r.on(f"{base}/state"))
        assert got.payloads(f"{base}/availability") == [b"offline"]
        final = RigStatus.model_validate_json(got.payloads(f"{base}/state")[-1])
        assert final.state is RigState.OFFLINE and final.tile_index == 3


async def test_discovery_is_valid_and_reannounced_when_home_assistant_restarts(
    broker, rig_config, subscriber
) -> None:
    cfg = rig_config()
    discovery = f"homeassistant/+/{cfg.rig}/+/config"
    async with FleetPublisher(cfg, software_version="0.1.0") as pub:
        await pub.wait_drained(5)
        async with subscriber("homeassistant", [discovery]) as got:
            await got.wait_for(lambda r: len(r.messages) == 13)
            first = {m.topic.value: json.loads(m.payload) for m in got.messages}
            assert all(m.retain for m in got.messages)  # retained from the first announce
            for topic, config in first.items():
                schema = SchemaName.HA_SENSOR if "/sensor/" in topic else SchemaName.HA_BUTTON
                validate_payload(schema, json.dumps(config))
                assert config["device"]["identifiers"] == [f"paintscan_{cfg.site}_{cfg.rig}"]
            assert pub.stats.discovery_announcements == 1

            async with aiomqtt.Client(
                broker.host, broker.port, username="homeassistant", password="ha-secret"
            ) as ha:
                await ha.publish("homeassistant/status", b"online", qos=1)
            await got.wait_for(lambda r: len(r.messages) == 26)
            again = {m.topic.value: json.loads(m.payload) for m in got.messages[13:]}
            assert again == first
            assert pub.stats.discovery_announcements == 2


async def test_closing_at_once_after_start_still_leaves_offline(rig_config, subscriber) -> None:
    cfg = rig_config()
    base = f"paintscan/{cfg.site}/{cfg.rig}"
    for _ in range(3):  # close at different points of the connection set-up
        async with FleetPublisher(cfg, software_version="0.1.0") as pub:
            await asyncio.sleep(0)
        assert pub.stats.connects <= 1
    async with subscriber("dashboard", [f"{base}/availability"]) as got:
        await got.wait_for(lambda r: r.on(f"{base}/availability"))
        assert got.payloads(f"{base}/availability") == [b"offline"]
