"""Validate payloads against the JSON Schemas shipped in ``edge/mqtt/schemas/``."""

from __future__ import annotations

import json
from enum import StrEnum
from functools import cache
from importlib import resources
from typing import Any

import jsonschema
from referencing import Registry, Resource

from edge.mqtt.errors import PayloadError


class SchemaName(StrEnum):
    """The shipped schemas, by file stem."""

    AVAILABILITY = "availability"
    STATE = "state"
    HEARTBEAT = "heartbeat"
    EVENT = "event"
    CMD = "cmd"
    CMD_REPLY = "cmd_reply"
    HA_SENSOR = "ha_sensor"
    HA_BUTTON = "ha_button"


def load_schema(name: SchemaName) -> dict[str, Any]:
    """The parsed schema document ``schemas/<name>.schema.json``."""
    text = resources.files("edge.mqtt.schemas").joinpath(f"{name.value}.schema.json").read_text()
    schema: dict[str, Any] = json.loads(text)
    return schema


@cache
def _registry() -> Registry[Any]:
    resources_ = [Resource.from_contents(load_schema(n)) for n in SchemaName]
    return Registry().with_resources((r.id() or "", r) for r in resources_)


@cache
def _validator(name: SchemaName) -> jsonschema.protocols.Validator:
    schema = load_schema(name)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    validator: jsonschema.protocols.Validator = cls(schema, registry=_registry())
    return validator


def schema_errors(name: SchemaName, instance: object) -> list[str]:
    """Every violation of schema ``name`` by ``instance``, as ``path: message`` lines."""
    errors = sorted(_validator(name).iter_errors(instance), key=lambda e: list(e.absolute_path))
    return [f"{'/'.join(map(str, e.absolute_path)) or '<root>'}: {e.message}" for e in errors]


def validate_payload(name: SchemaName, payload: bytes | str) -> object:
    """Parse a payload (JSON, or plain text for availability) and validate it.

    Returns the parsed instance; raises :class:`PayloadError` listing the violations.
    """
    text = payload.decode() if isinstance(payload, bytes) else payload
    if name is SchemaName.AVAILABILITY:
        instance: object = text
    else:
        try:
            instance = json.loads(text)
        except json.JSONDecodeError as exc:
            raise PayloadError(f"{name.value}: not JSON: {exc}") from None
    errors = schema_errors(name, instance)
    if errors:
        raise PayloadError(f"{name.value}: " + "; ".join(errors))
    return instance
