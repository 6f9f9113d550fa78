"""DeviceClient against the Python twin (a SIMULATED controller in a child process)."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator

import pytest

from edge.device import (
    ClientSettings,
    DeviceAlarm,
    DeviceClient,
    DeviceRebooted,
    DeviceRejected,
    DeviceStatus,
)
from edge.emulator.twin import TwinDevice
from protocol.messages import Alarm, Event

SPEED = 20.0  # simulated seconds per real second
SETTINGS = ClientSettings(timeout_s=0.3, heartbeat_s=None, connect_settle_s=0.02)


@pytest.fixture(scope="module")
def twin() -> Iterator[TwinDevice]:
    with TwinDevice(
        speed=SPEED, start_x_um=20_000.0, start_y_um=20_000.0, start_pol_deg=350.0
    ) as rig:
        yield rig


async def _connected(twin: TwinDevice) -> DeviceClient:
    client = DeviceClient.open(twin.port, SETTINGS)
    await client.__aenter__()
    await client.connect()  # a fresh client knows no boot counter, so no reboot to report
    return client


async def _homed(twin: TwinDevice) -> DeviceClient:
    client = await _connected(twin)
    status = await client.request("STATUS")
    if status.fields.get("alarm") != "0":
        await client.request("CLEAR")
    if status.fields.get("homed") != "XYP":
        await client.request("HOME")
    return client


async def test_connecting_to_the_twin_reports_a_simulated_board(twin: TwinDevice) -> None:
    client = await _connected(twin)
    try:
        info = client.info
        assert info is not None and info.simulated and info.board == "TWIN"
        assert info.proto == 1 and info.boot >= 1 and "SEQ" in info.cmds
    finally:
        await client.close()


async def test_home_move_and_a_gloss_sequence_with_timestamped_steps(twin: TwinDevice) -> None:
    client = await _homed(twin)
    try:
        moved = await client.request("MOVE", "X=100000", "Y=50000")
        assert (moved.int_field("x"), moved.int_field("y")) == (100_000, 50_000)
        await client.request("SEQ", "CLR")
        one_angle = [("LED", "L=255"), ("SHUT", "C=4", "D=200"), ("LED", "L=0")]
        steps = [("POL", "A=0"), *one_angle, ("POL", "A=90"), *one_angle]
        for step in steps:
            await client.request("SEQ", *step)
        with client.events() as events:
            reply = await client.request("SEQ", "RUN")
            seen = []
            while (notice := await events.next(0.2)) is not None:
                seen.append(notice)
        step_events = [e for e in seen if isinstance(e, Event) and e.name == "STEP"]
        assert [e.fields["op"] for e in step_events] == [s[0] for s in steps]
        assert {e.fields["req"] for e in step_events} == {str(reply.id)}
        times = [e.t_us for e in step_events]
        assert times == sorted(times)
        shutters = [e for e in seen if isinstance(e, Event) and e.name == "SHUT"]
        assert [e.fields["on"] for e in shutters] == ["1", "0", "1", "0"]
        assert shutters[1].t_us - shutters[0].t_us == 200_000  # exposure on the device clock
        assert (reply.int_field("led_ms") or 0) >= 400
        assert client.stats.garbled == 0 and client.stats.event_gaps == 0
    finally:
        await client.close()


async def test_retries_under_dropped_bytes_never_expose_twice(twin: TwinDevice) -> None:
    client = await _homed(twin)
    runs = 5
    try:
        await client.request("SEQ", "CLR")
        await client.request("SEQ", "SHUT", "C=4", "D=50")
        before = len(twin.lights().of("SHUT2"))
        # About 1 byte in 100 lost: ~10 losses in this exchange, so some lines
        # are hit; more retries than the default so that a run of bad luck
        # (p ~ 0.4 per attempt) cannot end the test.
        client.settings = client.settings.model_copy(update={"retries": 10})
        twin.fault(drop=0.01, seed=7)
        try:
            for _ in range(runs):
                await client.request("SEQ", "RUN")
        finally:
            twin.fault(drop=0.0)
        assert len(twin.lights().of("SHUT2")) - before == runs
        assert client.stats.retransmits + client.stats.garbled > 0
    finally:
        await client.close()


async def test_status_hold_resume_and_stop_during_a_move(twin: TwinDevice) -> None:
    client = await _homed(twin)
    try:
        await client.request("MOVE", "X=10000")
        move = asyncio.create_task(client.request("MOVE", "X=900000", "F=5000"))
        while (await client.status()).fields["state"] != "MOVING":
            await asyncio.sleep(0.01)
        assert await client.hold() is True
        assert (await client.status()).fields["state"] == "HOLD"
        assert await client.resume() is True
        await client.stop()
        with pytest.raises(DeviceRejected) as info:
            await move
        assert info.value.code == 12
        assert (await client.status()).fields["state"] == "IDLE"
        assert client.realtime_outstanding == 0
    finally:
        await client.close()


async def test_a_board_reset_is_reported_as_a_reboot(twin: TwinDevice) -> None:
    client = await _connected(twin)
    try:
        old = client.boot
        assert old is not None
        with client.events() as events:
            await asyncio.to_thread(twin.reset)
            boot = await events.next(5.0)
        assert isinstance(boot, Event) and boot.name == "BOOT"
        with pytest.raises(DeviceRebooted):
            await client.request("PING")
        with pytest.raises(DeviceRebooted) as info:
            await client.hello()
        assert (info.value.previous, info.value.boot) == (old, old + 1)
        assert (await client.request("PING")).ok
    finally:
        await client.close()


async def test_an_e_stop_raises_device_alarm_until_released_and_cleared(twin: TwinDevice) -> None:
    client = await _homed(twin)
    try:
        with client.events() as events:
            await asyncio.to_thread(twin.estop, True)
            while not isinstance(notice := await events.next(5.0), Alarm):
                assert notice is not None
        assert notice.code == 1 and client.alarm == notice
        with pytest.raises(DeviceAlarm) as refused:
            await client.request("MOVE", "X=1000")
        assert refused.value.code == 9 and refused.value.alarm == notice
        with pytest.raises(DeviceAlarm) as still:
            await client.request("CLEAR")
        assert still.value.code == 16
        await asyncio.to_thread(twin.estop, False)
        assert (await client.request("CLEAR")).ok
        with pytest.raises(DeviceRejected) as unhomed:
            await client.request("MOVE", "X=1000")
        assert unhomed.value.code == 10
    finally:
        await client.close()


async def test_status_of_the_twin_decodes_to_a_typed_status(twin: TwinDevice) -> None:
    client = await _homed(twin)
    try:
        await client.request("MOVE", "X=25000", "Y=12500")
        from_st = DeviceStatus.from_message(await client.status())
        from_reply = DeviceStatus.from_message(await client.request("STATUS"))
        for status in (from_st, from_reply):
            assert (status.state, status.x_um, status.y_um, status.homed) == (
                "IDLE", 25_000, 12_500, "XYP"
            )  # fmt: skip
            assert status.lights_off and status.alarm == 0 and not status.estop
        assert from_st.t_us is not None and from_reply.t_us is None
    finally:
        await client.close()
