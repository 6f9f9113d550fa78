"""DeviceClient against a small SIMULATED device on a real pty (exact fault injection)."""

from __future__ import annotations

import asyncio
import logging
import termios

import pytest
from fake_device import FakeDevice, wait_until

from edge.device import (
    ClientSettings,
    DeviceAlarm,
    DeviceClient,
    DeviceDisconnected,
    DeviceRebooted,
    DeviceRejected,
    DeviceUnresponsive,
    ProtocolMismatch,
)
from edge.device.transport import open_serial
from protocol.codec import encode_request, parse_host_line
from protocol.messages import Event, Keepalive, Reply, Status

# Timeouts with a wide margin over the loop latency of a loaded CI machine.
FAST = ClientSettings(timeout_s=0.3, heartbeat_s=None, connect_settle_s=0.0)
SHORT = ClientSettings(timeout_s=0.05, heartbeat_s=None)


def _client(dev: FakeDevice, settings: ClientSettings = FAST, **kw: int) -> DeviceClient:
    return DeviceClient(open_serial(dev.port), settings, **kw)


async def test_connect_sends_ctrl_x_and_lf_then_hello_with_typed_info() -> None:
    async with FakeDevice(boot=7) as dev, _client(dev) as client:
        info = await client.connect()
        assert dev.received.startswith(b"\x18\n")
        assert info.proto == 1 and info.boot == 7 and info.reset == "POR"
        assert info.cmds[0] == "HELLO" and "STOP" in info.cmds and info.caps == ("XY", "POL", "LED")
        assert client.boot == 7 and client.info == info and not info.simulated


async def test_hello_refuses_an_unknown_protocol_version() -> None:
    async with FakeDevice(proto="2") as dev, _client(dev) as client:
        with pytest.raises(ProtocolMismatch, match="protocol 2"):
            await client.hello()
        with pytest.raises(ProtocolMismatch):
            await client.request("MOVE", "X=0")
        assert not any(b"MOVE" in ln for ln in dev.lines)


async def test_request_ids_increment_and_wrap_from_65535_to_1() -> None:
    async with FakeDevice() as dev, _client(dev, first_id=65534) as client:
        for _ in range(3):
            await client.request("PING")
        assert [parse_host_line(ln).id for ln in dev.lines] == [65534, 65535, 1]
        assert all(b"*" in ln for ln in dev.lines)  # the edge always sends a CRC


async def test_a_dropped_reply_is_retried_with_the_same_id_and_not_run_twice() -> None:
    async with FakeDevice(long_s=0.05) as dev, _client(dev, first_id=40) as client:
        dev.drop_replies = 1
        reply = await client.request("SEQ", "RUN")
        assert reply == Reply("ok", 40, 0, {"x": "0", "y": "0"})
        assert dev.lines == [encode_request(40, "SEQ", "RUN")[:-1]] * 2
        assert dev.executed["SEQ RUN"] == 1
        assert client.stats.retransmits == 1 and client.stats.timeouts == 1


async def test_keepalives_extend_a_long_request_beyond_the_timeout() -> None:
    async with FakeDevice(long_s=0.7) as dev, _client(dev) as client:
        dev.ka_interval_s = 0.05
        progress: list[Keepalive] = []
        reply = await client.request("MOVE", "X=1000", on_progress=progress.append)
        assert reply.ok and progress and {k.id for k in progress} == {reply.id}
        assert len(dev.lines) == 1 and client.stats.retransmits == 0
        assert client.stats.keepalives >= 5


async def test_err_n0_e1_makes_an_immediate_retransmission_without_a_timeout() -> None:
    async with (
        FakeDevice() as dev,
        _client(dev, ClientSettings(timeout_s=5.0, heartbeat_s=None)) as client,
    ):
        dev.garble_lines = 2
        reply = await client.request("LED", "L=10")
        assert reply.fields == {"led": "10"}
        assert client.stats.retransmits == 2 and client.stats.timeouts == 0
        assert len(dev.lines) == 3 and len(set(dev.lines)) == 1


async def test_a_silent_device_is_unresponsive_after_three_retries() -> None:
    async with FakeDevice() as dev, _client(dev, SHORT) as client:
        dev.hang = True
        with pytest.raises(DeviceUnresponsive, match="4 attempts"):
            await client.request("PING")
        assert dev.received.count(b"PING") == 4


async def test_an_err_reply_raises_rejected_with_code_text_and_hint() -> None:
    async with FakeDevice() as dev, _client(dev) as client:
        with pytest.raises(DeviceRejected) as info:
            await client.request("LED", "L=256")
        assert info.value.code == 6 and info.value.text == "bad argument value"
        assert "E6 bad argument value" in str(info.value) and info.value.hint
        reply = await client.request("LED", "L=256", check=False)
        assert (reply.kind, reply.code) == ("err", 6)


