"""Gloss changes both gradually and abruptly; albedo is a real photograph in linear light."""

from __future__ import annotations

import colour
import numpy as np
import pytest
import skimage.data

from processing.synthetic.albedo import albedo_from_photo, srgb8_to_linear
from processing.synthetic.fields import Grid
from processing.synthetic.gloss import GlossParams, generate_gloss, uniform_gloss
from processing.synthetic.relief import ReliefParams, generate_relief

GRID = Grid.for_size(200.0, 150.0, 0.25)


@pytest.fixture(scope="module")
def gloss():  # type: ignore[no-untyped-def]
    relief = generate_relief(200.0, 150.0, pixel_mm=0.25, params=ReliefParams.moderate(), seed=2)
    return generate_gloss(
        GRID, params=GlossParams(), seed=2, stroke_id=relief.stroke_id, n_strokes=relief.n_strokes
    )


def test_gloss_is_deterministic_and_in_range(gloss) -> None:  # type: ignore[no-untyped-def]
    again = generate_gloss(GRID, params=GlossParams(), seed=2)
    assert np.array_equal(again.varnish, gloss.varnish)
    assert gloss.specular.min() >= 0.0 and gloss.specular.max() <= 1.0
    assert gloss.roughness.min() > 0.0 and gloss.roughness.max() <= 1.0


def test_varnish_changes_gradually_across_the_painting(gloss) -> None:  # type: ignore[no-untyped-def]
    v = gloss.varnish
    assert float(v.max() - v.min()) > 0.4  # a real gradient over the painting
    step = np.abs(np.diff(v, axis=1))
    assert float(step.max()) < 0.02  # but never a jump between neighbours (0.25 mm)


def test_matte_passages_and_glossy_strokes_have_sharp_edges(gloss) -> None:  # type: ignore[no-untyped-def]
    p = GlossParams()
    assert 0.0 < gloss.matte.mean() < 0.5
    assert gloss.glossy_strokes.any()
    jump = np.abs(np.diff(gloss.specular, axis=1))
    edges = np.diff(gloss.matte.astype(int), axis=1) != 0
    # crossing a matte edge the specular magnitude jumps by the full contrast in one pixel
    assert float(np.median(jump[edges])) > 0.5 * (p.thin_specular - p.matte_specular)
    assert np.all(gloss.specular[gloss.matte & ~gloss.glossy_strokes] == p.matte_specular)
    assert np.all(gloss.specular[gloss.glossy_strokes] == p.glossy_specular)


def test_uniform_gloss_is_uniform() -> None:
    g = uniform_gloss(GRID, specular=0.6, roughness=0.05)
    assert np.all(g.specular == 0.6) and np.all(g.roughness == 0.05)


def test_srgb_decoding_is_the_exact_eotf() -> None:
    codes = np.arange(256, dtype=np.uint8)[None, :, None].repeat(3, axis=2)
    lin = srgb8_to_linear(codes)[0, :, 0]
    c = np.arange(256) / 255.0
    exact = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    assert np.allclose(lin, exact, atol=1e-12)
    with pytest.raises(TypeError):
        srgb8_to_linear(codes.astype(np.uint16))


def test_albedo_is_the_photograph_in_linear_light() -> None:
    grid = Grid.for_size(128.0, 128.0, 0.5)  # 256 x 256 from the 512 x 512 astronaut
    alb = albedo_from_photo("astronaut", grid, max_albedo=1.0)
    assert alb.shape == (256, 256, 3)
    assert alb.min() >= 0.0 and alb.max() <= 1.0
    photo = np.asarray(colour.cctf_decoding(skimage.data.astronaut() / 255.0, function="sRGB"))
    block = photo.reshape(256, 2, 256, 2, 3).mean(axis=(1, 3))  # area average in linear light
    corr = np.corrcoef(alb.ravel(), block.ravel())[0, 1]
    assert corr > 0.98
    assert abs(alb.mean() - block.mean()) < 0.01
    # averaging the sRGB codes instead would be visibly brighter in the mid-tones
    assert alb.mean() < (skimage.data.astronaut() / 255.0).mean() - 0.1


def test_albedo_keeps_the_paintings_aspect_by_centre_cropping() -> None:
    grid = Grid.for_size(300.0, 100.0, 1.0)
    alb = albedo_from_photo("coffee", grid)
    assert alb.shape == (100, 300, 3)
    assert alb.max() <= 0.9
