"""Exceptions of the MQTT fleet component.

Everything this package raises on purpose derives from :class:`FleetMqttError`, so the
CLI and the edge service can catch one class and print a one-line message.
"""

from __future__ import annotations


class FleetMqttError(Exception):
    """Base class of the MQTT fleet component's errors."""


class MqttConfigError(FleetMqttError):
    """The MQTT configuration is unusable (bad broker address, unreadable password file)."""


class TopicError(FleetMqttError):
    """A site or rig id cannot be used as a topic segment, or a topic is not ours."""


class PayloadError(FleetMqttError):
    """A message payload is not JSON or does not match its schema."""


class BrokerUnavailableError(FleetMqttError):
    """The broker could not be reached or refused the connection."""
