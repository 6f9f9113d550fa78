"""Benchmark: paintscan's stitcher against m2stitch (MIST-like) on the same SIMULATED tiles.

Both get the same tiles cut from a synthetic painting at known, sub-pixel
positions (3 px stage error, per-tile gains, height offsets and tilts, noise).
m2stitch registers grayscale images (the tiles' luminance) on the row/col
grid; paintscan uses color and height with the stage prior. Printed for each:
registration error (RMS over tiles of |solved - true| after removing the mean
translation, px) and registration time, plus the ratios paintscan / m2stitch.
The stage positions alone and a spanning-tree chain of paintscan's own pair
offsets are shown as further baselines.

    .venv/bin/python bench/stitch_compare.py [--rows 4 --cols 4 --tile 450 900]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from stitch_common import truth_for
from threadpoolctl import threadpool_limits

from processing.stitching.executors import InlineExecutor
from processing.stitching.global_solve import PairOffset, chain_positions
from processing.stitching.layout import make_layout
from processing.stitching.params import StitchParams
from processing.stitching.plan import plan_stitch
from processing.stitching.tile_source import MemoryTileSource
from processing.synthetic_tiles import cut_tiles, registration_rms_px


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=4)
    ap.add_argument("--cols", type=int, default=4)
    ap.add_argument("--tile", type=int, nargs=2, default=(450, 900), help="rows cols, px")
    ap.add_argument("--pixel-mm", type=float, default=0.2)
    ap.add_argument("--overlap", type=float, default=0.3)
    args = ap.parse_args()
    tile = (int(args.tile[0]), int(args.tile[1]))
    truth = truth_for(args.rows, args.cols, tile, args.overlap, pixel_mm=args.pixel_mm)
    scan = cut_tiles(
        truth, rows=args.rows, cols=args.cols, tile_px=tile, overlap=args.overlap, seed=11
    )
    n = len(scan.tiles)
    print(
        f"{n} SIMULATED tiles of {tile[0]} x {tile[1]} px at {args.pixel_mm} mm "
        f"({tile[1] * args.pixel_mm:.0f} x {tile[0] * args.pixel_mm:.0f} mm), "
        f"{args.overlap:.0%} overlap"
    )

    # paintscan: planes, pair registration, null model, global solve, harmonisation
    with threadpool_limits(limits=1, user_api="blas"):
        source = MemoryTileSource(tuple(scan.tiles))
        layout = make_layout([t.info for t in scan.tiles], [])
        t0 = time.perf_counter()
        plan = plan_stitch(source, layout, params=StitchParams(), executor=InlineExecutor())
        t_ours = time.perf_counter() - t0
    ours = {t.tile_id: t.position_px for t in plan.report.tiles}
    rms_ours = registration_rms_px(ours, scan.true_px)
    kept = [p for p in plan.report.pairs if p.status == "kept"]
    ids = layout.ids
    chain = chain_positions(
        layout.prior_px,
        [PairOffset(ids.index(p.tile_i), ids.index(p.tile_j), p.offset_px) for p in kept],
    )
    rms_chain = registration_rms_px(
        {t: (float(chain[k, 0]), float(chain[k, 1])) for k, t in enumerate(ids)}, scan.true_px
    )
    rms_stage = registration_rms_px(scan.commanded_px, scan.true_px)

    # m2stitch on the luminance, and on the height, of the same tiles
    try:
        import m2stitch
    except ImportError:
        print("m2stitch is not installed (.venv/bin/pip install m2stitch); paintscan only:")
        print(
            f"stage {rms_stage:.3f} px, chain {rms_chain:.3f} px, ours {rms_ours:.3f} px "
            f"in {t_ours:.2f} s"
        )
        return

    rows = [t.info.row for t in scan.tiles]
    cols = [t.info.col for t in scan.tiles]
    guess = np.array([scan.commanded_px[t.info.tile_id] for t in scan.tiles])
    inputs = {
        "luminance": np.stack([t.color_linear.astype(np.float32).mean(axis=2) for t in scan.tiles]),
        "height": np.stack([np.nan_to_num(t.height_um, nan=0.0) for t in scan.tiles]),
    }
    m2_results = {}
    for label, images in inputs.items():
        t0 = time.perf_counter()
        # the default NCC threshold (0.5) finds no pair on these tiles; 0.1 does
        grid, _ = m2stitch.stitch_images(
            images,
            rows,
            cols,
            position_initial_guess=guess,
            row_col_transpose=False,
            ncc_threshold=0.1,
        )
        dt = time.perf_counter() - t0
        m2 = {
            scan.tiles[k].info.tile_id: (float(grid["y_pos"][k]), float(grid["x_pos"][k]))
            for k in range(n)
        }
        m2_results[label] = (registration_rms_px(m2, scan.true_px), dt)
    rms_m2, t_m2 = min(m2_results.values())
    print(f"{'method':<34}{'RMS error px':>14}{'time s':>10}")
    print(f"{'stage positions only':<34}{rms_stage:>14.3f}{'-':>10}")
    for label, (r, dt) in m2_results.items():
        print(f"{'m2stitch 0.7 on ' + label:<34}{r:>14.3f}{dt:>10.2f}")
    print(f"{'paintscan, spanning-tree chain':<34}{rms_chain:>14.3f}{'-':>10}")
    print(f"{'paintscan, global robust solve':<34}{rms_ours:>14.3f}{t_ours:>10.2f}")
    print(f"ratio error paintscan / best m2stitch: {rms_ours / rms_m2:.4f}")
    print(f"ratio time  paintscan / best m2stitch: {t_ours / t_m2:.3f}")
    print(
        f"pairs: {len(plan.report.pairs)}, kept {len(kept)}, "
        f"false-match score threshold {plan.report.false_match.score_threshold:.3f} "
        f"(from {plan.report.false_match.n} non-overlapping windows)"
    )


if __name__ == "__main__":
    main()
