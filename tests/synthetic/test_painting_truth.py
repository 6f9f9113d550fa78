"""PaintingTruth: contract checks, rotation, cropping; the ready-made paintings."""

from __future__ import annotations

import numpy as np
import pytest

from processing.archive.truth import upright_affine
from processing.synthetic.paintings import make_painting
from processing.virtual_rig.painting import PaintingError, PaintingTruth


@pytest.fixture(scope="module")
def painting() -> PaintingTruth:
    return make_painting("astronaut", size_mm=(60.0, 40.0), pixel_mm=0.5, seed=1).moved_to(
        20.0, 30.0
    )


def test_presets_follow_the_contract() -> None:
    for kind in ("sunflowers", "astronaut", "flat"):
        p = make_painting(kind, size_mm=(40.0, 30.0), pixel_mm=0.5, seed=4)  # type: ignore[arg-type]
        assert p.shape == (60, 80)
        assert p.albedo.dtype == np.float32 and p.albedo.shape == (60, 80, 3)
        assert p.height_um.max() <= 1100.0 and p.height_um.min() >= 0.0
        assert p.name == kind


def test_flat_painting_is_flat_with_uniform_gloss() -> None:
    p = make_painting("flat", size_mm=(40.0, 30.0), pixel_mm=0.5)
    assert np.ptp(p.height_um) == 0.0
    assert np.ptp(p.specular) == 0.0 and np.ptp(p.roughness) == 0.0
    assert np.ptp(p.albedo) > 0.1  # textured, so tiles can still be registered


def test_four_quarter_turns_give_back_the_painting(painting: PaintingTruth) -> None:
    p = painting
    for _ in range(4):
        p = p.rotated(90)
    assert p.rotation_deg == 0
    assert np.array_equal(p.height_um, painting.height_um)
    assert np.array_equal(p.albedo, painting.albedo)
    assert p.origin_x_mm == pytest.approx(painting.origin_x_mm)


def test_quarter_turn_is_counter_clockwise_about_the_centre(painting: PaintingTruth) -> None:
    r = painting.rotated(90)
    assert r.shape == (painting.shape[1], painting.shape[0])
    assert r.centre_mm == pytest.approx(painting.centre_mm)
    # the top-right corner of the upright painting comes to the top-left
    assert r.height_um[0, 0] == painting.height_um[0, -1]


@pytest.mark.parametrize("deg", [0, 90, 180, 270])
def test_world_to_upright_affine_finds_the_same_paint(painting: PaintingTruth, deg: int) -> None:
    r = painting.rotated(deg)
    a = np.array(upright_affine(r, painting.size_mm))
    rng = np.random.default_rng(deg)
    xs, ys = r.pixel_centres_mm()
    for _ in range(20):
        i, j = int(rng.integers(r.shape[0])), int(rng.integers(r.shape[1]))
        xu, yu = a @ np.array([xs[j], ys[i], 1.0])
        ui, uj = int(yu // painting.pixel_mm), int(xu // painting.pixel_mm)
        assert r.height_um[i, j] == painting.height_um[ui, uj]


def test_crop_moves_the_origin(painting: PaintingTruth) -> None:
    c = painting.cropped(10, 20, 5, 25)
    assert c.shape == (10, 20)
    assert c.origin_x_mm == pytest.approx(20.0 + 5 * 0.5)
    assert c.origin_y_mm == pytest.approx(30.0 + 10 * 0.5)
    assert np.array_equal(c.specular, painting.specular[10:20, 5:25])
    m = painting.cropped_mm(25.0, 35.0, 30.0, 40.0)
    assert m.origin_x_mm == pytest.approx(25.0) and m.shape == (10, 10)
    with pytest.raises(PaintingError):
        painting.cropped(500, 600, 0, 10)


def test_contract_violations_are_refused(painting: PaintingTruth) -> None:
    from dataclasses import replace

    with pytest.raises(PaintingError, match="height_um"):
        replace(painting, height_um=painting.height_um - 5000.0)
    with pytest.raises(PaintingError, match="float32"):
        replace(painting, specular=painting.specular.astype(np.float64))
    with pytest.raises(PaintingError, match="shape"):
        replace(painting, roughness=painting.roughness[:-1])
    with pytest.raises(PaintingError, match="albedo"):
        replace(painting, albedo=painting.albedo * 3.0)
    with pytest.raises(PaintingError, match="rotation"):
        painting.rotated(45)
