"""Closed-form optics against textbook values and the paper's Table 2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from processing.virtual_rig import (
    brewster_angle_rad,
    fresnel_rs_rp,
    malus_transmission,
    nominal_rig,
)
from processing.virtual_rig.optics import (
    ggx_slope_probability_in_polygon,
    polygon_vector_irradiance,
)

N_AVG = 1.495


def test_brewster_angle_of_average_varnish_is_56_2_degrees() -> None:
    assert math.degrees(brewster_angle_rad(N_AVG)) == pytest.approx(56.2216, abs=1e-3)
    # The paper's range for oil paints and varnishes, 1.47..1.52 -> 55.8..56.7 degrees.
    assert math.degrees(brewster_angle_rad(1.47)) == pytest.approx(55.8, abs=0.05)
    assert math.degrees(brewster_angle_rad(1.52)) == pytest.approx(56.7, abs=0.05)


def test_rp_vanishes_at_brewster_and_grows_on_both_sides() -> None:
    tb = brewster_angle_rad(N_AVG)
    rs, rp = fresnel_rs_rp(np.array([tb - 0.05, tb, tb + 0.05]), N_AVG)
    assert rp[1] == pytest.approx(0.0, abs=1e-15)
    assert rp[0] > 1e-4 and rp[2] > 1e-4
    assert rs[1] == pytest.approx(0.1456, abs=2e-4)  # Table 2, point B
    assert np.all(np.diff(rs) > 0)


def test_normal_and_grazing_incidence_limits() -> None:
    rs, rp = fresnel_rs_rp(np.array([0.0, math.pi / 2]), N_AVG)
    r0 = ((N_AVG - 1) / (N_AVG + 1)) ** 2
    assert rs[0] == pytest.approx(r0, rel=1e-12)
    assert rp[0] == pytest.approx(r0, rel=1e-12)
    assert rs[1] == pytest.approx(1.0, abs=1e-12)
    assert rp[1] == pytest.approx(1.0, abs=1e-12)


# Table 2 of the paper: (Rp, Rs, Rp/(Rp+Rs) %) at A (x = -90 mm), B (0), C (+90 mm).
TABLE_2 = {
    1.47: [(0.0037, 0.098, 3.66), (2.08e-5, 0.138, 0.015), (0.0047, 0.181, None)],
    1.495: [(0.0044, 0.1045, 4.06), (0.0, 0.1456, 0.0), (0.0042, 0.1899, 2.18)],
    1.52: [(0.0052, 0.111, 4.47), (2.18e-5, 0.153, 0.014), (0.0037, 0.199, 1.84)],
}


@pytest.mark.parametrize("n", sorted(TABLE_2))
def test_table_2_at_the_mirror_angles_of_points_a_b_c(n: float) -> None:
    # Mirror angles of a flat painting seen by the design gloss camera at A, B, C.
    cam = nominal_rig("sixteenth").cam_gloss.centre
    for (rp_t, rs_t, err_t), x in zip(TABLE_2[n], (-90.0, 0.0, 90.0), strict=True):
        v = cam - np.array([x, 0.0, 0.0])
        theta = math.acos(v[2] / np.linalg.norm(v))
        rs, rp = fresnel_rs_rp(theta, n)
        assert float(rs) == pytest.approx(rs_t, abs=6e-4), (n, x)
        assert float(rp) == pytest.approx(rp_t, abs=1e-4), (n, x)
        if err_t is not None:  # the table's 2.18 % for n = 1.47 at C contradicts its own Rp, Rs
            assert 100 * float(rp / (rp + rs)) == pytest.approx(err_t, abs=0.02), (n, x)


def test_malus_with_extinction_leak() -> None:
    t = malus_transmission(np.radians([0.0, 45.0, 90.0]), 0.88, 0.0022)
    assert t[0] == pytest.approx(0.88)
    assert t[1] == pytest.approx(0.5 * (0.88 + 0.0022))
    assert t[2] == pytest.approx(0.0022)


def _square(d: float, half: float) -> np.ndarray:
    """Corners of a square of half-width ``half`` facing a receiver at distance ``d``."""
    return np.array(
        [[-half, -half, d], [half, -half, d], [half, half, d], [-half, half, d]], dtype=np.float64
    )


def test_polygon_irradiance_matches_numeric_integral() -> None:
    corners = _square(3.0, 1.0) + np.array([0.7, -0.4, 0.0])
    phi = polygon_vector_irradiance(corners[None])[0]
    # Irradiance on a surface facing +z from a unit-radiance rectangle: ∫ cos θ cos θ' / r² dA.
    f = lambda y, x: 9.0 / (x * x + y * y + 9.0) ** 2  # noqa: E731
    numeric, _ = integrate.dblquad(f, -0.3, 1.7, -1.4, 0.6)
    assert phi[2] == pytest.approx(numeric, rel=1e-9)


def test_inverse_square_fall_off_of_a_small_panel() -> None:
    near = polygon_vector_irradiance(_square(400.0, 1.0)[None])[0, 2]
    far = polygon_vector_irradiance(_square(800.0, 1.0)[None])[0, 2]
    assert far / near == pytest.approx(0.25, rel=1e-5)


def test_ggx_slope_probability_matches_numeric_integral_and_limits() -> None:
    alpha = np.array([0.2])
    rect = np.array([[[0.05, -0.1], [0.3, -0.1], [0.3, 0.2], [0.05, 0.2]]])
    p = ggx_slope_probability_in_polygon(rect, alpha)[0]
    dens = lambda y, x: 1.0 / (math.pi * 0.04 * (1 + (x * x + y * y) / 0.04) ** 2)  # noqa: E731
    numeric, _ = integrate.dblquad(dens, 0.05, 0.3, -0.1, 0.2)
    assert p == pytest.approx(numeric, rel=1e-6)
    # A mirror-like surface whose mirror ray falls inside the panel sees all of it.
    big = np.array([[[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]])
    assert ggx_slope_probability_in_polygon(big, np.array([0.005]))[0] == pytest.approx(
        1.0, abs=1e-4
    )
    assert ggx_slope_probability_in_polygon(big + 5.0, np.array([0.005]))[0] < 1e-7
