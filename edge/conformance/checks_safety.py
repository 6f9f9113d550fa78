"""Conformance checks: heartbeat, e-stop, light sequence, polarizer, max on-time, real time.

Light timings are checked twice: from the device's own timestamps (``t=`` of
its events, µs) and, on emulators, from the simulated pins' light log. Both
give durations, so their clocks' origins never matter.
"""

from __future__ import annotations

from edge.conformance.dut import DeviceUnderTest, ensure_homed, expect
from protocol.codec import (
    REALTIME_HOLD,
    REALTIME_RESUME,
    REALTIME_STATUS,
    REALTIME_STOP,
    encode_request,
)
from protocol.messages import Alarm, DeviceMessage, Event, Keepalive, Reply, Status

TOL_US = 1000  # the 1 ms the suite allows between a requested and a reported duration
STEPS_PER_DEG = 9600 / 360
HB_MS = 1000  # long enough that a busy test host does not fall silent by accident


def _events(msgs: list[DeviceMessage], name: str) -> list[Event]:
    return [m for m in msgs if isinstance(m, Event) and m.name == name]


async def check_heartbeat_loss(dut: DeviceUnderTest) -> None:
    """With HB armed and the host silent, lights go off at T and alarm A2 is raised."""
    await dut.ok("LED", "L=100")
    await dut.ok("HB", f"T={HB_MS}")
    since = dut.link.mark()
    dut.link.write(REALTIME_STATUS)  # the last byte the device hears
    st = await dut.link.wait_for(lambda m: isinstance(m, Status), since=since, timeout=1.0)
    al = await dut.link.wait_for(
        lambda m: isinstance(m, Alarm), since=since, timeout=dut.timeout(HB_MS / 1000)
    )
    assert isinstance(st, Status) and isinstance(al, Alarm)
    expect(al.code == 2, f"alarm A{al.code}, want A2")
    silent_us = al.t_us - st.t_us
    hb_us = HB_MS * 1000
    expect(hb_us - TOL_US <= silent_us <= hb_us + 20_000, f"A2 after {silent_us} µs of silence")
    await dut.link.wait_for(
        lambda m: isinstance(m, Event) and m.name == "LIGHT" and m.fields.get("why") == "HB",
        since=since,
        timeout=1.0,
    )
    off = [e for e in _events(dut.link.messages(since), "LIGHT") if e.fields.get("why") == "HB"]
    expect(len(off) == 1 and off[0].fields["src"] == "LED", f"LIGHT events {off}")
    expect(off[0].t_us - st.t_us <= hb_us + 20_000, "LED went off late")
    if dut.rig is not None:
        led = dut.rig.lights().of("LED")
        expect(bool(led) and led[-1].off_us is not None, "LED still on in the light log")
    st2 = await dut.status()
    expect(st2["state"] == "ALARM" and st2["alarm"] == "2" and st2["led"] == "0", f"{st2}")
    r = await dut.request("CLEAR")
    expect(r.ok and r.fields.get("state") == "IDLE", f"CLEAR after A2 gave {r}")
    await dut.ok("HB", "T=0")


async def check_estop(dut: DeviceUnderTest) -> None:
    """E-stop: motion and lights stop at once, A1, CLEAR refused while pressed."""
    rig = dut.need_rig()
    await ensure_homed(dut)
    await dut.ok("MOVE", "X=0", "Y=0", sim_timeout=12.0)
    await dut.ok("LED", "L=255")
    rid = dut.link.new_id()
    since = dut.link.mark()
    dut.link.write(encode_request(rid, "MOVE", "X=800000", "Y=600000"))
    await dut.sleep(0.3)
    rig.estop(True)
    al = await dut.link.wait_for(lambda m: isinstance(m, Alarm), since=since, timeout=2.0)
    assert isinstance(al, Alarm)
    expect(al.code == 1, f"alarm A{al.code}, want A1")
    r = await dut.link.final_reply(rid, since=since, timeout=2.0)
    expect(r.kind == "err" and r.code == 9, f"MOVE ended with {r}, want E9")
    s1 = rig.steps()
    await dut.sleep(0.2)
    expect(rig.steps() == s1, "motors still stepping after the e-stop")
    expect(not rig.lights().on_now(), f"lights on after e-stop: {rig.lights().on_now()}")
    st = await dut.status()
    expect(st["state"] == "ALARM" and st["estop"] == "1" and st["alarm"] == "1", f"{st}")
    expect(st["homed"] == "-" and st["led"] == "0", f"homed/led after e-stop: {st}")
    r = await dut.request("CLEAR")
    expect(r.kind == "err" and r.code == 16, f"CLEAR while pressed gave {r}, want E16")
    r = await dut.request("LED", "L=1")
    expect(r.kind == "err" and r.code == 9, f"LED in ALARM gave {r}, want E9")
    rig.estop(False)
    r = await dut.request("CLEAR")
    expect(r.ok and r.fields.get("state") == "IDLE", f"CLEAR after release gave {r}")


