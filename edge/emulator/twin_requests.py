"""The twin's long requests: HOME, MOVE, POL, SHUT, TRIG and SEQ RUN.

Each is a coroutine that drives the rig model on the simulated clock and
returns its reply fields, or raises ``RequestAbortedError``. Motion is planned as
trapezoids (``motion_profile``) and re-planned after a hold; timestamps are
the planned times, so they are exact whatever the event loop's latency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

from edge.emulator.motion_profile import Trapezoid, stopping_distance
from edge.emulator.rig_model import (
    POL_STEPS_PER_REV,
    UM_PER_STEP,
    AxisName,
    AxisRun,
    first_index_step,
)
from edge.emulator.twin_core import RequestAbortedError, TwinCore

HOME_SEEK_UM_S = 50_000
HOME_BACKOFF_UM = 2_000
HOME_APPROACH_UM_S = 2_000
POL_VMAX_DEG_S = 180.0
POL_ACCEL_DEG_S2 = 720.0
POL_HOME_DEG_S = 90.0
POL_BACKLASH_DEG = 2.0
STEPS_PER_DEG = POL_STEPS_PER_REV / 360.0


@dataclass(frozen=True)
class AxisGoal:
    """Where one axis should go: a target carriage step, its speed and acceleration.

    ``stop_at_switch`` cuts the run when the axis's switch (min switch, or the
    polarizer's index) becomes active: a homing seek.
    """

    target: int
    vmax: float  # steps/s
    accel: float  # steps/s²
    stop_at_switch: bool = False


class TwinRequests(TwinCore):
    """Long-request coroutines of the twin firmware."""

    # ------------------------------------------------------------ motion engine

    def _switch_distance(self, axis: AxisName, start: int, direction: int) -> float:
        """Steps from ``start`` until the axis's switch becomes active, moving ``direction``."""
        if axis == "pol":
            return float(first_index_step(start) - start) if direction > 0 else math.inf
        forced = self.rig.forced_limit["X" if axis == "x" else "Y"]
        if forced is not None:
            return 0.0 if forced else math.inf
        return float(max(0, start)) if direction < 0 else math.inf

    async def drive(self, goals: dict[AxisName, AxisGoal], t_start: float | None = None) -> float:
        """Run the axes to their goals together; return the emulator time they stopped.

        A hold decelerates them, waits for resume and re-plans; an abort
        decelerates (stop, heartbeat) or finds them already stopped (e-stop,
        limit) and raises ``RequestAbortedError``, as does one that came
        before they started.
        """
        t = self.clock.now() if t_start is None else t_start
        while True:
            if self.abort is not None:
                # An e-stop as the request began (before its task ran) hard-stopped
                # nothing of ours: start nothing, or these runs would be left going.
                raise RequestAbortedError(self.abort.code)
            runs: dict[AxisName, AxisRun] = {}
            for name, goal in goals.items():
                ax = self.rig.axis(name)
                start = ax.step_at(t)
                delta = goal.target - start
                if delta == 0:
                    continue
                direction = 1 if delta > 0 else -1
                stop_after = (
                    self._switch_distance(name, start, direction)
                    if goal.stop_at_switch
                    else math.inf
                )
                run = AxisRun(
                    t, start, direction, Trapezoid(abs(delta), goal.vmax, goal.accel), stop_after
                )
                ax.start(run)
                runs[name] = run
            if not runs:
                return t
            if await self.sleep_until(
                partial(_latest_end, tuple(runs.values())), wake_on_hold=True
            ):
                t_end = _latest_end(tuple(runs.values()))
                for name in runs:
                    self.rig.axis(name).settle(t_end)
                return t_end
            t_stop = self._decelerate(runs, goals, self.clock.now())
            if self.abort is not None and not self.abort.decelerate:
                raise RequestAbortedError(self.abort.code)  # already stopped hard
            await self.clock.sleep_until(t_stop)
            for name in runs:
                self.rig.axis(name).settle(t_stop)
            if self.abort is not None:
                raise RequestAbortedError(self.abort.code)
            await self.hold_point()
            t = self.clock.now()

    def _decelerate(
        self, runs: dict[AxisName, AxisRun], goals: dict[AxisName, AxisGoal], t: float
    ) -> float:
        """Replace the runs by decelerations from their speed at ``t``; return when all stop."""
        t_stop = t
        for name, run in runs.items():
            ax = self.rig.axis(name)
            if ax.run is not run:  # already stopped hard (e-stop, limit)
                continue
            v = ax.speed_at(t)
            ax.settle(t)
            a = goals[name].accel
            dist = min(stopping_distance(v, a), float(abs(goals[name].target - ax.carriage_step)))
            if v <= 0 or dist <= 0:
                continue
            decel = AxisRun(
                t, ax.carriage_step, run.direction, Trapezoid(dist, v, a, v0=v), run.stop_after
            )
            ax.start(decel)
            t_stop = max(t_stop, decel.end_time())
        return t_stop

    def straight_line(
        self, targets: dict[AxisName, int], vmax: float, accel: float
    ) -> dict[AxisName, AxisGoal]:
        """Goals for a coordinated straight move: path speed ``vmax``, path accel ``accel``."""
        t = self.clock.now()
        deltas = {n: abs(tg - self.rig.axis(n).step_at(t)) for n, tg in targets.items()}
        length = math.hypot(*deltas.values()) if deltas else 0.0
        goals: dict[AxisName, AxisGoal] = {}
        for name, target in targets.items():
            share = deltas[name] / length if length else 1.0
            if share > 0:
                goals[name] = AxisGoal(target, vmax * share, accel * share)
        return goals

    def _cfg_steps(self) -> tuple[float, float]:
        """(vmax, accel) of X/Y from CFG, in steps/s and steps/s²."""
        return self.b.cfg["vmax"] / UM_PER_STEP, self.b.cfg["accel"] / UM_PER_STEP

    # ------------------------------------------------------------ HOME

    async def home(self, axes: str) -> dict[str, object]:
        """HOME: X and Y together (seek, back off, approach), then P (index)."""
        _, accel = self._cfg_steps()
        seek, backoff = HOME_SEEK_UM_S / UM_PER_STEP, round(HOME_BACKOFF_UM / UM_PER_STEP)
        approach = HOME_APPROACH_UM_S / UM_PER_STEP
        xy: list[AxisName] = [n for n in ("x", "y") if n.upper() in axes]
        for n in xy:
            self.b.homed.discard(n.upper())
        if xy:
            t = self.clock.now()
            closed = [n for n in xy if self.rig.limit_closed("X" if n == "x" else "Y", t)]
            if closed:
                await self.drive(
                    {
                        n: AxisGoal(self.rig.axis(n).step_at(t) + backoff, seek, accel)
                        for n in closed
                    }
                )
            await self._seek({n: self._travel(n) for n in xy}, seek, accel)
            t = self.clock.now()
            await self.drive(
                {n: AxisGoal(self.rig.axis(n).step_at(t) + backoff, seek, accel) for n in xy}
            )
            await self._seek({n: 2 * backoff for n in xy}, approach, accel)
            for n in xy:
                self.b.zero[n] = self.rig.axis(n).carriage_step
                self.b.homed.add(n.upper())
        if "P" in axes:
            self.b.homed.discard("P")
            rate = POL_HOME_DEG_S * STEPS_PER_DEG
            start = self.rig.pol.step_at(self.clock.now())
            limit = round(POL_STEPS_PER_REV * 1.05)
            await self.drive(
                {"pol": AxisGoal(start + limit, rate, POL_ACCEL_DEG_S2 * STEPS_PER_DEG, True)}
            )
            if not self.rig.index_active(self.clock.now()):
                raise RequestAbortedError(13)
            self.b.zero["pol"] = self.rig.pol.carriage_step
            self.b.homed.add("P")
        return {
            "x": self.x_um(),
            "y": self.y_um(),
            "pol": self.pol_mdeg(),
            "homed": self.homed_word(),
        }

    def _travel(self, axis: AxisName) -> int:
        soft = self.b.cfg["soft_x" if axis == "x" else "soft_y"]
        return math.ceil(soft * 1.05 / UM_PER_STEP)

    async def _seek(self, spans: dict[AxisName, int], rate: float, accel: float) -> None:
        """Move each axis down by up to its span, stopping at its min switch; E13 if not found."""
        t = self.clock.now()
        axes = list(spans)
        goals = {
            n: AxisGoal(self.rig.axis(n).step_at(t) - spans[n], rate, accel, True) for n in axes
        }
        await self.drive(goals)
        t = self.clock.now()
        for n in axes:
            if not self.rig.limit_closed("X" if n == "x" else "Y", t):
                raise RequestAbortedError(13)

    # ------------------------------------------------------------ MOVE / POL

    async def move(self, x_um: int | None, y_um: int | None, f: int | None) -> dict[str, object]:
        """MOVE: a straight coordinated move, then the settle time."""
        vmax, accel = self._cfg_steps()
        if f is not None:
            vmax = min(vmax, f / UM_PER_STEP)
        targets: dict[AxisName, int] = {}
        if x_um is not None:
            targets["x"] = self.b.zero.get("x", 0) + round(x_um / UM_PER_STEP)
        if y_um is not None:
            targets["y"] = self.b.zero.get("y", 0) + round(y_um / UM_PER_STEP)
        t_end = await self.drive(self.straight_line(targets, vmax, accel))
        if not await self.sleep_until(t_end + self.b.cfg["settle"] / 1000, wake_on_hold=False):
            raise RequestAbortedError(self.abort.code if self.abort else 12)
        await self.hold_point()
        return {"x": self.x_um(), "y": self.y_um()}

    async def turn_pol(self, mdeg: int, t_start: float | None = None) -> float:
        """Turn the polarizer to ``mdeg`` with the backlash rule; return when it is there."""
        target = self.b.zero.get("pol", 0) + round(mdeg * STEPS_PER_DEG / 1000)
        t = self.clock.now() if t_start is None else t_start
        rate, accel = POL_VMAX_DEG_S * STEPS_PER_DEG, POL_ACCEL_DEG_S2 * STEPS_PER_DEG
        if target < self.rig.pol.step_at(t):
            under = target - round(POL_BACKLASH_DEG * STEPS_PER_DEG)
            t = await self.drive({"pol": AxisGoal(under, rate, accel)}, t)
        return await self.drive({"pol": AxisGoal(target, rate, accel)}, t)

    # ------------------------------------------------------------ SHUT / TRIG

    async def expose(self, mask: int, d_ms: int, *, trigger: bool, t0: float) -> float:
        """Open the shutter (or trigger) lines of ``mask`` at ``t0`` for ``d_ms``; return t1."""
        name = "TRIG" if trigger else "SHUT"
        if trigger:
            self.set_cams(shut=self.b.cam_shut, trig=self.b.cam_trig | mask, t=t0)
        else:
            self.set_cams(shut=self.b.cam_shut | mask, trig=self.b.cam_trig, t=t0)
        self.event(name, t0, cam=mask, on=1)
        t1 = t0 + d_ms / 1000
        if not await self.sleep_until(t1, wake_on_hold=False):
            assert self.abort is not None
            raise RequestAbortedError(self.abort.code)
        forced_off = (self.b.cam_trig if trigger else self.b.cam_shut) & mask != mask
        if trigger:
            self.set_cams(shut=self.b.cam_shut, trig=self.b.cam_trig & ~mask, t=t1)
        else:
            self.set_cams(shut=self.b.cam_shut & ~mask, trig=self.b.cam_trig, t=t1)
        if not forced_off:
            self.event(name, t1, cam=mask, on=0)
        return t1

    # ------------------------------------------------------------ SEQ RUN

    async def run_sequence(self, req_id: int) -> dict[str, object]:
        """SEQ RUN: each step on the twin's own clock, then all lights off."""
        steps = list(self.b.sequence)
        t = self.clock.now()
        t_begin = t
        for i, step in enumerate(steps):
            if self.b.hold:
                await self.hold_point()
                t = max(t, self.clock.now())
            if self.abort is not None:
                raise RequestAbortedError(self.abort.code)
            assert self.running is not None
            self.running.step_index = i
            op, args = step[0], dict(a.split("=", 1) for a in step[1:])
            self.event("STEP", t, i=i, op=op, req=req_id)
            if op == "POL":
                t = await self.turn_pol(_mdeg(args["A"]), t)
                self.event("POL", t, a=self.pol_mdeg(t))
            elif op == "LED":
                self.set_led(int(args["L"]), "SEQ", t)
            elif op == "PROJ":
                self.set_proj(int(args["ON"]), "SEQ", t)
            elif op in ("SHUT", "TRIG"):
                t = await self.expose(
                    int(args["C"]), int(args.get("D", "100")), trigger=op == "TRIG", t0=t
                )
            elif op == "WAIT":
                t += int(args["D"]) / 1000
                if not await self.sleep_until(t, wake_on_hold=False):
                    assert self.abort is not None
                    raise RequestAbortedError(self.abort.code)
        self.lights_off("SEQ", t)
        led_us = self._on_time_us("LED", t_begin, t)
        proj_us = self._on_time_us("PROJ", t_begin, t)
        return {"n": len(steps), "led_ms": led_us // 1000, "proj_ms": proj_us // 1000}

    def _on_time_us(self, src: str, t0: float, t1: float) -> int:
        a, b = self.clock.emu_us(t0), self.clock.emu_us(t1)
        total = 0
        for rec in self.rig.lights.records:
            if rec.src != src:
                continue
            end = b if rec.off_us is None else min(rec.off_us, b)
            total += max(0, end - max(rec.on_us, a))
        return total


def _latest_end(runs: tuple[AxisRun, ...]) -> float:
    """When the last of ``runs`` stops (re-read after a seek was cut short)."""
    return max(r.end_time() for r in runs)


def _mdeg(text: str) -> int:
    whole, _, frac = text.partition(".")
    return int(whole) * 1000 + int((frac + "000")[:3])
