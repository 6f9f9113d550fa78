"""Highest clean step rate of the real firmware in simavr, one axis and two at once.

Runs ``firmware/build/paintscan.elf`` in the simavr harness, commands moves
at increasing speeds (``CFG vmax``, at the highest ``accel``), and judges each
from the step-pin edges that the harness timestamps in simulated CPU cycles
(so the host's speed does not matter):

- **no missed steps**: the rising edges counted equal the commanded distance;
- **at the commanded rate**: over the cruise (the middle half of the move) the
  mean rate is within 1 % of the commanded rate;
- **regular**: no cruise interval is more than 25 % off the commanded period
  (a late or early edge of that size is a quarter of a microstep period; a
  1/16-microstepped motor loses sync only past about one full step, 16 of
  them, so this also rules out anything that could look like a skipped or
  doubled step), and the standard deviation stays under 5 % of the period;
- **drivable pulses**: high and low times at least 1 µs (A4988/DRV8825 need
  1 µs / 1.9 µs; 1 µs is the A4988 figure).

Targets (issue 2): >= 20 kHz on one axis, >= 10 kHz on each of two axes at
once. The figures of the slowest rate of the sweep are the baseline measured
in the same run. Everything here is simulated. Usage::

    .venv/bin/python bench/step_rate.py [--speed 0] [--elf PATH]
"""

from __future__ import annotations

import argparse
import asyncio
import math
import statistics
import sys
from dataclasses import dataclass

from edge.conformance.link import RawLink
from edge.emulator.simavr_device import SimavrDevice, StepLog

UM_PER_STEP = 12.5
ACCEL_UM_S2 = 5_000_000  # the highest CFG accel
VMAX_CAP_UM_S = 250_000  # the highest CFG vmax
MOVE_UM = 100_000  # 8000 steps: the ramps take < 15 % of it at 20 kHz
ORIGIN_UM = 10_000
TARGET_ONE_HZ = 20_000
TARGET_TWO_HZ = 10_000
MIN_PULSE_US = 1.0


class BenchError(Exception):
    """The device did not do what the benchmark needs."""


@dataclass(frozen=True)
class AxisRun:
    """One axis's pulses during one move."""

    commanded_hz: float
    expected_steps: int
    counted_steps: int
    cruise_hz: float
    worst_dev: float  # largest |interval - commanded| / commanded over the cruise
    worst_us: float  # the same in µs
    p99_dev: float  # 99th percentile of |interval - commanded| / commanded
    jitter_us: float  # standard deviation of the cruise intervals
    min_high_us: float
    min_low_us: float

    @property
    def clean(self) -> bool:
        """No missed steps, at the commanded rate, drivable pulses."""
        return (
            self.counted_steps == self.expected_steps
            and abs(self.cruise_hz - self.commanded_hz) <= 0.01 * self.commanded_hz
            and self.worst_dev <= 0.25
            and self.jitter_us <= 0.05 * 1e6 / self.commanded_hz
            and self.min_high_us >= MIN_PULSE_US
            and self.min_low_us >= MIN_PULSE_US
        )


