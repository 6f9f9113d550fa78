"""Broker-free checks: models against the shipped schemas, outbox rules, topics, config."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pydantic
import pytest
from hypothesis import given
from hypothesis import strategies as st

from edge.mqtt.commands import Refusal, check_command
from edge.mqtt.config import MqttConfig, TlsConfig, parse_broker_address
from edge.mqtt.discovery import discovery_messages
from edge.mqtt.errors import MqttConfigError, PayloadError, TopicError
from edge.mqtt.messages import (
    CommandKind,
    CommandReply,
    ErrorInfo,
    EventKind,
    FringeExposureInfo,
    Heartbeat,
    LightDose,
    RigCommand,
    RigEvent,
    RigState,
    RigStatus,
)
from edge.mqtt.monitor import FleetView
from edge.mqtt.outbox import Outbox, OutMessage
from edge.mqtt.schema_check import SchemaName, schema_errors, validate_payload
from edge.mqtt.topics import Leaf, RigTopics, parse_rig_topic

T0 = datetime(2026, 12, 14, 3, 0, tzinfo=UTC)


def full_status() -> RigStatus:
    return RigStatus(
        site="mh",
        rig="rig1",
        state=RigState.ALARM,
        painting="Girl with a Pearl Earring",
        tile_index=4,
        tiles_total=9,
        eta=T0 + timedelta(hours=2),
        last_error=ErrorInfo(code="E_LIMIT", message="X limit switch hit", at=T0),
        light_dose=LightDose(lux_hours=1.25, led_on_s=300.0, projector_on_s=120.5),
        fringe_exposure=FringeExposureInfo(
            tile_id="r01_c00",
            base_s=0.087,
            brackets=(8.0,),
            metered_fraction=0.85,
            metered_share=0.62,
        ),
        firmware_version="1.2.0",
        software_version="0.1.0",
        updated_at=T0,
    )


def test_every_model_payload_validates_against_its_shipped_schema() -> None:
    status = full_status()
    samples = {
        SchemaName.STATE: [status, status.model_copy(update={"last_error": None, "eta": None})],
        SchemaName.HEARTBEAT: [Heartbeat(at=T0, seq=3, interval_s=10)],
        SchemaName.EVENT: [
            RigEvent(kind=k, site="mh", rig="rig1", at=T0, tile_index=2, data={"n": 1})
            for k in EventKind
        ],
        SchemaName.CMD: [RigCommand(correlation_id="op-1", command=k) for k in CommandKind],
        SchemaName.CMD_REPLY: [
            CommandReply(
                correlation_id="op-1",
                command=CommandKind.STATUS,
                ok=True,
                site="mh",
                rig="rig1",
                at=T0,
                status=status,
            ),
            CommandReply(correlation_id=None, command=None, ok=False, site="mh", rig="r", at=T0),
        ],
    }
    for name, models in samples.items():
        for model in models:
            assert schema_errors(name, json.loads(model.to_json())) == [], (name, model)
    assert json.loads(status.to_json())["fringe_exposure"]["metered_share"] == 0.62
    assert validate_payload(SchemaName.AVAILABILITY, b"offline") == "offline"


def test_schemas_reject_what_the_documentation_forbids() -> None:
    good = json.loads(full_status().to_json())
    bad_state = good | {"state": "sleeping"}
    extra_key = good | {"colour": "blue"}
    naive_time = good | {"updated_at": "2026-12-14 03:00"}
    for instance in (bad_state, extra_key, naive_time):
        assert schema_errors(SchemaName.STATE, instance) != []
    fe = good["fringe_exposure"]
    for share in (0.0, 1.5):  # the share of a frame is in (0, 1]
        bad_share = good | {"fringe_exposure": fe | {"metered_share": share}}
        assert schema_errors(SchemaName.STATE, bad_share) != [], share
        with pytest.raises(pydantic.ValidationError, match="metered_share"):
            FringeExposureInfo.model_validate(fe | {"metered_share": share})
    # A rig from before the share existed omits it: still a valid state.
    older = {k: v for k, v in fe.items() if k != "metered_share"}
    assert schema_errors(SchemaName.STATE, good | {"fringe_exposure": older}) == []
    with pytest.raises(PayloadError, match="availability"):
        validate_payload(SchemaName.AVAILABILITY, b"maybe")
    no_cid = {"command": "pause"}
    assert schema_errors(SchemaName.CMD, no_cid) != []


def test_home_assistant_discovery_payloads_pass_and_broken_ones_fail_the_schema() -> None:
    messages = discovery_messages(
        RigTopics("mh", "rig1"), "homeassistant", software_version="0.1.0", firmware_version="1.2"
    )
    components = {m.component for m in messages}
    assert components == {"sensor", "button"}
    for m in messages:
        schema = SchemaName.HA_SENSOR if m.component == "sensor" else SchemaName.HA_BUTTON
        assert schema_errors(schema, json.loads(m.payload())) == [], m.topic
        assert m.topic.startswith(f"homeassistant/{m.component}/rig1/")
        assert m.config["availability_topic"] == "paintscan/mh/rig1/availability"
    sensor = next(m.config for m in messages if m.component == "sensor")
    typo = sensor | {"stat_topic": "x"}
    no_uid = {k: v for k, v in sensor.items() if k != "unique_id"}
    enum_with_unit = sensor | {"device_class": "enum", "unit_of_measurement": "s"}
    bad_device = sensor | {"device": {"name": "no identifiers"}}
    for broken in (typo, no_uid, enum_with_unit, bad_device):
        assert schema_errors(SchemaName.HA_SENSOR, broken) != []


def test_discovery_buttons_send_valid_commands_to_the_rig_cmd_topic() -> None:
    buttons = [
        m
        for m in discovery_messages(RigTopics("mh", "rig1"), "ha", software_version="0.1")
        if m.component == "button"
    ]
    assert {b.config["command_topic"] for b in buttons} == {"paintscan/mh/rig1/cmd"}
    for b in buttons:
        # Render HA's template the way HA would for one press time.
        rendered = b.config["command_template"].replace(
            "{{ now().timestamp() | replace('.', '-') }}", "1765684800-123456"
        )
        cmd = RigCommand.model_validate_json(rendered)
        assert cmd.command.value == b.topic.split("/")[3]


def test_outbox_keeps_latest_retained_and_drops_oldest_events() -> None:
    box = Outbox(capacity=3)
    for i in range(5):
        box.put(OutMessage("r/state", f"s{i}".encode(), 1, True))
        box.put(OutMessage("r/event", f"e{i}".encode(), 1, False))
    assert box.dropped == 2
    sent = []
    while (head := box.take()) is not None:
        sent.append(head[1].payload.decode())
    # s4 was put before e4, and order of putting is kept.
    assert sent == ["e2", "e3", "s4", "e4"]


def test_outbox_requeue_puts_unacknowledged_first_and_newer_snapshots_win() -> None:
    box = Outbox(capacity=3)
    box.put(OutMessage("r/state", b"s-old", 1, True))
    box.put(OutMessage("r/event", b"e1", 1, False))
    box.put(OutMessage("r/event", b"e2", 1, False))
    in_flight = [box.take(), box.take()]  # s-old and e1 sent, not yet acknowledged
    box.put(OutMessage("r/state", b"s-new", 1, True))  # replaced while in flight
    box.put(OutMessage("r/event", b"e3", 1, False))
    box.requeue([item for item in in_flight if item is not None])  # connection lost
    sent = []
    while (head := box.take()) is not None:
        sent.append(head[1].payload.decode())
    # s-old is superseded by s-new; e1 goes out again, before everything newer.
    assert sent == ["e1", "e2", "s-new", "e3"]
    assert box.dropped == 0


def test_topic_segments_and_parsing() -> None:
    topics, leaf = parse_rig_topic("paintscan/mh/rig-2/cmd/reply")
    assert (topics.site, topics.rig, leaf) == ("mh", "rig-2", Leaf.CMD_REPLY)
    for bad in ("a/b", "+", "#", "", "x y"):
        with pytest.raises(TopicError):
            RigTopics(bad, "rig1")
    with pytest.raises(TopicError, match="unknown leaf"):
        parse_rig_topic("paintscan/mh/rig1/weather")


def test_config_rejects_unknown_keys_and_impossible_values(tmp_path: Path) -> None:
    base = {"host": "broker", "site": "mh", "rig": "rig1"}
    with pytest.raises(pydantic.ValidationError, match="hostname"):
        MqttConfig.model_validate(base | {"hostname": "x"})
    with pytest.raises(pydantic.ValidationError, match="password"):
        MqttConfig.model_validate(base | {"password": "p"})  # no username
    with pytest.raises(pydantic.ValidationError, match="rig"):
        MqttConfig.model_validate(base | {"rig": "rig/1"})
    with pytest.raises(pydantic.ValidationError, match="together"):
        TlsConfig(cert=tmp_path / "c.pem")
    secret = tmp_path / "pw"
    secret.write_text("s3cret\n")
    cfg = MqttConfig.model_validate(base | {"username": "rig1", "password_file": str(secret)})
    assert cfg.resolved_password() == "s3cret"
    missing = MqttConfig.model_validate(
        base | {"username": "rig1", "password_file": str(tmp_path / "nope")}
    )
    with pytest.raises(MqttConfigError, match="nope"):
        missing.resolved_password()


def test_broker_address_parsing() -> None:
    assert parse_broker_address("mqtt.museum.org") == ("mqtt.museum.org", 1883)
    assert parse_broker_address("10.0.0.5:8883") == ("10.0.0.5", 8883)
    assert parse_broker_address("[::1]:1884") == ("::1", 1884)
    for bad in ("host:0", "host:99999", "host:x", ":1883", "[::1"):
        with pytest.raises(MqttConfigError):
            parse_broker_address(bad)


def test_malformed_commands_are_refused_with_what_could_be_salvaged() -> None:
    ok = check_command(b'{"correlation_id":"c1","command":"pause"}', site="s", rig="r", now=T0)
    assert isinstance(ok, RigCommand)
    cases = {
        b"not json": (None, None),
        b'{"correlation_id":"c2","command":"explode"}': ("c2", None),
        b'{"correlation_id":"c3","command":"abort","force":true}': ("c3", CommandKind.ABORT),
        b'["pause"]': (None, None),
    }
    for payload, (cid, kind) in cases.items():
        refused = check_command(payload, site="s", rig="r", now=T0)
        assert isinstance(refused, Refusal)
        assert (refused.reply.correlation_id, refused.reply.command) == (cid, kind)
        assert refused.reply.ok is False and refused.reply.detail.startswith("malformed")


def test_fleet_view_marks_offline_and_stale_rigs() -> None:
    view = FleetView()
    status = full_status().model_copy(update={"state": RigState.SCANNING})
    assert view.apply("paintscan/mh/rig1/state", status.to_json())
    assert view.apply(
        "paintscan/mh/rig1/heartbeat", Heartbeat(at=T0, seq=1, interval_s=10).to_json()
    )
    assert view.apply("paintscan/mh/rig2/availability", b"offline")
    assert not view.apply("paintscan/mh/rig1/state", b"{broken")
    assert not view.apply("paintscan/mh/rig1/weather", b"{}")
    assert view.ignored == 2
    rig1, rig2 = view.rows[("mh", "rig1")], view.rows[("mh", "rig2")]
    assert rig1.effective_state() is RigState.SCANNING
    assert rig2.effective_state() is RigState.OFFLINE
    assert not rig1.is_stale(T0 + timedelta(seconds=25), 3.0)
    assert rig1.is_stale(T0 + timedelta(seconds=31), 3.0)
    assert rig2.is_stale(T0, 3.0)  # never sent a heartbeat


@given(
    capacity=st.integers(1, 8),
    puts=st.lists(st.sampled_from(["state", "heartbeat", "event", "reply"]), max_size=60),
)
def test_outbox_property_bounded_latest_retained_in_put_order(capacity, puts) -> None:
    box = Outbox(capacity)
    for n, topic in enumerate(puts):
        retained = topic in ("state", "heartbeat")
        box.put(OutMessage(topic, str(n).encode(), 1, retained))
        so_far = puts[: n + 1]
        queued_events = min(capacity, sum(t in ("event", "reply") for t in so_far))
        assert len(box) == queued_events + len({t for t in so_far if t in ("state", "heartbeat")})
    sent: list[int] = []
    while (head := box.take()) is not None:
        sent.append(int(head[1].payload))
    non_retained = [n for n, t in enumerate(puts) if t in ("event", "reply")]
    latest = {t: n for n, t in enumerate(puts) if t in ("state", "heartbeat")}
    kept = non_retained[max(0, len(non_retained) - capacity) :]
    expected = sorted(set(kept) | set(latest.values()))
    assert sent == expected  # exactly these, in the order they were put
    assert box.dropped == max(0, len(non_retained) - capacity)
