"""False matches are dropped and reported; the global solve beats a spanning-tree chain."""

from __future__ import annotations

import numpy as np
from stitch_fixtures import Stitched

from processing.stitching.global_solve import PairOffset, chain_positions, solve_positions
from processing.synthetic_tiles import registration_rms_px


def _grid_pairs(
    rows: int, cols: int, truth: np.ndarray, noise_px: float, rng: np.random.Generator
) -> list[PairOffset]:
    pairs = []
    for r in range(rows):
        for c in range(cols):
            k = r * cols + c
            for j in ([k + 1] if c + 1 < cols else []) + ([k + cols] if r + 1 < rows else []):
                off = truth[j] - truth[k] + rng.normal(0, noise_px, 2)
                pairs.append(PairOffset(k, j, (float(off[0]), float(off[1]))))
    return pairs


def _rms(pos: np.ndarray, truth: np.ndarray) -> float:
    d = pos - truth
    d -= d.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def test_replaced_tile_pairs_are_dropped_and_reported(faulty_3x3: Stitched) -> None:
    report = faulty_3x3.plan.report
    fm = report.false_match
    assert fm.n >= 8
    assert fm.score_threshold > fm.score_max
    bad = [p for p in report.pairs if "r01_c02" in (p.tile_i, p.tile_j)]
    assert bad, "the replaced tile overlaps its neighbours"
    assert all(p.status != "kept" for p in bad)
    assert {(p.tile_i, p.tile_j) for p in report.dropped} == {(p.tile_i, p.tile_j) for p in bad}
    assert report.unconstrained_tiles == ["r01_c02"]
    good = {t: v for t, v in faulty_3x3.solved().items() if t != "r01_c02"}
    assert registration_rms_px(good, faulty_3x3.scan.true_px) <= 0.2


def test_a_pair_that_disagrees_with_the_rest_is_dropped_on_its_residual() -> None:
    rng = np.random.default_rng(0)
    truth = np.array([(r * 180.0, c * 270.0) for r in range(4) for c in range(4)])
    truth += rng.uniform(-3, 3, truth.shape)
    pairs = _grid_pairs(4, 4, truth, 0.05, rng)
    wrong = 7
    p = pairs[wrong]
    pairs[wrong] = PairOffset(p.i, p.j, (p.offset_px[0] + 5.0, p.offset_px[1] - 4.0))
    prior = np.array([(r * 180.0, c * 270.0) for r in range(4) for c in range(4)])
    sol = solve_positions(prior, pairs, false_match_residual_px=8.0)
    assert not sol.kept[wrong]
    assert sol.kept.sum() == len(pairs) - 1
    assert sol.residuals_px[wrong] > sol.residual_threshold_px
    assert _rms(sol.positions_px, truth) < 0.1


def test_global_solve_beats_spanning_tree_chain_on_accumulated_error() -> None:
    rows, cols = 6, 6
    prior = np.array([(r * 180.0, c * 270.0) for r in range(rows) for c in range(cols)])
    global_rms, chain_rms = [], []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        truth = prior + rng.uniform(-3, 3, prior.shape)
        pairs = _grid_pairs(rows, cols, truth, 0.3, rng)
        sol = solve_positions(prior, pairs, false_match_residual_px=10.0)
        global_rms.append(_rms(sol.positions_px, truth))
        chain_rms.append(_rms(chain_positions(prior, pairs), truth))
    assert np.mean(global_rms) < 0.6 * np.mean(chain_rms), (global_rms, chain_rms)


def test_solution_is_anchored_to_the_stage_mean_and_isolated_tiles_stay_put() -> None:
    prior = np.array([(0.0, 0.0), (0.0, 270.0), (500.0, 900.0)])
    pairs = [PairOffset(0, 1, (1.5, 268.0))]
    sol = solve_positions(prior, pairs, false_match_residual_px=8.0)
    np.testing.assert_allclose(sol.positions_px[:2].mean(axis=0), prior[:2].mean(axis=0), atol=1e-6)
    np.testing.assert_allclose(sol.positions_px[1] - sol.positions_px[0], (1.5, 268.0), atol=1e-6)
    np.testing.assert_allclose(sol.positions_px[2], prior[2], atol=1e-9)
