"""Fixtures: a real mosquitto on loopback, enforcing the shipped ACL and passwords."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from edge.mqtt.config import MqttConfig
from edge.mqtt.local_broker import LocalMosquitto

REPO = Path(__file__).resolve().parents[2]
ACL_FILE = REPO / "docs" / "mosquitto" / "acl"

# Rig users are named after their rig id, as the shipped ACL requires.
USERS = {
    "operator": "op-secret",
    "dashboard": "dash-secret",
    "homeassistant": "ha-secret",
    **{f"rig{i}": f"rig{i}-secret" for i in range(1, 13)},
}
_rig_ids = itertools.count(1)


@pytest.fixture(scope="session")
def broker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalMosquitto]:
    """One mosquitto for the session (password file, shipped ACL, no persistence)."""
    with LocalMosquitto(
        tmp_path_factory.mktemp("mosquitto"), users=USERS, acl_file=ACL_FILE
    ) as running:
        yield running


@pytest.fixture
def private_broker(tmp_path: Path) -> Iterator[LocalMosquitto]:
    """A mosquitto of this test's own, which the test may stop and restart."""
    with LocalMosquitto(tmp_path / "mosquitto", users=USERS, acl_file=ACL_FILE) as running:
        yield running


@pytest.fixture(scope="session")
def broker_users() -> dict[str, str]:
    """User name → password known to the brokers."""
    return dict(USERS)


@pytest.fixture
def rig_id() -> str:
    """A rig id (and broker user) not used by another test in this session."""
    n = next(_rig_ids)
    assert f"rig{n}" in USERS, "add more rig users to USERS"
    return f"rig{n}"


RigConfig = Callable[..., MqttConfig]


@pytest.fixture
def rig_config(broker: LocalMosquitto, rig_id: str) -> RigConfig:
    """Factory of the rig's MqttConfig for the session broker, with small timings."""

    def make(**overrides: Any) -> MqttConfig:
        values: dict[str, Any] = {
            "host": broker.host,
            "port": broker.port,
            "username": rig_id,
            "password": USERS[rig_id],
            "site": "mauritshuis",
            "rig": rig_id,
            "keepalive_s": 2,
            "heartbeat_s": 0.5,
            "reconnect_min_s": 0.05,
            "reconnect_max_s": 0.5,
        }
        values.update(overrides)
        return MqttConfig(**values)

    return make


@dataclass
class Received:
    """Messages a subscriber got, in arrival order."""

    messages: list[aiomqtt.Message] = field(default_factory=list)
    arrived: asyncio.Event = field(default_factory=asyncio.Event)

    def on(self, topic: str) -> list[aiomqtt.Message]:
        """Messages on exactly ``topic``."""
        return [m for m in self.messages if m.topic.value == topic]

    def payloads(self, topic: str) -> list[bytes]:
        """Payloads on exactly ``topic``, as bytes."""
        return [m.payload for m in self.on(topic) if isinstance(m.payload, bytes)]

    async def wait_for(self, predicate: Callable[[Received], bool], timeout: float = 5.0) -> None:
        """Wait until ``predicate(self)`` holds; fail the test after ``timeout``."""
        async with asyncio.timeout(timeout):
            while not predicate(self):
                self.arrived.clear()
                await self.arrived.wait()


class Subscriber:
    """A real aiomqtt client that records what it receives on some topics."""

    def __init__(self, broker: LocalMosquitto, user: str, topics: list[str]) -> None:
        self._client = aiomqtt.Client(broker.host, broker.port, username=user, password=USERS[user])
        self._topics = topics
        self.received = Received()
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> Received:
        await self._client.__aenter__()
        for topic in self._topics:
            await self._client.subscribe(topic, qos=1)
        self._task = asyncio.create_task(self._collect())
        return self.received

    async def _collect(self) -> None:
        async for message in self._client.messages:
            self.received.messages.append(message)
            self.received.arrived.set()

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                await self._task
        await self._client.__aexit__(None, None, None)


@pytest.fixture
def subscriber(broker: LocalMosquitto) -> Callable[..., Subscriber]:
    """Factory: ``async with subscriber("dashboard", ["paintscan/#"]) as received``."""

    def make(user: str, topics: list[str]) -> Subscriber:
        return Subscriber(broker, user, topics)

    return make