async def test_alarm_errors_raise_device_alarm_with_the_last_alarm() -> None:
    async with FakeDevice() as dev, _client(dev) as client:
        events = client.events()
        dev.alarm(1)
        notice = await events.next(2.0)
        assert notice is not None and client.alarm is not None and client.alarm.code == 1
        dev.fail_with = 9
        with pytest.raises(DeviceAlarm) as info:
            await client.request("MOVE", "X=5")
        assert info.value.code == 9 and info.value.alarm == client.alarm
        assert "A1 e-stop pressed" in str(info.value)


async def test_garbled_device_lines_are_counted_and_logged_never_fatal(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async with FakeDevice() as dev, _client(dev) as client:
        dev.write(b"ok N1*0000\n\xff\xfe garbage\nst t=5 state=IDLE*FFFF\n")
        with caplog.at_level(logging.WARNING, logger="edge.device"):
            assert (await client.request("PING")).ok
        assert client.stats.garbled == 3
        assert sum("garbled" in r.message for r in caplog.records) == 3


async def test_events_reach_subscribers_and_listeners_in_order_and_gaps_are_counted() -> None:
    async with FakeDevice() as dev, _client(dev) as client:
        heard: list[object] = []
        remove = client.add_listener(heard.append)
        sub = client.events()
        dev.event("LIGHT", src="LED", level=255, why="CMD")
        dev.skip_sequence(2)
        dev.event("LIGHT", src="LED", level=0, why="CMD")
        dev.alarm(2, hb=2000)
        got = [await sub.next(2.0) for _ in range(3)]
        assert [type(g).__name__ for g in got] == ["Event", "Event", "Alarm"]
        assert isinstance(got[0], Event) and got[0].fields["level"] == "255"
        assert heard == got
        assert client.stats.event_gaps == 2
        remove()
        dev.event("HOLD")
        assert isinstance(await sub.next(2.0), Event) and len(heard) == 3


async def test_status_bypasses_the_queue_while_a_long_request_runs() -> None:
    async with FakeDevice(long_s=0.3) as dev, _client(dev) as client:
        move = asyncio.create_task(client.request("MOVE", "X=1000"))
        await wait_until(lambda: dev._running is not None)
        status = await client.status()
        assert isinstance(status, Status) and status.fields["state"] == "MOVING"
        assert not move.done()
        assert (await move).ok and dev.realtime == [b"?"]


async def test_at_most_three_realtime_bytes_are_unanswered() -> None:
    settings = ClientSettings(timeout_s=0.05, realtime_timeout_s=30.0, heartbeat_s=None)
    async with FakeDevice() as dev, _client(dev, settings) as client:
        dev.mute_realtime = True
        assert [await client.hold() for _ in range(3)] == [False] * 3
        assert client.realtime_outstanding == 3
        fourth = asyncio.create_task(client.hold(timeout=5.0))
        await asyncio.sleep(0.05)
        assert not fourth.done() and dev.realtime == [b"!"] * 3
        dev.event("HOLD")  # answers one: the fourth may go
        await wait_until(lambda: len(dev.realtime) == 4)
        assert not fourth.done()  # the HOLD that freed the slot is not the fourth's answer
        dev.event("HOLD")
        assert await fourth is True


async def test_stop_is_sent_at_once_even_with_three_unanswered() -> None:
    settings = ClientSettings(timeout_s=0.05, realtime_timeout_s=30.0, heartbeat_s=None)
    async with FakeDevice(long_s=5.0) as dev, _client(dev, settings) as client:
        dev.mute_realtime = True
        for _ in range(3):
            await client.hold()
        move = asyncio.create_task(client.request("MOVE", "X=1000"))
        await wait_until(lambda: dev._running is not None)
        await client.stop()
        with pytest.raises(DeviceRejected) as info:
            await move
        assert info.value.code == 12 and dev.realtime[-1] == b"\x18"


async def test_a_boot_event_fails_the_pending_request_and_latches_until_hello() -> None:
    async with FakeDevice(boot=7, long_s=5.0) as dev, _client(dev) as client:
        await client.hello()
        move = asyncio.create_task(client.request("MOVE", "X=1000"))
        await wait_until(lambda: dev._running is not None)
        dev.reboot()
        with pytest.raises(DeviceRebooted) as info:
            await move
        assert (info.value.previous, info.value.boot, info.value.reset) == (7, 8, "EXT")
        with pytest.raises(DeviceRebooted):
            await client.request("PING")
        with pytest.raises(DeviceRebooted) as again:
            await client.hello()
        assert again.value.info is not None and again.value.info.boot == 8
        assert (await client.request("PING")).ok and client.boot == 8


async def test_a_reset_that_cuts_a_line_still_reports_the_reboot() -> None:
    # The board restarts while sending a status line: the fragment has no LF, so the
    # BOOT event arrives joined to it, as one line whose CRC fails.
    async with FakeDevice(boot=7) as dev, _client(dev) as client:
        await client.hello()
        dev.write(b"st t=1234567 state=IDLE x=0 y=0 po")
        dev.reboot()
        with pytest.raises(DeviceRebooted) as info:
            for _ in range(50):
                await client.request("PING")
        assert (info.value.previous, info.value.boot, info.value.reset) == (7, 8, "EXT")
        assert client.stats.garbled == 1


async def test_hello_detects_a_reboot_across_a_reconnect() -> None:
    async with FakeDevice(boot=9) as dev, _client(dev, expected_boot=8) as client:
        assert client.boot == 8
        with pytest.raises(DeviceRebooted, match="boot 8 -> 9"):
            await client.hello()
        assert client.boot == 9


async def test_heartbeat_sends_status_bytes_while_idle() -> None:
    settings = ClientSettings(timeout_s=0.1, heartbeat_s=0.02, connect_settle_s=0.0)
    async with FakeDevice() as dev, _client(dev, settings) as client:
        await wait_until(lambda: dev.realtime.count(b"?") >= 3)
        await wait_until(lambda: client.last_status is not None)
        assert client.stats.realtime_sent >= 3


async def test_an_unplugged_link_fails_the_request_and_ends_the_event_stream() -> None:
    beating = ClientSettings(timeout_s=0.3, heartbeat_s=0.02)
    async with FakeDevice(long_s=5.0) as dev, _client(dev, beating) as client:
        sub = client.events()
        move = asyncio.create_task(client.request("MOVE", "X=1000"))
        await wait_until(lambda: dev._running is not None)
        dev.unplug()
        with pytest.raises(DeviceDisconnected):
            await move
        assert [n async for n in sub] == []
        assert client.closed
        with pytest.raises(DeviceDisconnected):
            await client.request("PING")


async def test_a_duplicate_late_reply_is_ignored_as_stale() -> None:
    async with FakeDevice() as dev, _client(dev, first_id=5) as client:
        await client.request("PING")
        dev.write(dev._last[1] if dev._last else b"")  # the same reply once more, late
        reply = await client.request("LED", "L=3")
        assert reply.id == 6 and reply.fields == {"led": "3"}
        assert client.stats.stale == 1


async def test_ping_measures_a_round_trip() -> None:
    async with FakeDevice() as dev, _client(dev) as client:
        rtt = await client.ping()
        assert rtt > 0 and dev.executed["PING"] == 1


def test_settings_refuse_unknown_keys_and_bad_values() -> None:
    with pytest.raises(ValueError, match="timeout"):
        ClientSettings(timeout=1.0)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="realtime_limit"):
        ClientSettings(realtime_limit=4)


