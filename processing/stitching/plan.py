"""From tiles to a stitch plan: planes, pair registration, false-match model, global
solve, harmonisation. One geometric solve serves color, height and gloss.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from processing.stitching.executors import Executor
from processing.stitching.global_solve import PairOffset, pair_residuals, solve_positions
from processing.stitching.harmonise import OverlapStats, solve_gains, solve_height_planes
from processing.stitching.layout import (
    Rect,
    TileLayout,
    null_window,
    overlapping_pairs,
    strongest_pairs,
)
from processing.stitching.params import StitchParams
from processing.stitching.report import FalseMatchModel, PairReport, StitchReport, TileReport
from processing.stitching.tasks import (
    PairResult,
    Placement,
    TileCorrection,
    null_pair_task,
    overlap_stats_task,
    pair_rects,
    register_pair_task,
    tile_plane_task,
)
from processing.stitching.tile_source import TileSource


@dataclass(frozen=True)
class StitchPlan:
    """Where every tile goes on the canvas, its corrections, and the report so far.

    ``canvas_origin_mm`` is the world (x, y) of the canvas pixel (0, 0) corner.
    ``ramp_px`` is the typical overlap width (rows, cols), px: it caps the seam band.
    """

    placements: list[Placement]
    canvas_shape: tuple[int, int]
    canvas_origin_mm: tuple[float, float]
    pixel_mm: float
    ramp_px: tuple[float, float]
    report: StitchReport


def false_match_model(
    null: list[tuple[float, float]], *, params: StitchParams, max_shift_px: float
) -> FalseMatchModel:
    """Thresholds from correlations of non-overlapping windows (score, |shift|)."""
    if not null:
        # no window far enough from its partner: a weak fixed floor, said in the report
        return FalseMatchModel(0, 0.0, 0.0, 0.0, 0.2 * max_shift_px, 0.02, 0.2 * max_shift_px)
    s = np.array([n[0] for n in null])
    d = np.array([n[1] for n in null])
    thr = max(1.5 * float(s.max()), float(s.mean() + params.null_sigmas * s.std()))
    return FalseMatchModel(
        n=len(null),
        score_mean=float(s.mean()),
        score_std=float(s.std()),
        score_max=float(s.max()),
        shift_p05_px=float(np.percentile(d, 5)),
        score_threshold=thr,
        residual_threshold_px=max(float(np.percentile(d, 5)), 1.0),
    )


def _register_all(
    source: TileSource,
    layout: TileLayout,
    planes: list[tuple[float, float, float]],
    params: StitchParams,
    executor: Executor,
) -> tuple[list[PairResult], list[tuple[float, float]]]:
    max_shift = params.max_shift_mm / layout.pixel_mm
    prior = layout.prior_px
    pairs = strongest_pairs(
        overlapping_pairs(prior, layout, min_overlap_px=int(2 * max_shift) + 16),
        per_tile=params.pairs_per_tile,
    )
    reg_calls = []
    null_calls = []
    for i, j, rect in pairs:
        pi = (float(prior[i, 0]), float(prior[i, 1]))
        pj = (float(prior[j, 0]), float(prior[j, 1]))
        reg_calls.append(
            dict(
                source=source,
                i=i,
                j=j,
                prior_i=pi,
                prior_j=pj,
                overlap=rect,
                planes=(planes[i], planes[j]),
                max_shift_px=max_shift,
                max_window_px=params.max_window_px,
                upsample=params.upsample,
                refine=params.refine,
                coarse_px=params.coarse_px,
                patch_px=params.patch_px,
                patches=params.patches,
            )
        )
        ri, rj, _ = pair_rects(pi, pj, rect, params.max_window_px)
        size = (ri[1] - ri[0], ri[3] - ri[2])
        for a, b, ra in ((i, j, ri), (j, i, rj)):
            far = null_window(prior, layout, away_from=a, tile=b, size=size, margin_px=max_shift)
            if far is not None:
                null_calls.append(
                    dict(
                        source=source,
                        i=a,
                        j=b,
                        rect_i=ra,
                        rect_j=far,
                        planes=(planes[a], planes[b]),
                        max_shift_px=max_shift,
                        upsample=params.upsample,
                        coarse_px=params.coarse_px,
                    )
                )
    if len(null_calls) > params.null_samples:  # evenly spread over the layout
        pick = np.linspace(0, len(null_calls) - 1, params.null_samples).round().astype(int)
        null_calls = [null_calls[k] for k in sorted(set(pick.tolist()))]
    results = executor.map(register_pair_task, reg_calls)
    null = executor.map(null_pair_task, null_calls)
    return results, null


def _canvas(
    positions: NDArray[np.float64], layout: TileLayout
) -> tuple[NDArray[np.float64], tuple[int, int], tuple[float, float]]:
    shapes = np.array([layout.shape(k) for k in range(len(layout.infos))], dtype=np.float64)
    lo = np.floor(positions.min(axis=0))
    hi = np.ceil((positions + shapes).max(axis=0))
    shape = (int(hi[0] - lo[0]), int(hi[1] - lo[1]))
    px = layout.pixel_mm
    origin = (layout.origin_mm[0] + lo[1] * px, layout.origin_mm[1] + lo[0] * px)
    return positions - lo, shape, origin


def _seam_metrics(
    stats: list[OverlapStats],
    planes_world: NDArray[np.float64],
    gains: NDArray[np.float64],
    centre_mm: tuple[float, float],
) -> dict[tuple[int, int], tuple[float, float]]:
    out: dict[tuple[int, int], tuple[float, float]] = {}
    for s in stats:
        if s.dh_um.size == 0:
            continue
        x = s.xy_mm[:, 0] - centre_mm[0]
        y = s.xy_mm[:, 1] - centre_mm[1]

        def corr(
            k: int, x: NDArray[np.float64] = x, y: NDArray[np.float64] = y
        ) -> NDArray[np.float64]:
            a, bx, by = planes_world[k]
            return np.asarray(a + bx * x + by * y)

        left = s.dh_um + corr(s.j) - corr(s.i)
        step = float(np.sqrt(np.mean(left**2)))
        mi = np.array(s.color_mean_i) * gains[s.i]
        mj = np.array(s.color_mean_j) * gains[s.j]
        mis = float(np.mean(np.abs(mj / np.maximum(mi, 1e-12) - 1.0)))
        out[(s.i, s.j)] = (step, mis)
    return out


def _overlap_widths(results: list[PairResult], layout: TileLayout) -> tuple[float, float]:
    """Median overlap (rows, cols) of vertical and horizontal neighbours: they cap the seam band."""
    th, tw = layout.shape(0)
    vert = [
        th - abs(r.expected_px[0]) for r in results if abs(r.expected_px[0]) > abs(r.expected_px[1])
    ]
    horiz = [
        tw - abs(r.expected_px[1])
        for r in results
        if abs(r.expected_px[1]) >= abs(r.expected_px[0])
    ]
    rv = float(np.median(vert)) if vert else 0.1 * th
    rh = float(np.median(horiz)) if horiz else 0.1 * tw
    return max(rv, 8.0), max(rh, 8.0)


def plan_stitch(
    source: TileSource,
    layout: TileLayout,
    *,
    params: StitchParams,
    executor: Executor,
    on_phase: Callable[[str], None] | None = None,
) -> StitchPlan:
    """Register, solve and harmonise; everything the assembly needs.

    Parameters
    ----------
    source
        The present tiles, in layout order.
    layout
        Their stage priors and the missing tiles.
    params
        Stitch settings.
    executor
        Where the per-tile and per-pair tasks run.
    on_phase
        Called with a name as each step ends (planes, pairs, solve, harmonisation).
    """

    def phase(name: str) -> None:
        if on_phase is not None:
            on_phase(name)

    n = len(layout.infos)
    ids = layout.ids
    px = layout.pixel_mm
    planes = executor.map(tile_plane_task, [dict(source=source, k=k) for k in range(n)])
    phase("tile planes")
    results, null = _register_all(source, layout, planes, params, executor)
    phase(f"pair registration ({len(results)} pairs, {len(null)} false-match windows)")
    fm = false_match_model(null, params=params, max_shift_px=params.max_shift_mm / px)
    good = [r for r in results if r.score >= fm.score_threshold]
    offsets = [PairOffset(r.i, r.j, r.offset_px, weight=r.score) for r in good]
    sol = solve_positions(
        layout.prior_px,
        offsets,
        false_match_residual_px=fm.residual_threshold_px,
        huber_px=params.huber_px,
    )
    fm = replace(fm, residual_threshold_px=sol.residual_threshold_px)
    positions, shape, origin = _canvas(sol.positions_px, layout)
    phase("global solve")

    # plane removal, in stitched-grid indices: z -= a + br (R - oy) + bc (C - ox)
    placements: list[Placement] = []
    for k in range(n):
        a, br, bc = planes[k]
        oy, ox = float(positions[k, 0]), float(positions[k, 1])
        corr = TileCorrection(plane=(-(a - br * oy - bc * ox), -br, -bc))
        placements.append(Placement(k, (oy, ox), layout.shape(k), corr))

    # harmonise over the pairs that registered: a false match's overlap is not one
    kept_set = {(o.i, o.j) for o, k in zip(offsets, sol.kept, strict=True) if k}
    ov = [o for o in overlapping_pairs(positions, layout, min_overlap_px=8) if o[:2] in kept_set]
    stats: list[OverlapStats] = executor.map(
        overlap_stats_task,
        [
            dict(
                source=source,
                pi=placements[i],
                pj=placements[j],
                overlap=rect,
                origin_mm=origin,
                pixel_mm=px,
                block_px=params.block_px,
            )
            for i, j, rect in ov
        ],
    )
    gains = np.ones((n, 4))
    for ch in range(3):
        gains[:, ch] = solve_gains(
            n, [(s.i, s.j, s.color_mean_i[ch], s.color_mean_j[ch], s.n_px) for s in stats]
        )
    gains[:, 3] = solve_gains(
        n, [(s.i, s.j, s.gloss_mean_i, s.gloss_mean_j, s.n_px) for s in stats]
    )
    centre = (origin[0] + shape[1] * px / 2, origin[1] + shape[0] * px / 2)
    hp = solve_height_planes(n, stats, centre_mm=centre)
    for k in range(n):
        a, bx, by = hp[k]
        # world x = origin_x + (C + 0.5) px; y likewise with R
        a0 = a + bx * (origin[0] + 0.5 * px - centre[0]) + by * (origin[1] + 0.5 * px - centre[1])
        old = placements[k].correction.plane
        placements[k] = replace(
            placements[k],
            correction=TileCorrection(
                gain_rgb=(float(gains[k, 0]), float(gains[k, 1]), float(gains[k, 2])),
                gain_gloss=float(gains[k, 3]),
                plane=(old[0] + a0, old[1] + by * px, old[2] + bx * px),
            ),
        )
    seams = _seam_metrics(stats, hp, gains[:, :3], centre)
    phase(f"harmonisation ({len(stats)} overlaps)")

    pair_reports: list[PairReport] = []
    res_all = pair_residuals(sol.positions_px, [PairOffset(r.i, r.j, r.offset_px) for r in results])
    constrained: set[int] = set()
    for r, res in zip(results, res_all, strict=True):
        if r.score < fm.score_threshold:
            status = "dropped_score"
        elif (r.i, r.j) in kept_set:
            status = "kept"
            constrained |= {r.i, r.j}
        else:
            status = "dropped_residual"
        seam = seams.get((r.i, r.j))
        pair_reports.append(
            PairReport(
                tile_i=ids[r.i],
                tile_j=ids[r.j],
                expected_px=r.expected_px,
                offset_px=r.offset_px,
                score=r.score,
                residual_px=float(res),
                status=status,  # type: ignore[arg-type]
                seam_step_um=None if seam is None else seam[0],
                seam_gain_mismatch=None if seam is None else seam[1],
            )
        )
    tiles = [
        TileReport(
            tile_id=ids[k],
            position_px=(float(positions[k, 0]), float(positions[k, 1])),
            shift_from_stage_px=(
                float(sol.positions_px[k, 0] - layout.prior_px[k, 0]),
                float(sol.positions_px[k, 1] - layout.prior_px[k, 1]),
            ),
            gain_rgb=placements[k].correction.gain_rgb,
            gain_gloss=placements[k].correction.gain_gloss,
            height_plane=placements[k].correction.plane,
            constrained=k in constrained or n == 1,
        )
        for k in range(n)
    ]
    notes = []
    if fm.n == 0:
        notes.append("no non-overlapping windows: fixed false-match thresholds used")
    report = StitchReport(
        canvas_shape=shape,
        canvas_origin_mm=origin,
        pixel_mm=px,
        tiles=tiles,
        pairs=pair_reports,
        false_match=fm,
        missing_tiles=list(layout.missing),
        unconstrained_tiles=[t.tile_id for t in tiles if not t.constrained],
        notes=notes,
    )
    ramp = _overlap_widths(results, layout)
    return StitchPlan(
        placements=placements,
        canvas_shape=shape,
        canvas_origin_mm=origin,
        pixel_mm=px,
        ramp_px=ramp,
        report=report,
    )


def windows(shape: tuple[int, int], size: int) -> list[Rect]:
    """Row-major grid of ``size`` windows covering ``shape`` (the last ones clipped)."""
    return [
        (r, min(r + size, shape[0]), c, min(c + size, shape[1]))
        for r in range(0, shape[0], size)
        for c in range(0, shape[1], size)
    ]


def placements_for(plan: StitchPlan, window: Rect, halo: int) -> list[Placement]:
    """The placements whose tile reaches ``window`` grown by ``halo`` (+3 px of taps)."""
    r0, r1, c0, c1 = window
    out = []
    for p in plan.placements:
        oy, ox = p.origin_px
        h, w = p.shape
        reach = halo + 3
        if oy + h > r0 - reach and oy < r1 + reach and ox + w > c0 - reach and ox < c1 + reach:
            out.append(p)
    return out
