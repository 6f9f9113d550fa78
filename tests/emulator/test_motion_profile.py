"""The twin's trapezoidal profiles: ends where asked, never exceeds its limits."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from edge.emulator.motion_profile import Trapezoid, stopping_distance

distances = st.floats(min_value=1, max_value=200_000)
speeds = st.floats(min_value=100, max_value=20_000)
accels = st.floats(min_value=1_000, max_value=400_000)


@given(distances, speeds, accels)
def test_profile_reaches_distance_at_rest(d: float, v: float, a: float) -> None:
    """At its duration the profile has covered the distance and stands still."""
    p = Trapezoid(d, v, a)
    assert math.isclose(p.position(p.duration), d, rel_tol=1e-9, abs_tol=1e-6)
    assert abs(p.speed(p.duration)) <= 1e-9 * v


@given(distances, speeds, accels, st.floats(min_value=0, max_value=1))
def test_profile_respects_speed_and_time_at_inverts(d: float, v: float, a: float, f: float) -> None:
    """Speed never exceeds vmax, and time_at(position(t)) gives t back."""
    p = Trapezoid(d, v, a)
    t = f * p.duration
    assert p.speed(t) <= v * (1 + 1e-9)
    s = p.position(t)
    assert math.isclose(p.position(p.time_at(s)), s, rel_tol=1e-7, abs_tol=1e-5)


def test_triangle_when_too_short_to_cruise() -> None:
    """A move shorter than two ramps peaks below vmax at sqrt(a·d)."""
    p = Trapezoid(100.0, 10_000.0, 40_000.0)
    assert math.isclose(p.speed(p.duration / 2), math.sqrt(40_000 * 100), rel_tol=1e-6)


@given(speeds, accels)
def test_deceleration_profile_stops_in_stopping_distance(v: float, a: float) -> None:
    """A stop from v at a covers v²/2a and takes v/a."""
    d = stopping_distance(v, a)
    p = Trapezoid(d, v, a, v0=v)
    assert math.isclose(p.duration, v / a, rel_tol=1e-6)
    assert math.isclose(p.position(p.duration), d, rel_tol=1e-9)
