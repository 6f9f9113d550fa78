"""The simulated rig's mechanics and light outputs, as the twin drives them.

This is the twin's counterpart of the simavr harness's pin model
(docs/emulator-control.md): step pulses counted per axis and direction, the
carriage position they produce, the min switches and the polarizer's index
sensor, the e-stop input, the distance meters, and a log of every light
on-interval. Everything here is simulated.

Axis motion is a sequence of ``AxisRun``: a trapezoid from a start step in one
direction. The step count of a run at time t is the integer part of the
profile's position, so pulses are counted exactly as a step generator would
emit them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from edge.emulator.motion_profile import Trapezoid

STEPS_PER_MM = 80
UM_PER_STEP = 1000.0 / STEPS_PER_MM  # 12.5
POL_STEPS_PER_REV = 9600
POL_INDEX_HALF_WIDTH_DEG = 0.1

AxisName = Literal["x", "y", "pol"]


@dataclass
class AxisRun:
    """One monotonic run of an axis: ``direction`` ±1 from ``start_step`` at ``t0`` (sim s)."""

    t0: float
    start_step: int
    direction: int
    profile: Trapezoid
    stop_after: float = math.inf  # steps; the run is cut there (a switch, a hard stop)

    def steps_done(self, t: float) -> int:
        """Whole steps emitted by time ``t`` (sim s)."""
        s = min(self.profile.position(t - self.t0), self.stop_after, self.profile.distance)
        return math.floor(s + 1e-6)

    def end_time(self) -> float:
        """Sim time at which the run has emitted its last step and stopped."""
        if math.isinf(self.stop_after) or self.stop_after >= self.profile.distance:
            return self.t0 + self.profile.duration
        return self.t0 + self.profile.time_at(self.stop_after)


@dataclass
class Axis:
    """One stepper: pulse counters and the run in progress.

    ``carriage_step`` is the mechanical truth (steps from the min switch, or
    from the index for the polarizer); the controller's own belief lives in
    the twin's firmware model, not here.
    """

    name: AxisName
    carriage_step: int
    pos_pulses: int = 0
    neg_pulses: int = 0
    run: AxisRun | None = None

    def step_at(self, t: float) -> int:
        """Carriage step at sim time ``t``, counting the run in progress."""
        if self.run is None:
            return self.carriage_step
        return self.run.start_step + self.run.direction * self.run.steps_done(t)

    def start(self, run: AxisRun) -> None:
        """Begin a run (the previous one must have been settled)."""
        assert self.run is None, "settle the previous run first"
        self.run = run

    def settle(self, t: float) -> int:
        """Account the pulses of the run up to ``t`` and end it; return steps moved."""
        if self.run is None:
            return 0
        n = self.run.steps_done(t)
        if self.run.direction > 0:
            self.pos_pulses += n
        else:
            self.neg_pulses += n
        self.carriage_step = self.run.start_step + self.run.direction * n
        self.run = None
        return n

    def pulses_at(self, t: float) -> tuple[int, int]:
        """(pos, neg) pulses counted up to sim time ``t``."""
        pos, neg = self.pos_pulses, self.neg_pulses
        if self.run is not None:
            n = self.run.steps_done(t)
            if self.run.direction > 0:
                pos += n
            else:
                neg += n
        return pos, neg

    def speed_at(self, t: float) -> float:
        """Speed of the run in progress, steps/s (0 when still)."""
        if self.run is None or t >= self.run.end_time():
            return 0.0
        return self.run.profile.speed(t - self.run.t0)


@dataclass
class LightRecord:
    """One on-interval of one light output, sim µs since the emulator started."""

    src: str
    level: int
    on_us: int
    off_us: int | None = None


@dataclass
class LightLog:
    """Every on-interval of every light since the emulator started."""

    records: list[LightRecord] = field(default_factory=list)
    _open: dict[str, LightRecord] = field(default_factory=dict)

    def set(self, src: str, level: int, t_us: int) -> None:
        """Set ``src`` to ``level`` at ``t_us``; a new level ends one interval, starts another."""
        cur = self._open.get(src)
        if cur is not None and cur.level == level:
            return
        if cur is not None:
            cur.off_us = t_us
            del self._open[src]
        if level > 0:
            rec = LightRecord(src, level, t_us)
            self.records.append(rec)
            self._open[src] = rec

    def level(self, src: str) -> int:
        """Current level of ``src``."""
        cur = self._open.get(src)
        return 0 if cur is None else cur.level


@dataclass
class RigModel:
    """The simulated mechanics, switches, sensors and light outputs of one rig."""

    x: Axis
    y: Axis
    pol: Axis
    lights: LightLog = field(default_factory=LightLog)
    estop_pressed: bool = False
    forced_limit: dict[str, bool | None] = field(default_factory=lambda: {"X": None, "Y": None})
    distance_um: tuple[int, int] = (400_000, 400_000)

    @classmethod
    def at(cls, *, x_um: float, y_um: float, pol_deg: float) -> RigModel:
        """A rig whose carriage starts at the given position."""
        return cls(
            x=Axis("x", round(x_um / UM_PER_STEP)),
            y=Axis("y", round(y_um / UM_PER_STEP)),
            pol=Axis("pol", round(pol_deg * POL_STEPS_PER_REV / 360.0)),
        )

    def axis(self, name: AxisName) -> Axis:
        """The axis called ``name``."""
        return {"x": self.x, "y": self.y, "pol": self.pol}[name]

    def limit_closed(self, axis: Literal["X", "Y"], t: float) -> bool:
        """Min switch state at sim time ``t``: forced, or closed at or below 0 µm."""
        forced = self.forced_limit[axis]
        if forced is not None:
            return forced
        ax = self.x if axis == "X" else self.y
        return ax.step_at(t) <= 0

    def index_active(self, t: float) -> bool:
        """Polarizer index sensor at sim time ``t`` (within ±0.1° of 0° mod 360)."""
        return index_active_at_step(self.pol.step_at(t))

    def carriage_um(self, t: float) -> tuple[float, float, float]:
        """(x µm, y µm, pol degrees in [0, 360)) of the mechanics at sim time ``t``."""
        return (
            self.x.step_at(t) * UM_PER_STEP,
            self.y.step_at(t) * UM_PER_STEP,
            (self.pol.step_at(t) % POL_STEPS_PER_REV) * 360.0 / POL_STEPS_PER_REV,
        )


def index_active_at_step(step: int) -> bool:
    """True if the polarizer at ``step`` is within the index sensor's window."""
    deg = (step % POL_STEPS_PER_REV) * 360.0 / POL_STEPS_PER_REV
    return min(deg, 360.0 - deg) <= POL_INDEX_HALF_WIDTH_DEG + 1e-9


def first_index_step(start_step: int) -> int:
    """First step above ``start_step`` (turning up) at which the index fires."""
    s = start_step + 1
    while not index_active_at_step(s):
        s += 1
    return s
