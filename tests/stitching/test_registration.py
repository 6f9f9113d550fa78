"""Registration accuracy on synthetic tiles with known, sub-pixel positions."""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from stitch_fixtures import OVERLAP, PARAMS, TILE_PX, Stitched

from processing.stitching.registration import feature_stack, lucas_kanade_refine, phase_correlate
from processing.stitching.stitch import stitch_in_memory
from processing.synthetic_tiles import _cut, cut_tiles, registration_rms_px
from processing.virtual_rig.painting import PaintingTruth


def test_phase_correlation_finds_subpixel_shift_despite_gain_and_noise() -> None:
    rng = np.random.default_rng(5)
    tex = ndimage.gaussian_filter(rng.random((400, 400, 3)), (2, 2, 0)).astype(np.float32) + 0.2
    relief = ndimage.gaussian_filter(rng.random((400, 400)), 3).astype(np.float32) * 300
    errors = []
    for _ in range(8):
        e = rng.uniform(-6, 6, 2)
        a_c = _cut(tex, (100.0, 100.0), (200, 240))
        b_c = _cut(tex, (100.0 + e[0], 100.0 + e[1]), (200, 240)) * np.float32(1.15)
        b_c += rng.normal(0, 0.003, b_c.shape).astype(np.float32)
        a_h = _cut(relief, (100.0, 100.0), (200, 240))
        b_h = _cut(relief, (100.0 + e[0], 100.0 + e[1]), (200, 240)) + np.float32(40.0)
        ok = np.ones((200, 240), dtype=bool)
        a = feature_stack(a_c, a_h, ok)
        b = feature_stack(b_c, b_h, ok)
        c = phase_correlate(a, b, max_shift_px=12)
        refined = lucas_kanade_refine(a, b, c.shift_px)
        errors.append(np.subtract(refined, e))
    rms = float(np.sqrt(np.mean(np.sum(np.square(errors), axis=1))))
    assert rms <= 0.1, rms


def test_search_stays_near_the_stage_prior() -> None:
    rng = np.random.default_rng(6)
    tex = ndimage.gaussian_filter(rng.random((300, 300)), 2).astype(np.float32)
    ok = np.ones((128, 128), dtype=bool)
    zero = np.zeros((128, 128), dtype=np.float32)
    a = feature_stack(np.repeat(_cut(tex, (50.0, 50.0), (128, 128))[..., None], 3, 2) + 1, zero, ok)
    b = feature_stack(np.repeat(_cut(tex, (30.0, 50.0), (128, 128))[..., None], 3, 2) + 1, zero, ok)
    # a(u) = b(u - e) with e = (-20, 0): found with a wide search ...
    wide = phase_correlate(a, b, max_shift_px=30)
    assert abs(wide.shift_px[0] + 20.0) < 0.1 and abs(wide.shift_px[1]) < 0.1
    # ... and out of reach of a 5-px search, which stays inside its disc
    near = phase_correlate(a, b, max_shift_px=5)
    assert np.hypot(*near.shift_px) <= 5.0 + 0.1
    assert near.score < 0.5 * wide.score


def test_registration_error_within_0p2_px_rms(clean_3x3: Stitched) -> None:
    scan = clean_3x3.scan
    rms = registration_rms_px(clean_3x3.solved(), scan.true_px)
    stage_rms = registration_rms_px(scan.commanded_px, scan.true_px)
    assert stage_rms > 1.0  # the stage prior alone is far off, so the test means something
    assert rms <= 0.2, rms


def test_every_pair_has_a_residual_and_kept_pairs_agree(clean_3x3: Stitched) -> None:
    report = clean_3x3.plan.report
    assert len(report.pairs) >= 12  # 6 horizontal, 6 vertical (plus diagonals)
    assert all(np.isfinite(p.residual_px) for p in report.pairs)
    kept = [p for p in report.pairs if p.status == "kept"]
    assert len(kept) == len(report.pairs)
    assert max(p.residual_px for p in kept) <= report.false_match.residual_threshold_px
    assert report.unconstrained_tiles == []


def test_coarse_to_fine_finds_subpixel_shift_on_decimated_pairs() -> None:
    from processing.stitching.registration import decimation_factor, register_coarse_to_fine

    rng = np.random.default_rng(7)
    tex = ndimage.gaussian_filter(rng.random((900, 900, 3)), (1.5, 1.5, 0)).astype(np.float32)
    relief = ndimage.gaussian_filter(rng.random((900, 900)), 2.5).astype(np.float32) * 300
    shape = (600, 700)
    assert decimation_factor(shape, 256) == 3  # the coarse stage really is decimated
    errors = []
    for _ in range(6):
        e = rng.uniform(-25, 25, 2)
        a_c = _cut(tex + 0.2, (100.0, 100.0), shape)
        b_c = _cut(tex + 0.2, (100.0 + e[0], 100.0 + e[1]), shape) * np.float32(0.9)
        b_c += rng.normal(0, 0.003, b_c.shape).astype(np.float32)
        a_h = _cut(relief, (100.0, 100.0), shape)
        b_h = _cut(relief, (100.0 + e[0], 100.0 + e[1]), shape) - np.float32(25.0)
        ok = np.ones(shape, dtype=bool)
        c = register_coarse_to_fine(
            feature_stack(a_c, a_h, ok),
            feature_stack(b_c, b_h, ok),
            max_shift_px=40,
            coarse_px=256,
            patch_px=128,
        )
        errors.append(np.subtract(c.shift_px, e))
        assert c.score > 0.05
    rms = float(np.sqrt(np.mean(np.sum(np.square(errors), axis=1))))
    assert rms <= 0.1, rms


def test_coarse_to_fine_grid_registration_within_0p2_px_rms(truth_3x3: PaintingTruth) -> None:
    # a coarse window of 128 px decimates every overlap of the 256 x 384 tiles by 2 or 3
    params = PARAMS.model_copy(update={"coarse_px": 128, "patch_px": 64})
    scan = cut_tiles(truth_3x3, rows=3, cols=3, tile_px=TILE_PX, overlap=OVERLAP, seed=1)
    _, plan = stitch_in_memory(scan.tiles, params=params)
    solved = {t.tile_id: t.position_px for t in plan.report.tiles}
    rms = registration_rms_px(solved, scan.true_px)
    assert all(p.status == "kept" for p in plan.report.pairs)
    assert rms <= 0.2, rms
