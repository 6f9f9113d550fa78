"""Seams: no height step after harmonisation, no ghost, masks carried, holes reported."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy import ndimage
from stitch_fixtures import OVERLAP, PIXEL_MM, TILE_PX, Stitched, run_stitch, truth_for

from processing.stitching.blending import PlacedTile, blend_two_band
from processing.stitching.harmonise import solve_gains
from processing.synthetic_tiles import _cut, cut_tiles
from processing.virtual_rig.painting import PaintingTruth


def _truth_on_canvas(st: Stitched, field: np.ndarray) -> np.ndarray:
    """The truth ``field`` resampled onto the stitched canvas grid."""
    dy, dx = st.canvas_to_truth_offset()
    return _cut(field, (dy, dx), st.plan.canvas_shape)


def _block_medians(e: np.ndarray, block: int) -> np.ndarray:
    h, w = (e.shape[0] // block) * block, (e.shape[1] // block) * block
    b = e[:h, :w].reshape(h // block, block, w // block, block).transpose(0, 2, 1, 3)
    return np.nanmedian(b.reshape(h // block, w // block, -1), axis=2)


def test_height_step_across_seams_within_2um(clean_3x3: Stitched) -> None:
    st = clean_3x3
    planes = np.array(list(st.scan.height_planes.values()))
    assert np.ptp(planes[:, 0]) > 20.0  # tiles really were offset from each other
    report = st.plan.report
    steps = [p.seam_step_um for p in report.pairs if p.status == "kept"]
    assert all(s is not None and s <= 2.0 for s in steps), steps
    # on the output: the height error does not jump across any seam line
    h = st.canvas.arrays["height_um"].astype(np.float64)
    e = h - _truth_on_canvas(st, st.truth.height_um)
    pos = st.solved()
    th, tw = TILE_PX
    jumps = []
    for p in report.pairs:
        (ri, ci), (rj, cj) = pos[p.tile_i], pos[p.tile_j]
        if abs(cj - ci) < 50:  # vertical neighbours: a horizontal seam
            seam = round((ri + rj + th) / 2)
            c0, c1 = round(max(ci, cj)) + 8, round(min(ci, cj) + tw) - 8
            for c in range(c0, c1 - 32, 32):
                above = np.nanmedian(e[seam - 12 : seam - 4, c : c + 32])
                below = np.nanmedian(e[seam + 4 : seam + 12, c : c + 32])
                jumps.append(abs(below - above))
        elif abs(rj - ri) < 50:  # horizontal neighbours: a vertical seam
            seam = round((ci + cj + tw) / 2)
            r0, r1 = round(max(ri, rj)) + 8, round(min(ri, rj) + th) - 8
            for r in range(r0, r1 - 32, 32):
                left = np.nanmedian(e[r : r + 32, seam - 12 : seam - 4])
                right = np.nanmedian(e[r : r + 32, seam + 4 : seam + 12])
                jumps.append(abs(right - left))
    assert len(jumps) > 40
    assert max(jumps) <= 2.0, max(jumps)


def test_color_gains_recovered_up_to_a_common_factor(clean_3x3: Stitched) -> None:
    st = clean_3x3
    solved = {t.tile_id: np.array(t.gain_rgb) for t in st.plan.report.tiles}
    true = {t: 1.0 / np.array(g[:3]) for t, g in st.scan.gains.items()}
    ratio = np.array([solved[t] / true[t] for t in solved])
    spread = ratio / ratio.mean(axis=0)
    assert np.abs(spread - 1).max() < 0.005


def test_solve_gains_is_global_not_row_by_row() -> None:
    true = np.array([1.0, 1.1, 0.9, 1.05, 0.95, 1.2])
    scene = 0.4
    pairs = [
        (i, j, scene / true[i], scene / true[j], 1.0)
        for i, j in [(0, 1), (1, 2), (3, 4), (4, 5), (0, 3), (1, 4), (2, 5)]
    ]
    g = solve_gains(6, pairs)
    np.testing.assert_allclose(g / g[0], true / true[0], rtol=1e-9)
    np.testing.assert_allclose(np.exp(np.log(g).mean()), 1.0, rtol=1e-9)


def _edge_tile(edge_col: float, width: int, offset: int, shape: tuple[int, int]) -> PlacedTile:
    cols = np.arange(width, dtype=np.float32) + offset
    profile = np.where(cols < edge_col, 0.2, 0.8).astype(np.float32)
    v = np.zeros((*shape, 5), dtype=np.float32)
    v[..., 0] = profile[None, :]
    ramp = np.clip(np.minimum(cols - offset, offset + width - cols) / 40.0, 1e-3, 1).astype(
        np.float32
    )
    return PlacedTile(
        offset=(0, offset),
        values=v,
        ok=np.ones(shape, dtype=bool),
        feather=np.broadcast_to(ramp, shape).astype(np.float32),
        priority=-np.broadcast_to(np.abs(cols - (offset + width / 2)), shape).astype(np.float32),
        masks=np.zeros((*shape, 2), dtype=np.uint8),
    )


def _max_gradient(profile: np.ndarray) -> float:
    return float(np.abs(np.diff(profile)).max())


def test_misregistered_edge_stays_single_and_sharp_across_a_seam() -> None:
    # two tiles overlapping on columns 60..140; their copies of one edge are 3 px apart
    shape = (8, 200)
    a = _edge_tile(100.0, 140, 0, (8, 140))
    b = _edge_tile(103.0, 140, 60, (8, 140))
    out, _, cov = blend_two_band([a, b], sigma_px=4.0, n_channels=5, n_masks=2, shape=shape)
    prof = out[4, :, 0]
    single = _max_gradient(np.where(np.arange(200) < 100, 0.2, 0.8))
    assert cov.all()
    assert _max_gradient(prof) >= 0.9 * single
    # one edge only: a single run of large steps
    big = np.nonzero(np.abs(np.diff(prof)) > 0.1 * single)[0]
    assert big.max() - big.min() <= 4
    # a plain feathered average of the same tiles shows the ghost (two half edges)
    wa = np.zeros(200)
    wb = np.zeros(200)
    wa[:140], wb[60:] = a.feather[4], b.feather[4]
    va = np.full(200, np.nan)
    vb = np.full(200, np.nan)
    va[:140], vb[60:] = a.values[4, :, 0], b.values[4, :, 0]
    avg = (np.nan_to_num(va) * wa + np.nan_to_num(vb) * wb) / (wa + wb)
    assert _max_gradient(avg) < 0.7 * single


def test_sharp_edge_across_a_real_seam_stays_sharp() -> None:
    base = truth_for(2, 1, kind="flat", seed=1)
    albedo = np.full_like(base.albedo, 0.6)
    # a sharp vertical bar running down across the horizontal seam
    c = albedo.shape[1] // 2
    albedo[:, c : c + 12] = 0.1
    truth = PaintingTruth(
        albedo=albedo,
        height_um=base.height_um,
        specular=base.specular,
        roughness=base.roughness,
        pixel_mm=PIXEL_MM,
        name="bar",
    )
    scan = cut_tiles(truth, rows=2, cols=1, tile_px=TILE_PX, overlap=OVERLAP, seed=4)
    st = run_stitch(scan, truth)
    lum = st.canvas.arrays["color_linear"].astype(np.float64).mean(axis=2) / 65535
    seam_row = round(TILE_PX[0] * (1 - OVERLAP / 2))  # middle of the overlap
    grads = np.abs(np.diff(lum, axis=1)).max(axis=1)
    centre = float(np.median(grads[20:100]))
    at_seam = float(grads[seam_row - 20 : seam_row + 20].min())
    assert at_seam >= 0.85 * centre, (at_seam, centre)


def test_masks_come_from_the_chosen_tile(clean_3x3: Stitched) -> None:
    st = clean_3x3
    truth_slope = _truth_on_canvas(st, st.truth.height_um)
    gy, gx = np.gradient(truth_slope, PIXEL_MM * 1000)
    steep = np.degrees(np.arctan(np.hypot(gy, gx))) > 14
    flat = np.degrees(np.arctan(np.hypot(gy, gx))) < 6
    mask = st.canvas.arrays["mask_normal"]
    inner = np.zeros_like(steep)
    inner[10:-10, 10:-10] = True
    assert mask[steep & inner].mean() > 0.9
    assert mask[flat & inner].mean() < 0.1


def test_missing_tile_is_a_hole_and_is_reported(faulty_3x3: Stitched) -> None:
    st = faulty_3x3
    report = st.plan.report
    assert report.missing_tiles == ["r02_c00"]
    assert "r02_c00" not in st.solved()
    cov = st.canvas.arrays["coverage"]
    # the part of r02_c00 that no neighbour reaches: bottom-left corner of the canvas
    corner = cov[-40:, :40]
    assert (corner == 0).all()
    assert np.isnan(st.canvas.arrays["height_um"][-40:, :40]).all()
    assert np.isnan(st.canvas.arrays["gloss"][-40:, :40]).all()
    assert report.coverage_fraction is not None and 0.8 < report.coverage_fraction < 1.0
    # the rest is covered, but for the tiles' own unmeasured specks (~0.2 %)
    assert cov[10:100, 10:-10].mean() > 0.99


def test_low_band_blend_leaves_no_step_at_the_seam() -> None:
    # tiles whose levels differ by 10 %: the blend ramps over the overlap instead of stepping
    shape = (8, 200)
    a = _edge_tile(-1.0, 140, 0, (8, 140))  # all 0.8
    b = _edge_tile(-1.0, 140, 60, (8, 140))
    b = replace(b, values=b.values * np.float32(1.1))
    out, _, _ = blend_two_band([a, b], sigma_px=4.0, n_channels=5, n_masks=2, shape=shape)
    prof = ndimage.uniform_filter1d(out[4, :, 0].astype(np.float64), 1)
    assert np.abs(np.diff(prof)).max() < 0.08 * 0.1 * 0.8 * 3