def test_open_serial_sets_250000_baud_raw_no_hupcl() -> None:
    import array
    import fcntl

    dev = FakeDevice()
    transport = open_serial(dev.port)
    try:
        attrs = termios.tcgetattr(transport.fd)
        assert not attrs[2] & termios.HUPCL and attrs[2] & termios.CLOCAL
        assert not attrs[3] & (termios.ICANON | termios.ECHO) and not attrs[1] & termios.OPOST
        buf = array.array("i", [0] * 64)
        fcntl.ioctl(transport.fd, 0x802C542A, buf)  # TCGETS2: the custom rate pyserial set
        assert (buf[9], buf[10]) == (250000, 250000)
    finally:
        transport.close()
        import os

        os.close(dev.master)


def test_a_malformed_status_is_refused_naming_the_field() -> None:
    from edge.device import DeviceStatus

    good = {"state": "IDLE", "x": "0", "y": "0", "pol": "0", "homed": "-", "led": "0",
            "proj": "0", "cam": "0", "estop": "0", "alarm": "0", "hb": "0"}  # fmt: skip
    assert DeviceStatus.from_fields(good).homed == ""
    with pytest.raises(ProtocolMismatch, match="state"):
        DeviceStatus.from_fields(good | {"state": "DANCING"})
    with pytest.raises(ProtocolMismatch, match="x="):
        DeviceStatus.from_fields(good | {"x": "1.5"})
    with pytest.raises(ProtocolMismatch, match="homed"):
        DeviceStatus.from_fields(good | {"homed": "XZ"})


def test_opening_a_missing_port_names_it() -> None:
    with pytest.raises(DeviceDisconnected, match="/dev/paintscan-missing: cannot open"):
        DeviceClient.open("/dev/paintscan-missing")