GLOSS_STEPS = (
    ("POL", "A=0"), ("LED", "L=200"), ("SHUT", "C=4", "D=120"), ("LED", "L=0"),
    ("POL", "A=90"), ("LED", "L=200"), ("SHUT", "C=4", "D=80"), ("LED", "L=0"),
)  # fmt: skip


async def check_gloss_sequence(dut: DeviceUnderTest) -> None:
    """A gloss sequence runs on the device clock: exact exposures, known light dose."""
    await ensure_homed(dut)
    await dut.ok("SEQ", "CLR")
    for i, step in enumerate(GLOSS_STEPS, start=1):
        r = await dut.ok("SEQ", *step)
        expect(r.fields.get("n") == str(i), f"SEQ step count {r.fields}")
    log_before = len(dut.rig.lights().intervals) if dut.rig else 0
    rid = dut.link.new_id()
    line = encode_request(rid, "SEQ", "RUN")
    since = dut.link.mark()
    dut.link.write(line)
    r = await dut.link.final_reply(rid, since=since, timeout=dut.timeout(3.0))
    expect(r.ok, f"SEQ RUN failed: {r}")
    msgs = dut.link.messages(since)
    steps = _events(msgs, "STEP")
    expect([s.fields.get("i") for s in steps] == [str(i) for i in range(8)], "STEP indices")
    expect(all(s.fields.get("req") == str(rid) for s in steps), "STEP req= is not the id")
    expect([s.fields.get("op") for s in steps] == [s[0] for s in GLOSS_STEPS], "STEP ops")
    pols = [e.fields.get("a") for e in _events(msgs, "POL")]
    expect(pols == ["0", "90000"], f"POL events {pols}")
    shut = _events(msgs, "SHUT")
    expect([e.fields.get("on") for e in shut] == ["1", "0", "1", "0"], f"SHUT events {shut}")
    for (on, off), want in zip(((shut[0], shut[1]), (shut[2], shut[3])), (120, 80), strict=True):
        expect(abs(off.t_us - on.t_us - want * 1000) <= TOL_US, f"exposure {off.t_us - on.t_us}")
    ts = [m.t_us for m in msgs if isinstance(m, Event)]
    expect(ts == sorted(ts), "event timestamps go backwards")
    leds = [e for e in _events(msgs, "LIGHT") if e.fields.get("src") == "LED"]
    ons = [e for e in leds if e.fields.get("level") != "0"]
    offs = [e for e in leds if e.fields.get("level") == "0"]
    expect(len(ons) == 2 and len(offs) == 2, f"LED events {leds}")
    led_us = sum(b.t_us - a.t_us for a, b in zip(ons, offs, strict=True))
    expect(abs(int(r.fields["led_ms"]) * 1000 - led_us) <= TOL_US, f"led_ms vs events {led_us}")
    for on, sh in zip(ons, (shut[0], shut[2]), strict=True):
        expect(on.t_us <= sh.t_us, "the shutter opened before the LED was on")
    if dut.rig is not None:
        new = dut.rig.lights().intervals[log_before:]
        log_led = [i.off_us - i.on_us for i in new if i.src == "LED" and i.off_us is not None]
        expect(len(log_led) == 2, f"light log LED intervals {log_led}")
        expect(abs(sum(log_led) - led_us) <= TOL_US, f"light log LED {sum(log_led)} µs")
        exp = [i.off_us - i.on_us for i in new if i.src == "SHUT2" and i.off_us is not None]
        expect(len(exp) == 2, f"light log shutter intervals {exp}")
        for got, want in zip(exp, (120_000, 80_000), strict=True):
            expect(abs(got - want) <= TOL_US, f"shutter pin open {got} µs, want {want}")
    # Retry: the stored reply, and the painting is not exposed a second time.
    since = dut.link.mark()
    n_log = len(dut.rig.lights().intervals) if dut.rig else 0
    dut.link.write(line)
    again = await dut.link.final_reply(rid, since=since, timeout=1.0)
    expect(again == r, f"retried SEQ RUN gave {again}")
    expect(not _events(dut.link.messages(since), "STEP"), "retried SEQ RUN ran again")
    if dut.rig is not None:
        expect(len(dut.rig.lights().intervals) == n_log, "retried SEQ RUN lit a light")


