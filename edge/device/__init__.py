"""The device layer: an asyncio client of the rig controller's serial protocol."""

from edge.device.client import DeviceClient, LinkStats
from edge.device.errors import (
    DeviceAlarm,
    DeviceDisconnected,
    DeviceError,
    DeviceRebooted,
    DeviceRejected,
    DeviceUnresponsive,
    ProtocolMismatch,
)
from edge.device.events import EventSubscription, Notice
from edge.device.info import DeviceInfo
from edge.device.settings import ClientSettings
from edge.device.status import DeviceState, DeviceStatus
from edge.device.transport import FdTransport, open_serial

__all__ = [
    "ClientSettings",
    "DeviceAlarm",
    "DeviceClient",
    "DeviceDisconnected",
    "DeviceError",
    "DeviceInfo",
    "DeviceRebooted",
    "DeviceRejected",
    "DeviceState",
    "DeviceStatus",
    "DeviceUnresponsive",
    "EventSubscription",
    "FdTransport",
    "LinkStats",
    "Notice",
    "ProtocolMismatch",
    "open_serial",
]