def analyse(log: StepLog, commanded_hz: float, expected: int, high: float, low: float) -> AxisRun:
    """Judge one axis's rising-edge log against the commanded cruise rate."""
    us = log.intervals_us()
    if log.edges < 8:
        raise BenchError(f"axis {log.axis}: only {log.edges} step edges logged")
    cruise = us[len(us) // 4 : 3 * len(us) // 4]
    period = 1e6 / commanded_hz
    devs = sorted(abs(c - period) for c in cruise)
    return AxisRun(
        commanded_hz=commanded_hz,
        expected_steps=expected,
        counted_steps=log.edges + log.lost,
        cruise_hz=1e6 / statistics.fmean(cruise),
        worst_dev=devs[-1] / period,
        worst_us=devs[-1],
        p99_dev=devs[int(0.99 * (len(devs) - 1))] / period,
        jitter_us=statistics.pstdev(cruise),
        min_high_us=high,
        min_low_us=low,
    )


async def request_ok(link: RawLink, verb: str, *args: str, timeout: float = 5.0) -> dict[str, str]:
    """Send a request; return its reply fields, or raise on ``err``."""
    reply = await link.request(verb, *args, timeout=timeout)
    if reply.kind != "ok":
        raise BenchError(f"{verb} {' '.join(args)} failed: E{reply.code} {reply.fields}")
    return reply.fields


async def one_move(
    dev: SimavrDevice, link: RawLink, axes: str, per_axis_hz: float, target_um: int
) -> list[AxisRun]:
    """Move ``axes`` ("X" or "XY") to ``target_um`` with every moving axis at ``per_axis_hz``."""
    n_axes = len(axes)
    vmax = per_axis_hz * UM_PER_STEP * math.sqrt(n_axes)  # path speed; equal legs
    await request_ok(link, "CFG", "K=VMAX", f"V={round(vmax)}")
    for a in axes:
        dev.step_log(a)  # mark everything so far as read
    dev.step_stats(clear=True)
    before = dev.steps()
    await request_ok(link, "MOVE", *(f"{a}={target_um}" for a in axes), timeout=10.0)
    after = dev.steps()
    stats = dev.step_stats()
    runs = []
    for a in axes:
        name = a.lower()
        b, c = getattr(before, name), getattr(after, name)
        moved = (c.pos - b.pos) + (c.neg - b.neg)
        st = stats[name]
        # The firmware rounds the path rate down to whole steps/s.
        commanded = math.floor(vmax / UM_PER_STEP) / math.sqrt(n_axes)
        expected = round(MOVE_UM / UM_PER_STEP)
        runs.append(
            analyse(
                dev.step_log(a),
                commanded,
                expected,
                st.min_high_us or 0.0,
                st.min_low_us or 0.0,
            )
        )
        if moved != runs[-1].counted_steps:
            raise BenchError(f"axis {a}: step counter {moved} != edge log {runs[-1].counted_steps}")
    return runs


async def sweep(dev: SimavrDevice, axes: str, rates: list[float]) -> list[tuple[float, AxisRun]]:
    """Run the moves of one sweep; returns (rate, worst axis) per rate."""
    link = RawLink(dev.port)
    await link.open()
    try:
        link.write(b"\x18\n")
        await asyncio.sleep(0.2)
        await request_ok(link, "HELLO")
        await request_ok(link, "CFG", "K=ACCEL", f"V={ACCEL_UM_S2}")
        await request_ok(link, "CFG", "K=SETTLE", "V=0")
        await request_ok(link, "HOME", "AXES=" + axes, timeout=30.0)
        await request_ok(link, "MOVE", *(f"{a}={ORIGIN_UM}" for a in axes), timeout=10.0)
        out = []
        there = False
        for hz in rates:
            target = ORIGIN_UM if there else ORIGIN_UM + MOVE_UM
            runs = await one_move(dev, link, axes, hz, target)
            there = not there
            worst = min(runs, key=lambda r: (r.clean, -r.worst_dev))
            out.append((hz, worst))
        return out
    finally:
        await link.close()


def report(title: str, rows: list[tuple[float, AxisRun]], target: float) -> float:
    """Print one sweep's table; return the highest clean rate."""
    print(f"\n{title}")
    print(
        f"{'cmd kHz':>8} {'cruise kHz':>10} {'steps':>11} {'worst dev':>15} {'p99 dev':>7} "
        f"{'jitter us':>9} {'high us':>7} {'low us':>7}  clean"
    )
    best = 0.0
    for hz, r in rows:
        print(
            f"{hz / 1e3:8.2f} {r.cruise_hz / 1e3:10.3f} "
            f"{r.counted_steps:5d}/{r.expected_steps:<5d} "
            f"{100 * r.worst_dev:6.2f}% ({r.worst_us:5.2f} us) {100 * r.p99_dev:6.2f}% "
            f"{r.jitter_us:9.3f} {r.min_high_us:7.2f} "
            f"{r.min_low_us:7.2f}  {'yes' if r.clean else 'NO'}"
        )
        if r.clean:
            best = max(best, r.cruise_hz)  # what the pins did, not what was asked
    base_hz, base = rows[0]
    top = rows[-1][1]
    print(
        f"highest clean rate (measured cruise): {best / 1e3:.3f} kHz per axis;"
        f" target {target / 1e3:.0f} kHz; ratio {best / target:.3f}"
    )
    print(
        f"cruise jitter at the top rate {top.jitter_us:.3f} us vs baseline"
        f" ({base_hz / 1e3:.0f} kHz) {base.jitter_us:.3f} us"
    )
    return best


def main() -> int:
    """Run both sweeps and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--speed", type=float, default=0.0, help="harness speed (0 = unthrottled)")
    ap.add_argument("--elf", default=None, help="firmware ELF (default firmware/build)")
    args = ap.parse_args()
    one_rates = [2_000.0, 5_000.0, 10_000.0, 15_000.0, 20_000.0]
    two_cap = VMAX_CAP_UM_S / UM_PER_STEP / math.sqrt(2)
    two_rates = [2_000.0, 5_000.0, 10_000.0, 12_500.0, math.floor(two_cap)]
    print("step_rate: real firmware in simavr (SIMULATED pins, simulated-time edges)")
    with SimavrDevice(elf=args.elf, speed=args.speed, start_x_um=3000, start_y_um=3000) as dev:
        one = asyncio.run(sweep(dev, "X", one_rates))
    with SimavrDevice(elf=args.elf, speed=args.speed, start_x_um=3000, start_y_um=3000) as dev:
        two = asyncio.run(sweep(dev, "XY", two_rates))
    best_one = report("one axis (X)", one, TARGET_ONE_HZ)
    best_two = report("two axes at once (X and Y, equal legs)", two, TARGET_TWO_HZ)
    # Rates come from mean intervals of whole timer ticks: compare to 0.1 Hz.
    ok = round(best_one, 1) >= TARGET_ONE_HZ and round(best_two, 1) >= TARGET_TWO_HZ
    print(f"\ntargets met: {'yes' if ok else 'no'}")
    print(
        "note: CFG vmax caps the path speed at 250000 um/s = 20 kHz on one axis and"
        f" {two_cap / 1e3:.2f} kHz per axis on a diagonal; faster rates cannot be commanded."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
