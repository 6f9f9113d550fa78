"""The per-pixel fast paths of reconstruction agree with the reference camera model.

``project_xyz``, ``ray_directions`` and ``triangulate_pixels`` compute by
components what ``CameraModel.project``, ``CameraModel.rays`` and
``triangulate_midpoint`` compute on (N, 3) arrays; Newton matching and the
threaded row strips must give what a serial run gives.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from processing.reconstruct.geometry import project_xyz, ray_directions
from processing.reconstruct.stereo import match_by_phase, phase_maps, plane_guess_map
from processing.reconstruct.threads import run_strips
from processing.reconstruct.triangulate import triangulate_midpoint, triangulate_pixels
from processing.virtual_rig import Rig, perturbed_rig


@pytest.fixture(scope="module")
def rig() -> Rig:
    """The as-built rig at 1/16 (lens distortion and pose errors included)."""
    return perturbed_rig("sixteenth", seed=1)


def test_project_xyz_agrees_with_the_camera_model(rig: Rig) -> None:
    rng = np.random.default_rng(0)
    p = np.stack([rng.uniform(-90, 90, 100_000), rng.uniform(-45, 45, 100_000)], 1)
    p = np.column_stack([p, rng.uniform(-1, 2, len(p))])
    for cam in (rig.cam_left, rig.cam_right, rig.cam_gloss):
        uv = cam.project(p)
        u, v = project_xyz(cam, p[:, 0], p[:, 1], p[:, 2])
        assert np.abs(u - uv[:, 0]).max() < 1e-9
        assert np.abs(v - uv[:, 1]).max() < 1e-9


def test_ray_directions_agree_with_the_camera_model(rig: Rig) -> None:
    rng = np.random.default_rng(1)
    cam = rig.cam_right
    px = np.stack(
        [rng.uniform(-5, cam.width + 5, 80_000), rng.uniform(-5, cam.height + 5, 80_000)], 1
    )
    _, d = cam.rays(px)
    dx, dy, dz = ray_directions(cam, px[:, 0], px[:, 1])
    assert np.abs(np.stack([dx, dy, dz], 1) - d).max() < 1e-12


def test_triangulate_pixels_agrees_with_the_midpoint_solve(rig: Rig) -> None:
    rng = np.random.default_rng(2)
    left = np.stack([rng.uniform(0, 460, 50_000), rng.uniform(0, 300, 50_000)], 1)
    right = left + rng.normal(0.0, 3.0, left.shape)
    p, gap = triangulate_midpoint(rig.cam_left, rig.cam_right, left, right)
    x, y, z, gap2 = triangulate_pixels(
        rig.cam_left, rig.cam_right, left[:, 0], left[:, 1], right[:, 0], right[:, 1]
    )
    assert np.abs(np.stack([x, y, z], 1) - p).max() < 1e-9  # mm
    assert np.abs(gap2 - gap).max() < 1e-9


def test_phase_matching_finds_the_right_pixel_of_a_smooth_map(rig: Rig) -> None:
    # A right camera seeing smooth, slightly curved projector coordinates: every left
    # pixel's target is the map's value at a known right pixel near the plane guess.
    h, w = rig.cam_right.height, rig.cam_right.width
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    x_h = (0.09 * uu + 0.004 * vv + 2e-6 * uu * uu).astype(np.float32)
    x_v = (-0.003 * uu + 0.09 * vv + 3e-6 * vv * vv).astype(np.float32)
    rows = range(100, 140)
    gu, gv = plane_guess_map(rig.cam_left, rig.cam_right, rows)
    rng = np.random.default_rng(3)
    tu = (gu + rng.uniform(-4, 4, gu.shape)).astype(np.float64)  # 4 px of relief parallax
    tv = (gv + rng.uniform(-1, 1, gv.shape)).astype(np.float64)
    lh = (0.09 * tu + 0.004 * tv + 2e-6 * tu * tu).astype(np.float32)
    lv = (-0.003 * tu + 0.09 * tv + 3e-6 * tv * tv).astype(np.float32)
    inside = (tu > 2) & (tu < w - 3) & (tv > 2) & (tv < h - 3)
    m = match_by_phase(lh, lv, phase_maps(x_h, x_v), gu, gv)
    u, v, ok = m.u, m.v, m.ok
    assert m.converged[inside].mean() > 0.999
    assert ok[inside].mean() > 0.999
    err = np.hypot(u - tu, v - tv)[inside & ok]
    assert np.percentile(err, 99) < 0.02  # px: the bilinear map's own curvature error


def test_row_strips_on_threads_write_what_a_serial_run_writes() -> None:
    a = np.random.default_rng(4).random((257, 300))
    serial, threaded = np.empty_like(a), np.empty_like(a)

    def work(out: np.ndarray) -> Callable[[int], None]:
        def strip(r0: int) -> None:
            out[r0 : r0 + 16] = np.sqrt(a[r0 : r0 + 16]) * 3.0

        return strip

    run_strips(work(serial), range(0, 257, 16), 1)
    run_strips(work(threaded), range(0, 257, 16), 3)
    assert np.array_equal(serial, threaded)


def test_phase_matching_on_maps_as_noisy_as_their_slope_lands_within_the_noise() -> None:
    # Full resolution: the projector coordinate moves ~0.09 px per camera pixel, about a
    # dark pixel's noise. The noisy bilinear map then often has no exact root; Newton
    # with the box-averaged Jacobian still ends within 3 σ of the pair's noise.
    rng = np.random.default_rng(5)
    h, w, noise = 300, 460, np.float32(0.09)
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)

    def coords(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x_h = 0.09 * u + 0.004 * v + 2e-5 * u * v
        x_v = -0.003 * u + 0.09 * v + 3e-5 * v * v
        return x_h.astype(np.float32), x_v.astype(np.float32)

    def noisy(a: np.ndarray) -> np.ndarray:
        return (a + rng.normal(0.0, noise, a.shape)).astype(np.float32)

    x_h, x_v = (noisy(a) for a in coords(uu, vv))
    tu, tv = rng.uniform(20, w - 20, (100, 400)), rng.uniform(20, h - 20, (100, 400))
    lh, lv = (noisy(a) for a in coords(tu, tv))
    gu = (tu + rng.uniform(-8, 8, tu.shape)).astype(np.float32)  # relief parallax
    gv = (tv + rng.uniform(-1, 1, tv.shape)).astype(np.float32)
    three_sigma = 3.0 * np.sqrt(2.0) * noise
    raw = match_by_phase(lh, lv, phase_maps(x_h, x_v, window_px=1), gu, gv)
    m = match_by_phase(lh, lv, phase_maps(x_h, x_v), gu, gv)  # the default 7 x 7 window
    accepted = {1: raw.residual_px < three_sigma, 7: m.residual_px < three_sigma}
    assert accepted[7].mean() > 0.999
    assert accepted[1].mean() < accepted[7].mean()  # raw differences: noisy steps
    err = np.hypot(m.u - tu, m.v - tv)[accepted[7]]
    # px: both maps' noise over the slope, 2-D (σ 0.09·√2 / 0.09 per coordinate, ×√2)
    assert np.sqrt(np.mean(err**2)) < 2.0
