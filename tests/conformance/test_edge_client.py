"""The edge's own client (edge.device) drives both emulated devices end to end."""

from __future__ import annotations

import pytest

from edge.device import ClientSettings, DeviceClient, DeviceRebooted
from edge.emulator.simavr_device import SimavrDevice
from edge.emulator.twin import TwinDevice
from protocol.messages import Keepalive


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind", ["twin", pytest.param("simavr", marks=pytest.mark.simavr)])
async def test_client_connects_homes_moves_and_sees_reboot(
    kind: str, request: pytest.FixtureRequest, emulator_speeds: dict[str, float]
) -> None:
    """HELLO handshake, HOME, MOVE with keepalives, then a reset is reported as a reboot."""
    rig: TwinDevice | SimavrDevice = request.getfixturevalue(f"{kind}_rig")
    # simavr may run slower than real time on a loaded host: wait longer for keepalives.
    timeout = 0.5 / emulator_speeds[kind] if kind == "twin" else 3.0
    async with DeviceClient.open(rig.port, ClientSettings(timeout_s=max(0.5, timeout))) as dev:
        info = await dev.connect()
        assert info.proto == 1 and "HOME" in info.cmds
        await dev.request("CLEAR", check=False)
        await dev.request("HOME")
        progress: list[Keepalive] = []
        reply = await dev.request("MOVE", "X=40000", "Y=10000", on_progress=progress.append)
        assert reply.fields == {"x": "40000", "y": "10000"}
        assert progress, "a MOVE of 40 mm sent no keepalive"
        assert rig.carriage().x_um == pytest.approx(40_000, abs=12.5)
        rig.reset()
        with pytest.raises(DeviceRebooted):
            for _ in range(50):
                await dev.request("PING")
        with pytest.raises(DeviceRebooted) as seen:
            await dev.hello()  # reports the new boot once, then the client is usable
        assert seen.value.info is not None and seen.value.info.boot == info.boot + 1
        await dev.request("PING")
        rejected = await dev.request("MOVE", "X=1000", check=False)
        assert rejected.code == 10, "after the reboot the axes must need homing again"