async def check_polarizer(dut: DeviceUnderTest) -> None:
    """POL 90, 45, 0, 90: the final approach is always upward (backlash taken up)."""
    rig = dut.need_rig()
    await ensure_homed(dut)
    await dut.ok("POL", "A=0", sim_timeout=3.0)
    for angle, down in ((90, False), (45, True), (0, True), (90, False)):
        b = rig.steps().pol
        r = await dut.ok("POL", f"A={angle}", sim_timeout=3.0)
        expect(r.fields.get("pol") == str(angle * 1000), f"POL reply {r.fields}")
        a = rig.steps().pol
        pos, neg = a.pos - b.pos, a.neg - b.neg
        expect((neg > 0) == down, f"POL {angle}: {neg} downward steps")
        expect(pos > 0, f"POL {angle}: no final upward approach")
        if down:
            expect(neg - pos > 0 and pos >= 1 * STEPS_PER_DEG, f"backlash overshoot {pos}/{neg}")
        c = rig.carriage()
        off = (c.pol_deg - angle + 180.0) % 360.0 - 180.0
        expect(abs(off) <= 0.1 + 1e-6, f"filter at {c.pol_deg}° for {angle}°")


async def check_light_max_on(dut: DeviceUnderTest) -> None:
    """A light left on switches off by itself at its maximum on-time."""
    await dut.ok("CFG", "K=LED_MAX", "V=200")
    since = dut.link.mark()
    await dut.ok("LED", "L=50")
    off = await dut.link.wait_for(
        lambda m: isinstance(m, Event) and m.name == "LIGHT" and m.fields.get("why") == "TIMEOUT",
        since=since,
        timeout=dut.timeout(0.4),
    )
    on = _events(dut.link.messages(since), "LIGHT")[0]
    assert isinstance(off, Event)
    expect(off.fields.get("src") == "LED" and off.fields.get("level") == "0", f"{off}")
    expect(abs(off.t_us - on.t_us - 200_000) <= TOL_US, f"LED on {off.t_us - on.t_us} µs")
    if dut.rig is not None:
        last = dut.rig.lights().of("LED")[-1]
        expect(last.off_us is not None, "LED still on in the light log")
        assert last.off_us is not None
        expect(abs(last.off_us - last.on_us - 200_000) <= TOL_US, "light log LED on-time")
    expect((await dut.status())["led"] == "0", "STATUS still reports the LED on")
    await dut.ok("CFG", "K=LED_MAX", "V=30000")


async def check_realtime(dut: DeviceUnderTest) -> None:
    """Status, hold, resume and stop act at once during a move; position is kept."""
    await ensure_homed(dut)
    await dut.ok("MOVE", "X=0", "Y=0", sim_timeout=12.0)
    rid = dut.link.new_id()
    since = dut.link.mark()
    dut.link.write(encode_request(rid, "MOVE", "X=1000000"))
    await dut.sleep(0.5)
    mark = dut.link.mark()
    dut.link.write(REALTIME_STATUS)
    st = await dut.link.wait_for(lambda m: isinstance(m, Status), since=mark, timeout=1.0)
    assert isinstance(st, Status)
    expect(st.fields.get("state") == "MOVING", f"st during MOVE: {st.fields}")
    mark = dut.link.mark()
    dut.link.write(REALTIME_HOLD)
    await dut.link.wait_for(
        lambda m: isinstance(m, Event) and m.name == "HOLD", since=mark, timeout=1.0
    )
    await dut.sleep(0.6)  # longer than the deceleration from vmax
    ka = await dut.link.wait_for(
        lambda m: isinstance(m, Keepalive) and m.id == rid, since=dut.link.mark(), timeout=2.0
    )
    assert isinstance(ka, Keepalive)
    expect(ka.fields.get("state") == "HOLD", f"keepalive in hold: {ka.fields}")
    steps = dut.rig.steps() if dut.rig else None
    await dut.sleep(0.3)
    if dut.rig is not None:
        expect(dut.rig.steps() == steps, "motors step during a hold")
    mark = dut.link.mark()
    dut.link.write(REALTIME_RESUME)
    await dut.link.wait_for(
        lambda m: isinstance(m, Event) and m.name == "RESUME", since=mark, timeout=1.0
    )
    await dut.sleep(0.3)
    dut.link.write(REALTIME_STOP)
    r = await dut.link.final_reply(rid, since=since, timeout=dut.timeout(1.0))
    expect(r.kind == "err" and r.code == 12, f"MOVE after Ctrl-X ended with {r}, want E12")
    finals = [m for m in dut.link.messages(since) if isinstance(m, Reply) and m.id == rid]
    expect(len(finals) == 1, f"{len(finals)} final replies")
    s = await dut.status()
    expect(s["state"] == "IDLE" and s["homed"] == "XYP", f"status after stop {s}")
    if dut.rig is not None:
        c = dut.rig.carriage()
        expect(abs(c.x_um - int(s["x"])) < 12.5, f"position {s['x']} vs carriage {c.x_um}")
        s1 = dut.rig.steps()
        await dut.sleep(0.2)
        expect(dut.rig.steps() == s1, "motors still stepping after Ctrl-X")
