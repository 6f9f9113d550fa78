"""processing.meter_mask: the pixels that image the painting, against SIMULATED frames."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from processing.exposure import ExposurePolicy, FringeExposure, meter_fringe_exposure
from processing.meter_mask import (
    NoPaintingInViewError,
    PaintingRect,
    check_views_hold_painting,
    meter_masks,
    painting_mask,
)
from processing.virtual_rig import PaintingTruth, PatternSet, Rig, render_tile, tile_routine
from processing.virtual_rig.rig import nominal_rig
from tests.virtual_rig.virtual_rig_fixtures import flat_truth


def _rect(truth: PaintingTruth) -> PaintingRect:
    return PaintingRect(truth.origin_x_mm, truth.origin_y_mm, *truth.size_mm)


def _colour(truth: PaintingTruth, rig: Rig, stage: tuple[float, float]) -> list[np.ndarray]:
    specs = [s for s in tile_routine(PatternSet.paper()) if s.kind == "color"]
    return [img for _, img in render_tile(truth, rig, stage, specs, seed=4, noise=False)]


def test_the_mask_follows_the_rendered_painting_edge(nominal_sixteenth: Rig) -> None:
    # A corner tile: the painting fills the lower right of the view, the rest is the
    # black beyond its edges. Rendered and masked with the same rig model, margin 0.
    truth = flat_truth(albedo=0.5)
    stage = (truth.origin_x_mm + 30.0, truth.origin_y_mm + 20.0)
    frames = _colour(truth, nominal_sixteenth, stage)
    masks = meter_masks(nominal_sixteenth, stage, _rect(truth), margin_mm=0.0)
    black = nominal_sixteenth.sensor.black_level_dn
    for name, img, mask in zip(("left", "right"), frames, masks, strict=True):
        net = img[..., 1].astype(np.float64) - black
        lit = net > 0.5 * np.percentile(net, 99)  # the painting's edge at half its level
        assert 0.3 < mask.mean() < 0.6, name  # the view is about half background
        # Every disagreement lies within 2 px of the mask's edge.
        assert not (lit & ~ndimage.binary_dilation(mask, iterations=2)).any(), name
        assert not (mask & ~ndimage.binary_dilation(lit, iterations=2)).any(), name


def test_the_margin_moves_the_edge_in(nominal_sixteenth: Rig) -> None:
    truth = flat_truth()
    stage = (truth.origin_x_mm + 30.0, 0.0)  # the painting's left edge crosses the view
    cam = nominal_sixteenth.at_stage(stage).camera("left")
    wide = painting_mask(cam, _rect(truth), margin_mm=0.0)
    narrow = painting_mask(cam, _rect(truth), margin_mm=10.0)
    assert (narrow <= wide).all()
    # On the middle row the edge moves right by 10 mm of the painting plane.
    row = cam.height // 2
    shift_px = np.argmax(narrow[row]) - np.argmax(wide[row])
    mm_per_px = cam.footprint_mm()
    assert shift_px * mm_per_px == pytest.approx(10.0, abs=2 * mm_per_px)


def test_an_inner_tile_meters_its_whole_frame(nominal_sixteenth: Rig) -> None:
    masks = meter_masks(nominal_sixteenth, (0.0, 0.0), _rect(flat_truth()))
    assert all(m.all() and m.shape == (307, 464) for m in masks)


def test_masks_agree_with_back_projection_pixel_by_pixel() -> None:
    # The cells' shortcut against every pixel's own ray, at a corner of the painting.
    rig = nominal_rig("sixteenth").at_stage((12.0, -7.0))
    cam = rig.camera("right")
    rect = PaintingRect(0.0, 0.0, 300.0, 200.0)
    got = painting_mask(cam, rect, margin_mm=3.0)
    v, u = np.mgrid[0 : cam.height, 0 : cam.width]
    origins, d = cam.rays(np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64))
    t = -origins[:, 2] / d[:, 2]
    x, y = origins[:, 0] + t * d[:, 0], origins[:, 1] + t * d[:, 1]
    want = ((x > 3) & (x < 297) & (y > 3) & (y < 197)).reshape(got.shape)
    assert np.array_equal(got, want)


def test_half_background_brackets_without_the_mask_not_with_it(nominal_sixteenth: Rig) -> None:
    # A light painting (albedo 0.6), the tile centred on its left edge: half the view is
    # the black beyond it. Whole frame: "dark", bracketed. On the painting: not.
    truth = flat_truth(albedo=0.6)
    stage = (truth.origin_x_mm, 0.0)
    frames = _colour(truth, nominal_sixteenth, stage)
    s = nominal_sixteenth.sensor

    def meter(masks: tuple[np.ndarray, ...] | None) -> FringeExposure:
        return meter_fringe_exposure(
            frames,
            exposure_s=0.04,
            nominal_fringe_s=0.04,
            black_level_dn=s.black_level_dn,
            max_dn=s.max_dn,
            policy=ExposurePolicy(),
            masks=masks,
        )

    whole = meter(None)
    masks = meter_masks(nominal_sixteenth, stage, _rect(truth))
    painted = meter(masks)
    assert whole.brackets == (8.0,) and whole.dark_fraction > 0.4
    assert whole.metered_share == 1.0
    assert painted.brackets == () and painted.dark_fraction == 0.0
    assert 0.3 < painted.metered_share < 0.5
    # The painting's own level sets the base: the same as a tile wholly on the painting.
    inner = meter_fringe_exposure(
        _colour(truth, nominal_sixteenth, (0.0, 0.0)),
        exposure_s=0.04,
        nominal_fringe_s=0.04,
        black_level_dn=s.black_level_dn,
        max_dn=s.max_dn,
        policy=ExposurePolicy(),
    )
    assert painted.base_s == pytest.approx(inner.base_s, rel=0.03)


def test_a_view_without_painting_is_a_named_error(nominal_sixteenth: Rig) -> None:
    rect = PaintingRect(0.0, 0.0, 300.0, 200.0)
    with pytest.raises(NoPaintingInViewError, match="camera left: the view holds no pixel"):
        meter_masks(nominal_sixteenth, (600.0, 100.0), rect)
    with pytest.raises(NoPaintingInViewError, match=r"tile r00_c01: camera left .*x 600, y 100"):
        check_views_hold_painting(
            nominal_sixteenth, [("r00_c00", (150.0, 100.0)), ("r00_c01", (600.0, 100.0))], rect
        )
    # A margin wider than half the painting leaves nothing to meter.
    with pytest.raises(NoPaintingInViewError, match="less a 120 mm margin"):
        check_views_hold_painting(
            nominal_sixteenth, [("r00_c00", (150.0, 100.0))], rect, margin_mm=120.0
        )
    check_views_hold_painting(nominal_sixteenth, [("r00_c00", (150.0, 100.0))], rect)
    with pytest.raises(ValueError, match="painting_mask: margin_mm"):
        painting_mask(nominal_sixteenth.cam_left, rect, margin_mm=-1.0)
    with pytest.raises(ValueError, match="painting_mask: cells_px"):
        painting_mask(nominal_sixteenth.cam_left, rect, cells_px=(64, 10))
    with pytest.raises(ValueError, match="positive size"):
        PaintingRect(0.0, 0.0, 0.0, 10.0)
