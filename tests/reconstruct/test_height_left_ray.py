"""Dense-matching points are taken on the left pixel's ray (``triangulate_pixels(point="left")``).

The left pixel of a dense match is exact (a pixel centre) and the right position
carries the noise. The point on the left ray keeps the depth and none of the right
ray's lateral noise; the midpoint moves sideways by half the rays' gap, which the
grid resampling's xy check read as an occlusion (the full-resolution holes).
"""

from __future__ import annotations

import numpy as np
import pytest

from processing.reconstruct.geometry import project_xyz
from processing.reconstruct.height import epipolar_gap_limit_mm
from processing.reconstruct.triangulate import triangulate_pixels
from processing.virtual_rig import perturbed_rig


def test_left_ray_points_project_onto_their_left_pixel_and_keep_the_midpoints_depth() -> None:
    rig = perturbed_rig("sixteenth", seed=1)
    left, right = rig.cam_left, rig.cam_right
    rng = np.random.default_rng(11)
    n = 20_000
    # True surface points, seen by both cameras; the right position gets match noise.
    x, y = rng.uniform(-60, 60, n), rng.uniform(-30, 30, n)
    z = rng.uniform(0.0, 1.2, n)
    lu, lv = project_xyz(left, x, y, z)
    ru, rv = project_xyz(right, x, y, z)
    ru_n, rv_n = ru + rng.normal(0, 0.3, n), rv + rng.normal(0, 0.3, n)
    xm, ym, zm, gap_m = triangulate_pixels(left, right, lu, lv, ru_n, rv_n)
    xl, yl, zl, gap_l = triangulate_pixels(left, right, lu, lv, ru_n, rv_n, point="left")
    assert np.array_equal(gap_m, gap_l)
    pu, pv = project_xyz(left, xl, yl, zl)
    assert np.abs(pu - lu).max() < 1e-6 and np.abs(pv - lv).max() < 1e-6  # on the left ray
    pu_m, pv_m = project_xyz(left, xm, ym, zm)
    assert np.hypot(pu_m - lu, pv_m - lv).mean() > 0.05  # the midpoint is off it
    # Same depth information: z errors agree in spread (within 10 %), lateral errors do not.
    assert np.std(zl - z) == pytest.approx(np.std(zm - z), rel=0.1)
    lateral_l = np.hypot(xl - x, yl - y)
    lateral_m = np.hypot(xm - x, ym - y)
    print(
        f"lateral error rms left ray {np.sqrt(np.mean(lateral_l**2)) * 1e3:.1f} um, "
        f"midpoint {np.sqrt(np.mean(lateral_m**2)) * 1e3:.1f} um"
    )
    assert np.sqrt(np.mean(lateral_l**2)) < np.sqrt(np.mean(lateral_m**2))


def test_noise_free_matches_give_the_same_point_either_way() -> None:
    rig = perturbed_rig("sixteenth", seed=1)
    rng = np.random.default_rng(12)
    x, y, z = rng.uniform(-60, 60, 5000), rng.uniform(-30, 30, 5000), rng.uniform(0, 1, 5000)
    lu, lv = project_xyz(rig.cam_left, x, y, z)
    ru, rv = project_xyz(rig.cam_right, x, y, z)
    out = triangulate_pixels(rig.cam_left, rig.cam_right, lu, lv, ru, rv, point="left")
    assert np.abs(np.stack(out[:3]) - np.stack([x, y, z])).max() < 1e-6  # mm
    with pytest.raises(ValueError, match="point must be"):
        triangulate_pixels(rig.cam_left, rig.cam_right, lu, lv, ru, rv, point="right")  # type: ignore[arg-type]


def test_the_rays_gap_is_accepted_within_three_sigma_of_the_match_noise() -> None:
    # Full resolution: the projector coordinate moves ~0.09 px per camera px; a dark
    # pixel's pair σ of 0.12 projector px is 1.33 camera px of position noise, so
    # 3 σ = 4 footprints, beyond the fixed 2. A quiet pixel keeps the fixed limit.
    jac = np.array([[0.09, 0.0, 0.0, 0.09], [0.09, 0.0, 0.0, 0.09], [np.nan] * 4], np.float32)
    sigma = np.array([0.12, 0.01, 0.12], np.float32)
    lim = epipolar_gap_limit_mm(sigma, jac, fixed_mm=0.05, footprint_mm=0.025)
    assert lim[0] == pytest.approx(3 * 0.12 / 0.09 * 0.025, rel=1e-5)
    assert lim[1] == 0.05  # 3 σ = 0.33 footprints: the fixed 2 footprints
    assert lim[2] == 0.05  # no slope known: the fixed limit
