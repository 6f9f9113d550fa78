"""Rendered buffers and frames against closed forms, on flat and stepped test paintings."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from virtual_rig_fixtures import flat_truth

from processing.virtual_rig import (
    PatternSet,
    Rig,
    fresnel_rs_rp,
    gloss_buffers,
    prepare_scene,
    render_tile,
    stereo_buffers,
    tile_routine,
)
from processing.virtual_rig.rig import look_at
from processing.virtual_rig.surface import shadow_map, surface_maps

N_AVG = 1.495


def _ground_points(cam, rows: np.ndarray, cols: np.ndarray, z: float = 0.0) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Independent ray-plane intersection with z = ``z`` mm for pixels (rows, cols)."""
    o, d = cam.rays(np.stack([cols, rows], axis=1).astype(np.float64))
    t = (z - o[:, 2]) / d[:, 2]
    return o + t[:, None] * d


@pytest.fixture(scope="module")
def flat_gloss(true_sixteenth: Rig):  # type: ignore[no-untyped-def]
    truth = flat_truth(specular=1.0, roughness=0.002)
    scene = prepare_scene(truth, true_sixteenth, (0.0, 0.0))
    return scene, gloss_buffers(scene)


def test_mirror_angle_across_the_field_matches_flat_surface_geometry(
    flat_gloss, true_sixteenth: Rig
) -> None:  # type: ignore[no-untyped-def]
    _, buf = flat_gloss
    cam = true_sixteenth.cam_gloss
    rows, cols = np.mgrid[0 : cam.height : 7, 0 : cam.width : 7]
    rows, cols = rows.ravel(), cols.ravel()
    p = _ground_points(cam, rows, cols)
    v = cam.centre - p
    expected = np.arccos(v[:, 2] / np.linalg.norm(v, axis=1))
    assert np.allclose(buf.mirror_angle[rows, cols], expected, atol=2e-4)
    # Across the 180 mm tile (A at x = -90, C at +90) the angle spans ~48.6..61.7 degrees.
    inside = np.abs(p[:, 1]) < 5
    a = expected[inside & (np.abs(p[:, 0] + 90) < 3)]
    c = expected[inside & (np.abs(p[:, 0] - 90) < 3)]
    assert math.degrees(a.mean()) == pytest.approx(48.6, abs=0.5)
    assert math.degrees(c.mean()) == pytest.approx(61.7, abs=0.5)


def test_plane_of_incidence_rotates_across_the_field(flat_gloss, true_sixteenth: Rig) -> None:  # type: ignore[no-untyped-def]
    _, buf = flat_gloss
    cam = true_sixteenth.cam_gloss
    rows, cols = np.mgrid[0 : cam.height : 11, 0 : cam.width : 11]
    rows, cols = rows.ravel(), cols.ravel()
    v = cam.centre - _ground_points(cam, rows, cols)
    azimuth = np.arctan2(v[:, 1], v[:, 0])
    e_s = np.stack(
        [-np.sin(azimuth), np.cos(azimuth), np.zeros_like(azimuth)], axis=1
    )  # horizontal, ⊥ plane
    expected = np.arctan2(e_s @ cam.R[0], e_s @ cam.R[1])
    got = buf.s_angle[rows, cols]
    diff = np.angle(np.exp(2j * (got - expected)))  # s axis is defined modulo pi
    assert np.max(np.abs(diff)) < 2e-3
    spread = math.degrees(float(np.ptp(np.angle(np.exp(2j * got)) / 2)))
    assert spread > 6.0  # the s axis turns by several degrees over the field


def test_cross_polarised_residual_follows_table_2(flat_gloss, true_sixteenth: Rig) -> None:  # type: ignore[no-untyped-def]
    _, buf = flat_gloss
    seen = buf.on_panel & (buf.spec_s > 0)  # mirror ray on the panel, painting (not velvet) seen
    theta = buf.mirror_angle[seen]
    frac = buf.spec_p[seen] / (buf.spec_s[seen] + buf.spec_p[seen])
    rs, rp = fresnel_rs_rp(theta.astype(np.float64), N_AVG)
    assert np.allclose(frac, rp / (rs + rp), atol=1e-5)


