"""The simavr harness on its own: pins, mechanics, lights, reset and control channel.

These run ``testprog.elf`` (firmware/sim/testprog/), which pulses the pins of
firmware/src/board_pins.h on command, so each expectation follows from what
the program did on the pins, not from the paintscan firmware's logic.
"""

from __future__ import annotations

import json
import random
import socket
from pathlib import Path

import pytest

from edge.emulator.simavr_device import (
    SimavrDevice,
    SimavrNotBuiltError,
    SimavrStartError,
    harness_testprog_elf,
)

from .serial_terminal import Terminal, open_terminal

UM_PER_STEP = 12.5
DEG_PER_STEP = 360 / 9600


def test_counted_step_pulses_equal_the_commanded_steps(
    testprog: SimavrDevice, term: Terminal
) -> None:
    assert term.command("S x 800 30") == "ok steps"
    assert term.command("S x -300 30") == "ok steps"
    assert term.command("S y -120 30") == "ok steps"
    assert term.command("S p 96 30") == "ok steps"
    steps = testprog.steps()
    assert (steps.x.pos, steps.x.neg) == (800, 300)
    assert (steps.y.pos, steps.y.neg) == (0, 120)
    assert (steps.pol.pos, steps.pol.neg) == (96, 0)
    car = testprog.carriage()
    assert car.x_um == 200_000 + 500 * UM_PER_STEP
    assert car.y_um == 200_000 - 120 * UM_PER_STEP
    assert car.pol_deg == pytest.approx(137.0 + 96 * DEG_PER_STEP, abs=1e-9)


def test_step_timing_is_measured_from_the_pin_edges(testprog: SimavrDevice, term: Terminal) -> None:
    testprog.step_stats(clear=True)
    testprog.step_log("X")
    assert term.command("S x 200 40") == "ok steps"
    log = testprog.step_log("X")
    assert log.edges == 200 and log.lost == 0 and log.hz == 16_000_000
    # testprog: 4 us high, then waits period - 4 us on a 2 MHz timer, plus loop overhead.
    us = log.intervals_us()
    assert min(us) >= 40.0 and max(us) < 45.0
    stats = testprog.step_stats()["x"]
    assert stats.n == 200
    assert stats.min_high_us is not None and 4.0 <= stats.min_high_us < 6.5
    assert stats.min_setup_us is not None and stats.min_setup_us >= 2.0
    assert testprog.step_log("X").edges == 0  # handed out once


def test_min_limit_switch_closes_at_zero_and_opens_above(harness_built: None) -> None:
    with SimavrDevice(elf=harness_testprog_elf(), start_x_um=1000, start_y_um=25) as dev:
        term = open_terminal(dev)
        assert term.inputs()["xmin"] == 1  # LOW = closed
        term.command("S x -79 20")
        assert dev.carriage().x_um == 12.5 and term.inputs()["xmin"] == 1
        term.command("S x -1 20")
        assert dev.carriage().x_um == 0 and term.inputs()["xmin"] == 0
        term.command("S x -10 20")
        assert term.inputs()["xmin"] == 0
        term.command("S x 11 20")
        assert dev.carriage().x_um == 12.5 and term.inputs()["xmin"] == 1
        assert term.inputs()["ymin"] == 1
        term.command("S y -2 20")
        assert term.inputs()["ymin"] == 0
        term.close()


def test_carriage_stalls_against_the_hard_stop_behind_the_switch(harness_built: None) -> None:
    with SimavrDevice(elf=harness_testprog_elf(), start_x_um=0) as dev:
        term = open_terminal(dev)
        term.command("S x -300 20")  # the hard stop is 3 mm behind the switch
        r = dev.client.request("carriage")
        assert r["x_um"] == -3000.0
        assert r["stalled"]["x"] == 300 - 240
        assert dev.steps().x.neg == 300
        term.close()


def test_forced_limit_overrides_the_mechanics_until_released(
    testprog: SimavrDevice, term: Terminal
) -> None:
    testprog.force_limit("X", True)
    assert term.inputs()["xmin"] == 0
    testprog.force_limit("X", False)
    assert term.inputs()["xmin"] == 1
    testprog.force_limit("X", None)
    assert term.inputs()["xmin"] == 1  # carriage at 200 mm: open


