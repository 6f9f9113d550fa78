"""Trapezoidal motion profiles of one axis, in steps and simulated seconds.

A profile starts at rest (or at ``v0``), accelerates at ``accel`` up to at most
``vmax``, cruises, and decelerates at ``accel`` to rest at ``distance``. It is
evaluated analytically, so the twin never integrates in small time steps and
its timestamps are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Trapezoid:
    """A 1-D trapezoidal (or triangular) profile over ``distance`` steps.

    Parameters
    ----------
    distance
        Path length, steps (≥ 0).
    vmax
        Cruise speed limit, steps/s (> 0).
    accel
        Acceleration and deceleration, steps/s² (> 0).
    v0
        Speed at t = 0, steps/s (0 ≤ v0); the profile decelerates first if
        v0 is too high to stop within ``distance``.
    """

    distance: float
    vmax: float
    accel: float
    v0: float = 0.0

    @property
    def _phases(self) -> tuple[float, float, float, float]:
        """(t_accel, t_cruise, t_decel, v_peak)."""
        d, a, v0 = self.distance, self.accel, self.v0
        if d <= 0:
            return 0.0, 0.0, v0 / a if v0 > 0 else 0.0, v0
        # Peak speed of a triangle from v0 to 0 over d: vp² = a·d + v0²/2.
        vp = min(self.vmax, math.sqrt(a * d + v0 * v0 / 2.0))
        vp = max(vp, v0) if v0 * v0 / (2 * a) <= d else v0
        t_acc = (vp - v0) / a
        d_acc = (vp * vp - v0 * v0) / (2 * a)
        d_dec = vp * vp / (2 * a)
        d_cruise = max(0.0, d - d_acc - d_dec)
        t_cruise = d_cruise / vp if vp > 0 else 0.0
        return t_acc, t_cruise, vp / a, vp

    @property
    def duration(self) -> float:
        """Time to reach ``distance`` and rest, seconds."""
        t_acc, t_cruise, t_dec, _ = self._phases
        return t_acc + t_cruise + t_dec

    def position(self, t: float) -> float:
        """Distance travelled at time ``t`` (s), steps, clamped to the profile."""
        t_acc, t_cruise, t_dec, vp = self._phases
        a, v0 = self.accel, self.v0
        if t <= 0:
            return 0.0
        if t < t_acc:
            return v0 * t + 0.5 * a * t * t
        s_acc = v0 * t_acc + 0.5 * a * t_acc * t_acc
        if t < t_acc + t_cruise:
            return s_acc + vp * (t - t_acc)
        s_cr = s_acc + vp * t_cruise
        td = min(t - t_acc - t_cruise, t_dec)
        return s_cr + vp * td - 0.5 * a * td * td

    def speed(self, t: float) -> float:
        """Speed at time ``t`` (s), steps/s."""
        t_acc, t_cruise, t_dec, vp = self._phases
        if t <= 0:
            return self.v0
        if t < t_acc:
            return self.v0 + self.accel * t
        if t < t_acc + t_cruise:
            return vp
        td = t - t_acc - t_cruise
        return max(0.0, vp - self.accel * td) if td < t_dec else 0.0

    def time_at(self, s: float) -> float:
        """First time (s) at which the distance travelled reaches ``s`` steps.

        Returns ``math.inf`` if the profile never gets that far.
        """
        if s <= 0:
            return 0.0
        if s > self.distance + 1e-9:
            return math.inf
        t_acc, t_cruise, t_dec, vp = self._phases
        a, v0 = self.accel, self.v0
        s_acc = v0 * t_acc + 0.5 * a * t_acc * t_acc
        if s <= s_acc:
            return (-v0 + math.sqrt(v0 * v0 + 2 * a * s)) / a
        s_cr = s_acc + vp * t_cruise
        if s <= s_cr:
            return t_acc + (s - s_acc) / vp
        rest = s - s_cr
        disc = max(0.0, vp * vp - 2 * a * rest)
        return t_acc + t_cruise + min(t_dec, (vp - math.sqrt(disc)) / a)


def stopping_distance(speed: float, accel: float) -> float:
    """Steps needed to stop from ``speed`` steps/s at ``accel`` steps/s²."""
    return speed * speed / (2 * accel)
