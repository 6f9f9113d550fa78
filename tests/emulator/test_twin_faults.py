"""Byte-level faults and resets of the twin, seen from the serial port."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest

from edge.conformance.dut import DeviceUnderTest, ensure_homed
from edge.conformance.link import LinkError
from edge.emulator.control import ControlRequestError
from edge.emulator.twin import TwinDevice
from protocol.codec import REALTIME_RESUME, REALTIME_STOP, encode_request
from protocol.codes import RETRANSMIT_AT_ONCE
from protocol.messages import Event, Reply


async def test_hang_overflows_the_64_byte_buffer_and_reports_e15(dut: DeviceUnderTest) -> None:
    """While hung nothing is answered; past 63 buffered bytes input is lost → E15 later.

    As on the firmware, the first line in the buffer is the one voided.
    """
    rig = dut.need_rig()
    rig.fault(hang=True)
    with pytest.raises(LinkError):
        await dut.link.request("PING", timeout=0.3)
    since = dut.link.mark()
    first = encode_request(9001, "PING")  # fits the ring
    dut.link.write(first + encode_request(9002, "STATUS") * 4)  # far past 63 bytes
    await dut.link.quiet(0.2)
    expect_nothing = dut.link.messages(since)
    assert expect_nothing == []
    rig.fault(hang=False)
    r1 = await dut.link.final_reply(9001, since=since, timeout=2.0)
    assert r1.ok
    e15 = await dut.link.wait_for(
        lambda m: isinstance(m, Reply) and m.kind == "err" and m.code == 15, since=since, timeout=2
    )
    assert isinstance(e15, Reply) and e15.id == 0
    dut.link.write(REALTIME_STOP)  # the ring ended inside a line whose rest was lost
    assert (await dut.link.request("PING")).ok


async def _request_with_retries(dut: DeviceUnderTest, verb: str, *args: str) -> Reply:
    """What the edge does (PROTOCOL.md 5): retransmit on timeout and on N0 E1/E2/E4/E15.

    Any other ``N0`` verdict (E3, E5, E6, E7) answers a fragment of a line cut in two
    by a garbled LF or Ctrl-X: it says nothing about our request, so it is ignored
    and our own reply (or the timeout) decides, as in ``edge.device.client``.
    """
    rid = dut.link.new_id()
    line = encode_request(rid, verb, *args)

    def ours_or_retransmit(m: object) -> bool:
        return isinstance(m, Reply) and (
            m.id == rid or (m.id == 0 and m.code in RETRANSMIT_AT_ONCE)
        )

    for _ in range(30):
        since = dut.link.mark()
        dut.link.write(line)
        try:
            r = await dut.link.wait_for(ours_or_retransmit, since=since, timeout=0.15)
        except LinkError:
            continue
        assert isinstance(r, Reply)
        if r.id == rid and r.code == 8:
            dut.link.write(REALTIME_RESUME)  # a garbled byte became '!' (hold)
            continue
        if r.id == rid:
            return r
    raise AssertionError(f"{verb} never got through")


@pytest.mark.parametrize("fault", ["drop", "garble"])
async def test_lossy_link_recovers_with_retransmission(dut: DeviceUnderTest, fault: str) -> None:
    """With 3 % of bytes dropped or garbled both ways, retries get every request through.

    The rig's light log (control channel, not the lossy link) shows the levels
    set in order, each once: no damaged line set another level.
    """
    rig = dut.need_rig()
    # The lossy exchange takes 35-60 s of device time at 10x, past the LED's 30 s
    # maximum on-time: its TIMEOUT switched the LED off, and when that fell between
    # the device running L=12 and STATUS, STATUS read led=0 (the CI flake).
    await dut.ok("CFG", "K=LED_MAX", "V=600000")
    start_us = rig.lights().now_us
    if fault == "drop":
        rig.fault(seed=7, drop=0.03)
    else:
        rig.fault(seed=7, garble=0.03)
    for level in range(1, 13):
        r = await _request_with_retries(dut, "LED", f"L={level}")
        assert r.ok and r.fields == {"led": str(level)}
    rig.fault(drop=0.0, garble=0.0)
    assert dut.link.bad_lines, "a 3 % fault rate over 12 requests left every device line intact"
    dut.link.bad_lines.clear()
    led = [i for i in rig.lights().intervals if i.src == "LED" and i.on_us >= start_us]
    st = await dut.status()
    if fault == "drop":  # dropping bytes cannot make a real-time byte: nothing else acted
        assert [i.level for i in led] == list(range(1, 13))
        assert all(a.off_us == b.on_us for a, b in itertools.pairwise(led))
        assert led[-1].off_us is None
        assert (st["led"], st["state"]) == ("12", "IDLE")
        return
    # A garbled byte can become '!' or Ctrl-X, which carry no CRC (PROTOCOL.md 3):
    # the LED goes off (HOLD or STOP), and '~' after an E8 relights the same level.
    assert [k for k, _ in itertools.groupby(i.level for i in led)] == list(range(1, 13))
    if led[-1].off_us is None:
        assert (st["led"], st["state"]) == ("12", "IDLE")
    else:  # a retry of L=12, answered from the retry memory, held or stopped the device
        assert st["led"] == "0" and st["state"] in ("HOLD", "IDLE")


async def test_reset_mid_move_stops_carriage_and_bumps_boot(dut: DeviceUnderTest) -> None:
    """A reset during a move: no final reply, the carriage stays where it was, boot + 1."""
    rig = dut.need_rig()
    await ensure_homed(dut)
    boot = int((await dut.ok("HELLO")).fields["boot"])
    rid = dut.link.new_id()
    since = dut.link.mark()
    dut.link.write(encode_request(rid, "MOVE", "X=600000"))
    await dut.sleep(1.0)
    rig.reset()
    boot_ev = await dut.link.wait_for(
        lambda m: isinstance(m, Event) and m.name == "BOOT", since=since, timeout=2.0
    )
    assert isinstance(boot_ev, Event) and boot_ev.fields["reset"] == "EXT"
    await dut.link.quiet(0.1)
    assert not [m for m in dut.link.messages(since) if isinstance(m, Reply) and m.id == rid]
    c = rig.carriage()
    assert 10_000 < c.x_um < 600_000
    steps = rig.steps()
    assert abs(steps.x.net * 12.5 - (c.x_um - 20_000)) < 1e-6
    await dut.sleep(0.3)
    assert rig.carriage() == c
    hello = await dut.ok("HELLO")
    assert int(hello.fields["boot"]) == boot + 1


def test_boot_counter_survives_restart_and_reset(tmp_path: Path) -> None:
    """The boot counter lives in the state file, like the Mega's EEPROM."""
    state = tmp_path / "twin-state.json"
    seen = []
    for _ in range(2):
        with TwinDevice(speed=5.0, workdir=tmp_path) as twin:
            seen.append(json.loads(state.read_text())["boot"])
            twin.reset()
            seen.append(json.loads(state.read_text())["boot"])
    assert seen == [1, 2, 3, 4]


def test_control_channel_rejects_bad_requests(twin: TwinDevice) -> None:
    """Unknown commands and ill-typed fields are refused with a reason."""
    with pytest.raises(ControlRequestError, match="unknown cmd 'fly'"):
        twin.client.request("fly")
    with pytest.raises(ControlRequestError, match="probability"):
        twin.client.request("fault", drop=2.0)
    with pytest.raises(ControlRequestError, match="axis"):
        twin.client.request("limit", axis="Z", closed=True)
    assert twin.hello().kind == "twin"