def test_polarizer_index_is_active_within_a_tenth_of_a_degree(harness_built: None) -> None:
    with SimavrDevice(elf=harness_testprog_elf(), start_pol_deg=359.5) as dev:
        term = open_terminal(dev)
        term.command("S p 10 20")  # 359.875 deg
        assert term.inputs()["index"] == 1  # HIGH = away from the index
        term.command("S p 1 20")  # 359.9125 deg
        assert term.inputs()["index"] == 0
        term.command("S p 6 20")  # 0.1375 deg, across the wrap
        assert dev.carriage().pol_deg == pytest.approx(0.1375, abs=1e-9)
        assert term.inputs()["index"] == 1
        term.command("S p -6 20")
        assert term.inputs()["index"] == 0
        term.close()


def test_estop_input_and_distance_meter_voltages(testprog: SimavrDevice, term: Terminal) -> None:
    assert term.inputs()["estop"] == 0
    testprog.press_estop()
    assert term.inputs()["estop"] == 1  # HIGH = stop
    testprog.release_estop()
    assert term.inputs()["estop"] == 0
    testprog.set_distances(300_000, 550_000)
    i = term.inputs()
    # 0-5 V over 200-600 mm, 10-bit ADC on the 5 V AVCC reference.
    assert abs(i["a3"] - 0.25 * 1023) <= 1
    assert abs(i["a4"] - 0.875 * 1023) <= 1
    testprog.set_distances(100_000, 700_000)  # outside the range: the output saturates
    i = term.inputs()
    assert i["a3"] == 0 and i["a4"] >= 1022


@pytest.mark.parametrize(
    ("name", "src"),
    [("P", "PROJ"), ("S0", "SHUT0"), ("S1", "SHUT1"), ("S2", "SHUT2"), ("T0", "TRIG0"),
     ("T1", "TRIG1"), ("T2", "TRIG2")],
)  # fmt: skip
def test_light_on_interval_has_the_programmed_duration(
    testprog: SimavrDevice, term: Terminal, name: str, src: str
) -> None:
    assert term.command(f"O {name} 25") == "ok light"
    log = testprog.lights()
    assert [i.src for i in log.intervals] == [src]
    (iv,) = log.intervals
    assert iv.level == 1 and iv.off_us is not None
    # 25 timed waits of 1000 us on a 2 MHz timer, plus a few cycles of loop each.
    assert 25_000 <= iv.off_us - iv.on_us <= 25_100
    assert iv.off_us <= log.now_us


def test_led_pwm_level_is_recorded_from_the_compare_register(
    testprog: SimavrDevice, term: Terminal
) -> None:
    term.command("L 128")
    term.command("L 200")
    term.command("L 255")  # full on: PWM disconnected, port bit high
    term.command("L 0")
    leds = testprog.lights().of("LED")
    assert [i.level for i in leds] == [128, 200, 255]
    assert leds[0].off_us == leds[1].on_us  # a duty change is seamless
    # Going to 255 disconnects OC4C before the port bit goes high (as Arduino's
    # analogWrite does): the real pin is low for those few cycles, and so is the record.
    assert leds[1].off_us is not None and 0 <= leds[2].on_us - leds[1].off_us <= 2
    assert all(i.off_us is not None for i in leds)
    term.command("L 64")
    assert testprog.lights().on_now()[0].level == 64


def test_reset_keeps_eeprom_carriage_and_counts_but_restarts_the_clock(
    testprog: SimavrDevice, term: Terminal
) -> None:
    term.command("S x 40 20")
    term.command("L 90")
    before = testprog.now_us()
    testprog.reset()
    boot = term.wait_for(r"^boot n=(\d+) mcusr=(\w+)")
    assert boot.group(1) == "2"  # the EEPROM boot counter survived the reset
    assert int(boot.group(2), 16) & 0x02  # EXTRF: reset button
    t = testprog.client.request("time")
    assert t["emu_us"] - t["now_us"] >= before  # the boot clock restarted at the reset
    assert testprog.carriage().x_um == 200_000 + 40 * UM_PER_STEP
    assert testprog.steps().x.pos == 40
    (led,) = testprog.lights().of("LED")
    assert led.off_us is not None  # released pins switch the MOSFET off
    # The inputs are driven again after the reset cleared PINx.
    assert term.inputs()["xmin"] == 1


def test_watchdog_reset_by_the_program_is_a_reset_too(
    testprog: SimavrDevice, term: Terminal
) -> None:
    assert term.command("W") == "ok reset"
    boot = term.wait_for(r"^boot n=(\d+) mcusr=(\w+)")
    assert boot.group(1) == "2" and int(boot.group(2), 16) & 0x08  # WDRF
    assert testprog.client.request("time")["resets"] == 1
    assert term.inputs()["xmin"] == 1


