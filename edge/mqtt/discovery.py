"""Home Assistant MQTT discovery payloads for one rig.

Each entity is announced on ``<prefix>/<component>/<rig>/<object_id>/config`` (retained)
and reads the rig's retained ``state`` snapshot through a ``value_template``, so HA
needs no extra topics. The buttons publish a JSON :class:`~edge.mqtt.messages.RigCommand`
whose correlation id is stamped by HA at press time; the HA user therefore needs the
operator's right to publish on ``.../cmd`` in the broker's ACL.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from edge.mqtt.messages import CommandKind, RigState
from edge.mqtt.topics import AVAILABLE, NOT_AVAILABLE, RigTopics, discovery_topic


@dataclass(frozen=True)
class DiscoveryMessage:
    """One retained discovery config."""

    component: str
    topic: str
    config: dict[str, Any]

    def payload(self) -> bytes:
        """The config as UTF-8 JSON."""
        return json.dumps(self.config, separators=(",", ":")).encode()


def _device(
    topics: RigTopics, software_version: str, firmware_version: str | None
) -> dict[str, Any]:
    device: dict[str, Any] = {
        "identifiers": [f"paintscan_{topics.site}_{topics.rig}"],
        "name": f"paintscan {topics.site}/{topics.rig}",
        "manufacturer": "paintscan",
        "model": "X/Y gantry painting scanner (3D + gloss)",
        "sw_version": software_version,
        "suggested_area": topics.site,
    }
    if firmware_version:
        device["hw_version"] = f"firmware {firmware_version}"
    return device


# (object_id, name, value_template, extra fields)
_SENSORS: tuple[tuple[str, str, str, dict[str, Any]], ...] = (
    (
        "state",
        "State",
        "{{ value_json.state }}",
        {
            "device_class": "enum",
            "options": [s.value for s in RigState],
            "icon": "mdi:state-machine",
        },
    ),
    ("painting", "Painting", "{{ value_json.painting or 'none' }}", {"icon": "mdi:image-frame"}),
    (
        "tile",
        "Tile",
        "{{ value_json.tile_index if value_json.tile_index is not none else 0 }}",
        {"icon": "mdi:grid", "state_class": "measurement"},
    ),
    (
        "progress",
        "Progress",
        "{{ ((value_json.tile_index or 0) * 100 / value_json.tiles_total) | round(1)"
        " if value_json.tiles_total else 0 }}",
        {"unit_of_measurement": "%", "state_class": "measurement", "icon": "mdi:progress-check"},
    ),
    ("eta", "ETA", "{{ value_json.eta or none }}", {"device_class": "timestamp"}),
    (
        "light_dose",
        "Light dose",
        "{{ value_json.light_dose.lux_hours }}",
        {
            "unit_of_measurement": "lx·h",
            "state_class": "total_increasing",
            "icon": "mdi:white-balance-sunny",
            "suggested_display_precision": 2,
        },
    ),
    (
        "led_on_time",
        "LED panel on-time",
        "{{ value_json.light_dose.led_on_s }}",
        {"device_class": "duration", "unit_of_measurement": "s", "state_class": "total_increasing"},
    ),
    (
        "projector_on_time",
        "Projector on-time",
        "{{ value_json.light_dose.projector_on_s }}",
        {"device_class": "duration", "unit_of_measurement": "s", "state_class": "total_increasing"},
    ),
    (
        "last_error",
        "Last error",
        "{{ (value_json.last_error.code ~ ': ' ~ value_json.last_error.message)[:250]"
        " if value_json.last_error else 'none' }}",
        {"icon": "mdi:alert-circle-outline", "entity_category": "diagnostic"},
    ),
    (
        "firmware_version",
        "Firmware version",
        "{{ value_json.firmware_version or 'unknown' }}",
        {"entity_category": "diagnostic", "icon": "mdi:chip"},
    ),
)

_BUTTONS: tuple[tuple[CommandKind, str, str], ...] = (
    (CommandKind.PAUSE, "Pause scan", "mdi:pause"),
    (CommandKind.RESUME, "Resume scan", "mdi:play"),
    (CommandKind.ABORT, "Abort scan", "mdi:stop"),
)


def discovery_messages(
    topics: RigTopics,
    prefix: str,
    *,
    software_version: str,
    firmware_version: str | None = None,
) -> list[DiscoveryMessage]:
    """All discovery configs of the rig: the sensors, then the command buttons."""
    device = _device(topics, software_version, firmware_version)
    base = {
        "availability_topic": topics.availability,
        "payload_available": AVAILABLE,
        "payload_not_available": NOT_AVAILABLE,
        "device": device,
        "origin": {"name": "paintscan", "sw_version": software_version},
        "qos": 1,
    }
    uid = f"paintscan_{topics.site}_{topics.rig}"
    out: list[DiscoveryMessage] = []
    for object_id, name, template, extra in _SENSORS:
        config = base | {
            "name": name,
            "unique_id": f"{uid}_{object_id}",
            "state_topic": topics.state,
            "value_template": template,
        }
        if object_id == "state":
            config["json_attributes_topic"] = topics.state
        out.append(
            DiscoveryMessage(
                "sensor", discovery_topic(prefix, "sensor", topics.rig, object_id), config | extra
            )
        )
    for command, name, icon in _BUTTONS:
        object_id = command.value
        template = (
            '{"v":1,"command":"' + command.value + '",'
            "\"correlation_id\":\"ha-{{ now().timestamp() | replace('.', '-') }}\","
            '"issued_by":"homeassistant"}'
        )
        config = base | {
            "name": name,
            "unique_id": f"{uid}_{object_id}",
            "command_topic": topics.cmd,
            "command_template": template,
            "payload_press": "PRESS",
            "retain": False,
            "icon": icon,
        }
        out.append(
            DiscoveryMessage(
                "button", discovery_topic(prefix, "button", topics.rig, object_id), config
            )
        )
    return out
