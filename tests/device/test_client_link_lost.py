"""DeviceClient on a SIMULATED device (pty) whose link is lost while a request is in flight."""

from __future__ import annotations

import asyncio

import pytest
from fake_device import FakeDevice, wait_until

from edge.device import ClientSettings, DeviceClient, DeviceDisconnected
from edge.device.transport import open_serial

# A request timeout far beyond the wait below: the failure must come from the
# lost link itself, not from the timeout running out first.
PATIENT = ClientSettings(timeout_s=30.0, heartbeat_s=None, connect_settle_s=0.0)


async def test_a_lost_link_fails_the_request_in_flight_without_waiting_for_its_timeout() -> None:
    async with FakeDevice(long_s=60.0) as dev:
        dev.ka_interval_s = 60.0  # no keepalive either: only the loss can end the wait
        async with DeviceClient(open_serial(dev.port), PATIENT) as client:
            move = asyncio.create_task(client.request("MOVE", "X=1000"))
            await wait_until(lambda: dev._running is not None)
            dev.unplug()
            with pytest.raises(DeviceDisconnected, match="link lost"):
                await asyncio.wait_for(move, 5.0)
            assert client.stats.timeouts == 0 and client.stats.retransmits == 0