def test_two_harnesses_run_at_once_without_clashing(harness_built: None) -> None:
    with (
        SimavrDevice(elf=harness_testprog_elf()) as a,
        SimavrDevice(elf=harness_testprog_elf(), start_x_um=5000) as b,
    ):
        assert a.port != b.port and a.control_path != b.control_path
        ta, tb = open_terminal(a), open_terminal(b)
        ta.command("S x 10 20")
        tb.command("S x -7 20")
        assert (a.steps().x.pos, a.steps().x.neg) == (10, 0)
        assert (b.steps().x.pos, b.steps().x.neg) == (0, 7)
        assert b.carriage().x_um == 5000 - 7 * UM_PER_STEP
        assert a.hello().pty == a.port and b.hello().pty == b.port
        ports = [Path(a.port), Path(b.port)]
        ta.close()
        tb.close()
    assert not any(p.exists() for p in ports)  # links and folders are removed


def _raw(dev: SimavrDevice, payload: bytes, replies: int) -> list[dict[str, object]]:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(10)
        s.connect(str(dev.control_path))
        s.sendall(payload)
        buf = b""
        while buf.count(b"\n") < replies:
            chunk = s.recv(65536)
            assert chunk, "harness closed the control connection"
            buf += chunk
    return [json.loads(line) for line in buf.splitlines()]


def test_malformed_control_lines_get_errors_and_break_nothing(testprog: SimavrDevice) -> None:
    bad = [
        b"not json",
        b'{"cmd":',
        b'{"cmd":"steps","x":[1,2]}',
        b'{"cmd":"steps","cmd":"time"}',
        b"\xff\xfe\x00binary",
        b'{"cmd":"estop","on":"yes"}',
        b'{"cmd":"limit","axis":"Z","closed":true}',
        b'{"cmd":"distance"}',
        b'{"cmd":"nope"}',
        b'{"cmd":"fault","drop":0.5}',
        b"{" + b'"k":1,' * 2000 + b"}",  # longer than the 4 KiB line limit
        b'{"cmd":"hello"}',
    ]
    replies = _raw(testprog, b"\n".join(bad) + b"\n", len(bad))
    assert [r["ok"] for r in replies] == [False] * (len(bad) - 1) + [True]
    errors = [str(r.get("error")) for r in replies]
    assert errors[8] == "unknown cmd 'nope'"
    assert errors[9].startswith("unsupported:")
    assert errors[10] == "request line too long"
    assert replies[-1]["kind"] == "simavr"
    assert testprog.steps().x.pos == 0


def test_missing_builds_name_the_make_command(tmp_path: Path) -> None:
    with pytest.raises(SimavrNotBuiltError, match=r"make -C firmware/sim"):
        SimavrDevice(harness=tmp_path / "nope", elf=harness_testprog_elf()).start()
    with pytest.raises(SimavrNotBuiltError, match=r"make -C firmware`"):
        SimavrDevice(elf=tmp_path / "paintscan.elf").start()


def test_a_file_that_is_not_an_elf_is_refused(harness_built: None, tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.elf"
    bogus.write_text("not an ELF\n")
    with pytest.raises(SimavrStartError, match="not a loadable AVR ELF"):
        SimavrDevice(elf=bogus).start()


def test_mutated_control_lines_each_get_one_reply_and_never_crash(
    testprog: SimavrDevice,
) -> None:
    rng = random.Random(20261214)
    seeds = [
        b'{"cmd":"hello"}',
        b'{"cmd":"estop","on":false}',
        b'{"cmd":"limit","axis":"X","closed":null}',
        b'{"cmd":"distance","d1_um":1e5,"d2_um":-3}',
        b'{"cmd":"step_log","axis":"POL","clear":false}',
        b'{"cmd":"step_stats","clear":true}',
        b'{"cmd":"lights"}',
        b'{"cmd":"\\u0041\\"x"}',
    ]

    def mutate(line: bytes) -> bytes:
        b = bytearray(line)
        for _ in range(rng.randint(1, 6)):
            op = rng.randrange(3)
            if op == 0 and b:
                b[rng.randrange(len(b))] = rng.randrange(256)
            elif op == 1:
                b.insert(rng.randrange(len(b) + 1), rng.randrange(256))
            elif b:
                del b[rng.randrange(len(b))]
        out = bytes(b).replace(b"\n", b"#")
        return out if out else b"#"

    lines = [mutate(rng.choice(seeds)) for _ in range(3000)]
    replies = _raw(testprog, b"\n".join(lines) + b"\n", len(lines))
    assert len(replies) == len(lines)
    assert all(isinstance(r["ok"], bool) for r in replies)
    assert testprog.hello().kind == "simavr"
    assert testprog.returncode is None
