"""The harness against the real firmware: what the pins did matches what it reported.

Runs ``firmware/build/paintscan.elf`` (built by ``make -C firmware``)
unthrottled; every time compared here is simulated time.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator

import pytest

from edge.conformance.link import RawLink
from edge.emulator.simavr_device import SimavrDevice, default_elf
from protocol.messages import Event, Reply

UM_PER_STEP = 12.5


@pytest.fixture
def firmware(harness_built: None) -> Iterator[SimavrDevice]:
    """The firmware with the carriage 3 mm from both switches (short homing)."""
    if not default_elf().is_file():
        pytest.fail(f"{default_elf()} missing: run `make -C firmware`")
    with SimavrDevice(speed=0, start_x_um=3000, start_y_um=3000) as dev:
        yield dev


@pytest.fixture
async def link(firmware: SimavrDevice) -> AsyncIterator[RawLink]:
    """A protocol link to the firmware, connected as PROTOCOL.md section 6 says."""
    link = RawLink(firmware.port)
    await link.open()
    link.write(b"\x18\n")
    hello = await link.request("HELLO", timeout=5)
    assert hello.kind == "ok", hello
    yield link
    await link.close()


async def ok(link: RawLink, verb: str, *args: str, timeout: float = 20.0) -> Reply:
    reply = await link.request(verb, *args, timeout=timeout)
    assert reply.kind == "ok", (verb, args, reply)
    return reply


async def test_homing_stops_where_the_modelled_switch_closes(
    firmware: SimavrDevice, link: RawLink
) -> None:
    await ok(link, "HOME", "AXES=XY")
    car = firmware.client.request("carriage")
    assert car["x_um"] == 0.0 and car["y_um"] == 0.0
    assert car["x_limit"] is True and car["y_limit"] is True


async def test_move_pulses_equal_the_commanded_distance(
    firmware: SimavrDevice, link: RawLink
) -> None:
    await ok(link, "CFG", "K=SETTLE", "V=0")
    await ok(link, "HOME", "AXES=XY")
    before = firmware.steps()
    reply = await ok(link, "MOVE", "X=123450", "Y=20000")
    after = firmware.steps()
    assert reply.fields["x"] == "123450" and reply.fields["y"] == "20000"
    assert (after.x.pos - before.x.pos, after.x.neg - before.x.neg) == (123450 / UM_PER_STEP, 0)
    assert (after.y.pos - before.y.pos, after.y.neg - before.y.neg) == (20000 / UM_PER_STEP, 0)
    car = firmware.carriage()
    assert (car.x_um, car.y_um) == (123450.0, 20000.0)
    await ok(link, "MOVE", "X=1000")
    back = firmware.steps()
    assert back.x.neg - after.x.neg == (123450 - 1000) / UM_PER_STEP
    assert firmware.carriage().x_um == 1000.0


async def test_shutter_on_interval_matches_the_firmware_timestamps(
    firmware: SimavrDevice, link: RawLink
) -> None:
    reply = await ok(link, "SHUT", "C=4", "D=200")
    t0, t1 = int(reply.fields["t0"]), int(reply.fields["t1"])
    (iv,) = firmware.lights().of("SHUT2")
    assert iv.off_us is not None
    on_for = iv.off_us - iv.on_us
    assert 200_000 <= on_for <= 200_500  # the pin's real on-time
    assert abs(on_for - (t1 - t0)) <= 100  # what the firmware reports of it
    assert firmware.lights().of("SHUT0") == () and firmware.lights().of("SHUT1") == ()


async def test_led_level_is_the_commanded_pwm_level(firmware: SimavrDevice, link: RawLink) -> None:
    await ok(link, "LED", "L=128")
    await ok(link, "LED", "L=7")
    await ok(link, "LED", "L=0")
    assert [i.level for i in firmware.lights().of("LED")] == [128, 7]
    assert firmware.lights().on_now() == ()


async def test_reset_keeps_the_boot_counter_and_the_carriage(
    firmware: SimavrDevice, link: RawLink
) -> None:
    first = await ok(link, "HELLO")
    await ok(link, "HOME", "AXES=X")
    mark = link.mark()
    firmware.reset()
    # Bytes sent before the rebooted firmware enables its UART are lost, as on
    # a board: wait for its BOOT event first.
    await link.wait_for(lambda m: isinstance(m, Event) and m.name == "BOOT", since=mark, timeout=5)
    link.write(b"\x18\n")
    second = await ok(link, "HELLO", timeout=5)
    assert int(second.fields["boot"]) == int(first.fields["boot"]) + 1
    assert second.fields["reset"] == "EXT"
    assert firmware.carriage().x_um == 0.0
