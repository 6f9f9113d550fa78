"""Fleet monitoring and remote control over MQTT (issue 5).

The edge service embeds :class:`MqttConfig` in its config and runs one
:class:`FleetPublisher`::

    async with FleetPublisher(config.mqtt, software_version=__version__) as fleet:
        fleet.update_state(state=RigState.SCANNING, painting="...", tiles_total=n)
        fleet.event(EventKind.TILE_DONE, tile_index=i)
        async for cmd in fleet.commands():      # in its own task
            ...act on cmd.command...
            fleet.reply(cmd, ok=True, detail="paused after tile 4")

None of these calls waits on the broker. See docs/mqtt.md for the topic tree.
"""

from edge.mqtt.config import MqttConfig, TlsConfig
from edge.mqtt.errors import (
    BrokerUnavailableError,
    FleetMqttError,
    MqttConfigError,
    PayloadError,
    TopicError,
)
from edge.mqtt.messages import (
    CommandKind,
    CommandReply,
    ErrorInfo,
    EventKind,
    Heartbeat,
    LightDose,
    RigCommand,
    RigEvent,
    RigState,
    RigStatus,
)
from edge.mqtt.publisher import FleetPublisher, StatusChanges
from edge.mqtt.topics import RigTopics

__all__ = [
    "BrokerUnavailableError",
    "CommandKind",
    "CommandReply",
    "ErrorInfo",
    "EventKind",
    "FleetMqttError",
    "FleetPublisher",
    "Heartbeat",
    "LightDose",
    "MqttConfig",
    "MqttConfigError",
    "PayloadError",
    "RigCommand",
    "RigEvent",
    "RigState",
    "RigStatus",
    "RigTopics",
    "StatusChanges",
    "TlsConfig",
    "TopicError",
]