def test_paper_e_and_f_corrections_flatten_a_uniform_mirror(
    flat_gloss, true_sixteenth: Rig
) -> None:  # type: ignore[no-untyped-def]
    scene, buf = flat_gloss
    cam = scene.rig.cam_gloss
    rows, cols = np.nonzero(buf.on_panel)
    xn, yn = cam.normalised_rays(np.stack([cols, rows], axis=1).astype(np.float64))
    cos4 = (1.0 / (1.0 + xn**2 + yn**2)) ** 2
    rs, _ = fresnel_rs_rp(buf.mirror_angle[rows, cols].astype(np.float64), N_AVG)
    path = (buf.k_mm + buf.m_mm)[rows, cols]
    corrected = buf.spec_s[rows, cols] / cos4 / rs * path**2
    # Away from the panel's rim (where the lobe is cut), e·f leave a uniform mirror uniform.
    core = (np.abs(cols - cam.width / 2) < cam.width / 4) & (
        np.abs(rows - cam.height / 2) < cam.height / 4
    )
    assert np.ptp(corrected[core]) / np.median(corrected[core]) < 0.02


def test_gloss_frames_zero_degrees_keeps_specular_ninety_suppresses_it(true_sixteenth: Rig) -> None:
    routine = tile_routine(PatternSet.paper())
    gloss = tuple(f for f in routine if f.camera == "gloss")
    shiny = dict(
        render_tile(
            flat_truth(specular=0.8, roughness=0.02, albedo=0.2),
            true_sixteenth,
            (0, 0),
            gloss,
            seed=1,
            noise=False,
        )
    )
    matte = dict(
        render_tile(
            flat_truth(specular=0.0, albedo=0.2), true_sixteenth, (0, 0), gloss, seed=1, noise=False
        )
    )
    black = true_sixteenth.sensor.black_level_dn
    s0, s90 = (shiny[f].astype(float) - black for f in gloss)
    m0, m90 = (matte[f].astype(float) - black for f in gloss)
    h, w = s0.shape[:2]
    c = (slice(h // 2 - 5, h // 2 + 5), slice(w // 2 - 5, w // 2 + 5))
    assert s0[c].mean() > 2.0 * s90[c].mean()
    assert np.mean(m0[c]) == pytest.approx(np.mean(m90[c]), rel=0.01)  # diffuse is unpolarised
    assert s90[c].mean() == pytest.approx(m90[c].mean(), rel=0.05)  # at B, 90° removes the gloss


@pytest.mark.parametrize("height_um", [0.0, 900.0])
def test_flat_painting_fringe_phase_matches_projector_geometry(
    true_sixteenth: Rig, height_um: float
) -> None:
    routine = tuple(
        f for f in tile_routine(PatternSet.paper()) if f.camera == "left" and f.kind == "fringe"
    )
    plateau = np.full((500, 800), height_um, np.float32)  # 320 x 200 mm at 0.4 mm
    truth = flat_truth(albedo=0.6, height_um=plateau)
    frames = dict(render_tile(truth, true_sixteenth, (0, 0), routine, seed=3, noise=False))
    cam = true_sixteenth.cam_left
    rows, cols = np.mgrid[20 : cam.height - 20 : 5, 20 : cam.width - 20 : 5]
    rows, cols = rows.ravel(), cols.ravel()
    uv = true_sixteenth.projector.project(_ground_points(cam, rows, cols, z=height_um / 1000))
    for direction, coord in (("v", uv[:, 0]), ("h", uv[:, 1])):
        spec = [f for f in routine if f.direction == direction]
        n = spec[0].n_steps
        stack = np.stack([frames[f].astype(float)[rows, cols] for f in spec])
        k = np.arange(n)[:, None] * 2 * np.pi / n
        phase = np.arctan2(-(stack * np.sin(k)).sum(0), (stack * np.cos(k)).sum(0))
        expected = 2 * np.pi * coord / spec[0].period_px
        err = np.angle(np.exp(1j * (phase - expected)))
        assert np.max(np.abs(err)) < 0.02, direction


def test_projector_irradiance_falls_off_with_inverse_square(true_sixteenth: Rig) -> None:
    scene = prepare_scene(flat_truth(albedo=0.5), true_sixteenth, (0.0, 0.0))
    near = stereo_buffers(scene, "left")
    proj = scene.rig.projector
    far_centre = proj.centre * np.array([1.0, 1.0, 2.0])
    R = look_at(far_centre, np.array([proj.centre[0], proj.centre[1], 0.0]))
    K = proj.K.copy()
    K[0, 0] *= 2.0
    K[1, 1] *= 2.0
    far_rig = replace(scene.rig, projector=replace(proj, R=R, t=-R @ far_centre, K=K))
    far = stereo_buffers(replace(scene, rig=far_rig), "left")
    h, w = near.diffuse.shape[:2]
    c = (slice(h // 2 - 3, h // 2 + 3), slice(w // 2 - 3, w // 2 + 3))
    ratio = far.diffuse[c][..., 1].mean() / near.diffuse[c][..., 1].mean()
    d_near = np.linalg.norm(proj.centre)
    d_far = np.linalg.norm(far_centre)
    assert ratio == pytest.approx((d_near / d_far) ** 2, rel=2e-3)
    assert ratio == pytest.approx(0.25, rel=0.01)


def test_shadow_behind_a_step_has_the_length_of_the_incidence_angle(true_sixteenth: Rig) -> None:
    pixel = 0.05
    size = (40.0, 20.0)
    w, h = round(size[0] / pixel), round(size[1] / pixel)
    step_um = 800.0
    height = np.zeros((h, w), np.float32)
    x = -size[0] / 2 + (np.arange(w) + 0.5) * pixel
    height[:, x >= 0.0] = step_um  # a plateau for x >= 0; the panel lights it from +x
    truth = flat_truth(size_mm=size, pixel_mm=pixel, height_um=height)
    maps = surface_maps(truth, (-20.0, -10.0, 20.0, 10.0), footprint_mm=0.01)
    light = np.array([300.0, 0.0, 300.0])  # 45° elevation from x ~ 0 → shadow ≈ step height
    shadow = shadow_map(maps, light)
    row = shadow[h // 2]
    xs = maps.origin_x_mm + (np.arange(row.size) + 0.5) * maps.pixel_mm
    # The step's top edge sits at the point with h(x) between both levels, x = 0 ± pixel/2.
    length = float(np.sum(row[xs < 0] > 0.5) * pixel)
    # Analytic: the shadow ends where the ray to the light grazes the edge (0, h).
    hh = step_um / 1000.0
    x_end = -hh * light[0] / (light[2] - hh)  # line through (0, hh) and the light, at z = 0
    assert length == pytest.approx(-x_end, abs=2 * pixel)
    assert not row[xs > 0.2].any()  # the lit plateau
    assert not row[xs < x_end - 3 * pixel].any()


def test_shadow_doubling_agrees_with_the_one_pixel_march(monkeypatch: pytest.MonkeyPatch) -> None:
    from scipy.ndimage import gaussian_filter

    from processing.virtual_rig import surface

    rng = np.random.default_rng(2)
    bumps = gaussian_filter(rng.random((375, 500)), 6.0)  # blobs ~1 mm across at 0.08 mm
    relief = (bumps - bumps.min()) / np.ptp(bumps) * 1000.0  # 0..1 mm
    truth = flat_truth(size_mm=(40.0, 30.0), pixel_mm=0.08, height_um=relief)
    maps = surface_maps(truth, (-20.0, -15.0, 20.0, 15.0), footprint_mm=0.01)
    light = np.array([400.0, 30.0, 80.0])  # low light (11°): shadows up to ~65 px long
    fast = shadow_map(maps, light)
    monkeypatch.setattr(surface, "EXACT_SHADOW_PX", 10_000)
    exact = shadow_map(maps, light)
    assert exact.mean() > 0.02  # the relief does cast shadows here
    assert np.mean(fast != exact) < 0.01
