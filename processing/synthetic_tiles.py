"""Synthetic per-tile maps cut from a ground-truth painting at known positions (SIMULATED).

Stands in for tile reconstruction (issue 6) when testing and benchmarking the
stitcher. Each tile is the truth resampled (cubic spline, not the stitcher's
Keys kernel) at a true, sub-pixel position that differs from the commanded one
by a stage error, and then degraded the way a real tile differs from its
neighbours: a gain per color channel and for gloss, a height offset and tilt,
sensor noise, unmeasured pixels. Everything written is marked ``simulated``.

The masks are what tile reconstruction would flag on the same relief:
``mask_normal`` (slope > 10°), ``mask_shadow`` (a panel lighting along +y) and
``mask_infilled``, their union with the unmeasured pixels (the pipeline's
gloss is NaN where the height is, so it infills there too). The gloss itself
is the truth's everywhere, never infilled; the set has no LED-panel geometry,
so no pixel is flagged for a mirror lobe off the panel.

Positions are (row, col) px of a tile's pixel (0, 0) on the painting's grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from processing.tile_maps import (
    PlannedTileEntry,
    TileMaps,
    TileMapsInfo,
    TileMapsSetInfo,
    write_tile_maps,
    write_tile_maps_set_info,
)
from processing.virtual_rig.painting import PaintingTruth


@dataclass(frozen=True)
class TileDegradation:
    """How tiles differ from the truth and from each other.

    Attributes
    ----------
    stage_error_px : max |true - commanded| position on each axis, px (uniform)
    gain_sigma : std of each tile's per-channel color gain and gloss gain around 1
    height_offset_um : max |height offset| per tile, µm (uniform)
    tilt_um_per_mm : max |tilt| per tile on each axis, µm/mm (uniform)
    color_noise : std of additive color noise, reflectance
    height_noise_um : std of additive height noise, µm
    gloss_noise : std of additive gloss noise
    dropout_fraction : fraction of pixels marked unmeasured (in small discs)
    """

    stage_error_px: float = 3.0
    gain_sigma: float = 0.04
    height_offset_um: float = 30.0
    tilt_um_per_mm: float = 0.5
    color_noise: float = 0.003
    height_noise_um: float = 1.0
    gloss_noise: float = 0.005
    dropout_fraction: float = 0.002


@dataclass(frozen=True)
class SyntheticScan:
    """Synthetic tiles and what they were cut with.

    Attributes
    ----------
    tiles : present tiles (missing ones left out)
    set_info : the tilemaps.json describing the planned grid
    true_px : {tile_id: (row, col)} true position of each present tile's pixel (0, 0)
    commanded_px : {tile_id: (row, col)} commanded (nominal) position
    missing : planned tiles without maps
    replaced : tiles whose content was cut from elsewhere (outliers)
    gains : {tile_id: (g_r, g_g, g_b, g_gloss)} gains applied to each tile
    height_planes : {tile_id: (offset µm, tilt_x µm/mm, tilt_y µm/mm)} added to each tile
    """

    tiles: list[TileMaps]
    set_info: TileMapsSetInfo
    true_px: dict[str, tuple[float, float]]
    commanded_px: dict[str, tuple[float, float]]
    missing: list[str] = field(default_factory=list)
    replaced: list[str] = field(default_factory=list)
    gains: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    height_planes: dict[str, tuple[float, float, float]] = field(default_factory=dict)


def _overlaps(overlap: float | tuple[float, float]) -> tuple[float, float]:
    return (overlap, overlap) if isinstance(overlap, float | int) else overlap


def painting_shape_for(
    rows: int,
    cols: int,
    tile_px: tuple[int, int],
    overlap: float | tuple[float, float],
    margin_px: int,
) -> tuple[int, int]:
    """(rows, cols) of the truth needed for a grid of tiles plus a margin on each side.

    ``overlap`` is one fraction for both axes or (rows, cols) fractions.
    """
    oy, ox = _overlaps(overlap)
    sy = round(tile_px[0] * (1 - oy))
    sx = round(tile_px[1] * (1 - ox))
    return (rows - 1) * sy + tile_px[0] + 2 * margin_px, (cols - 1) * sx + tile_px[
        1
    ] + 2 * margin_px


def _lanczos_weights(t: float, a: int = 6) -> NDArray[np.float64]:
    """2a taps at offsets -a+1 .. a from floor(position), for a fractional position t in [0, 1)."""
    x = np.arange(-a + 1, a + 1, dtype=np.float64) - t
    w = np.sinc(x) * np.sinc(x / a)
    return w / w.sum()


def _cut(
    src: NDArray[np.float32], pos: tuple[float, float], shape: tuple[int, int]
) -> NDArray[np.float32]:
    """Truth sampled at (r + pos[0], c + pos[1]) for an (h, w) tile.

    Separable Lanczos-6 (windowed sinc), deliberately not the stitcher's Keys
    cubic, so the test does not grade an interpolator against itself.
    """
    a = 6
    iy, ix = math.floor(pos[0]), math.floor(pos[1])
    wy = _lanczos_weights(pos[0] - iy, a)
    wx = _lanczos_weights(pos[1] - ix, a)
    h, w = shape
    crop = src[iy - a + 1 : iy + h + a, ix - a + 1 : ix + w + a].astype(np.float64)
    tmp = sum(wy[k] * crop[k : k + h] for k in range(2 * a))
    out = sum(wx[k] * tmp[:, k : k + w] for k in range(2 * a))
    return np.asarray(out, dtype=np.float32)


def _slope_deg(height_um: NDArray[np.float32], pixel_mm: float) -> NDArray[np.float32]:
    gy, gx = np.gradient(height_um.astype(np.float64), pixel_mm * 1000.0)
    return np.degrees(np.arctan(np.hypot(gy, gx))).astype(np.float32)


def _dropouts(
    shape: tuple[int, int], fraction: float, rng: np.random.Generator
) -> NDArray[np.bool_]:
    """True where measured: small unmeasured discs covering about ``fraction`` of the tile."""
    valid = np.ones(shape, dtype=bool)
    if fraction <= 0:
        return valid
    radius = 3
    n = max(1, round(fraction * shape[0] * shape[1] / (math.pi * radius**2)))
    yy, xx = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    disc = yy**2 + xx**2 <= radius**2
    for _ in range(n):
        r = int(rng.integers(radius, shape[0] - radius))
        c = int(rng.integers(radius, shape[1] - radius))
        valid[r - radius : r + radius + 1, c - radius : c + radius + 1] &= ~disc
    return valid


def cut_tiles(
    truth: PaintingTruth,
    *,
    rows: int,
    cols: int,
    tile_px: tuple[int, int],
    overlap: float | tuple[float, float],
    degradation: TileDegradation | None = None,
    seed: int = 0,
    missing: tuple[str, ...] = (),
    replaced: tuple[str, ...] = (),
    color_dtype: str = "uint16",
    on_tile: Callable[[TileMaps], None] | None = None,
) -> SyntheticScan:
    """Cut a rows x cols grid of degraded tiles from ``truth`` (SIMULATED).

    Parameters
    ----------
    truth
        Ground truth; must be at least ``painting_shape_for(...)`` with a margin of
        ``ceil(stage_error_px) + 8`` px.
    tile_px
        (rows, cols) of every tile.
    overlap
        Nominal fraction shared by neighbours: one for both axes, or (rows, cols).
    missing
        Tile ids (``rRR_cCC``) to leave out.
    replaced
        Tile ids whose content is cut from a far-away, unrelated part of the truth
        (a false match for any registration), at the commanded position.
    color_dtype
        ``"uint16"`` or ``"float32"`` color maps.
    on_tile
        If given, each tile is handed to it as soon as it is cut (e.g. written to
        disk) and not kept: the returned scan's ``tiles`` is then empty, so a
        full-resolution set never has to fit in memory.
    """
    deg = degradation or TileDegradation()
    rng = np.random.default_rng(seed)
    px = truth.pixel_mm
    margin = math.ceil(deg.stage_error_px) + 8
    need = painting_shape_for(rows, cols, tile_px, overlap, margin)
    if truth.shape[0] < need[0] or truth.shape[1] < need[1]:
        raise ValueError(f"truth {truth.shape} too small for the grid, need {need}")
    oy, ox = _overlaps(overlap)
    sy = round(tile_px[0] * (1 - oy))
    sx = round(tile_px[1] * (1 - ox))
    th, tw = tile_px
    planned: list[PlannedTileEntry] = []
    tiles: list[TileMaps] = []
    true_px: dict[str, tuple[float, float]] = {}
    commanded_px: dict[str, tuple[float, float]] = {}
    gains_out: dict[str, tuple[float, float, float, float]] = {}
    planes_out: dict[str, tuple[float, float, float]] = {}
    for r in range(rows):
        for c in range(cols):
            tid = f"r{r:02d}_c{c:02d}"
            cmd = (float(margin + r * sy), float(margin + c * sx))
            err = rng.uniform(-deg.stage_error_px, deg.stage_error_px, 2)
            true = (cmd[0] + float(err[0]), cmd[1] + float(err[1]))
            centre_mm = ((cmd[1] + tw / 2) * px, (cmd[0] + th / 2) * px)
            planned.append(
                PlannedTileEntry(tile_id=tid, row=r, col=c, x_mm=centre_mm[0], y_mm=centre_mm[1])
            )
            commanded_px[tid] = cmd
            gains = 1.0 + rng.normal(0.0, deg.gain_sigma, 4)
            offset = rng.uniform(-deg.height_offset_um, deg.height_offset_um)
            tilt = rng.uniform(-deg.tilt_um_per_mm, deg.tilt_um_per_mm, 2)
            if tid in missing:
                continue
            src_pos = true
            if tid in replaced:
                # content from the diagonally opposite part of the painting, flipped
                src_pos = (need[0] - th - true[0], need[1] - tw - true[1])
            albedo = _cut(truth.albedo, src_pos, tile_px)
            height = _cut(truth.height_um, src_pos, tile_px)
            spec = _cut(truth.specular, src_pos, tile_px)
            if tid in replaced:
                albedo, height, spec = albedo[::-1, ::-1], height[::-1, ::-1], spec[::-1, ::-1]
            slope = _slope_deg(height, px)
            valid = _dropouts(tile_px, deg.dropout_fraction, rng)
            color = albedo * gains[:3].astype(np.float32)
            color = color + rng.normal(0.0, deg.color_noise, color.shape).astype(np.float32)
            yy = (np.arange(th, dtype=np.float32) * px)[:, None]
            xx = (np.arange(tw, dtype=np.float32) * px)[None, :]
            h_t = height + np.float32(offset) + np.float32(tilt[0]) * xx + np.float32(tilt[1]) * yy
            h_t = h_t + rng.normal(0.0, deg.height_noise_um, h_t.shape).astype(np.float32)
            gloss = spec * np.float32(gains[3]) + rng.normal(0, deg.gloss_noise, spec.shape).astype(
                np.float32
            )
            h_t = np.where(valid, h_t, np.nan).astype(np.float32)
            if color_dtype == "uint16":
                col_out = np.round(np.clip(color, 0, 1) * 65535).astype(np.uint16)
            else:
                col_out = color.astype(np.float32)
            col_out[~valid] = 0
            gy = np.gradient(height.astype(np.float64), px * 1000.0, axis=0)
            m_normal = slope > 10.0
            # simulated cast shadow: faces turned from a panel lighting along +y at 55°
            m_shadow = np.degrees(np.arctan(-gy)) > 35.0
            info = TileMapsInfo(
                tile_id=tid,
                row=r,
                col=c,
                stage_commanded_mm=centre_mm,
                stage_reported_mm=(
                    (true[1] + tw / 2) * px + float(rng.normal(0, 0.002)),
                    (true[0] + th / 2) * px + float(rng.normal(0, 0.002)),
                ),
                pixel_mm=px,
                shape=tile_px,
                origin_mm=(cmd[1] * px, cmd[0] * px),
                color_dtype=color_dtype,  # type: ignore[arg-type]
                simulated=True,
            )
            tile = TileMaps(
                info=info,
                color_linear=col_out,
                height_um=h_t,
                gloss=gloss.astype(np.float32),
                mask_normal=m_normal.astype(np.uint8),
                mask_shadow=m_shadow.astype(np.uint8),
                mask_infilled=(m_normal | m_shadow | ~valid).astype(np.uint8),
                quality=np.clip(1.0 - slope / 45.0, 0.0, 1.0).astype(np.float32)
                * valid.astype(np.float32),
                valid=valid.astype(np.uint8),
            )
            if on_tile is None:
                tiles.append(tile)
            else:
                on_tile(tile)
            true_px[tid] = true
            gains_out[tid] = (float(gains[0]), float(gains[1]), float(gains[2]), float(gains[3]))
            planes_out[tid] = (float(offset), float(tilt[0]), float(tilt[1]))
    set_info = TileMapsSetInfo(
        painting=truth.name,
        pixel_mm=px,
        rows=rows,
        cols=cols,
        tile_width_mm=tw * px,
        tile_height_mm=th * px,
        planned=tuple(planned),
        simulated=True,
    )
    return SyntheticScan(
        tiles=tiles,
        set_info=set_info,
        true_px=true_px,
        commanded_px=commanded_px,
        missing=[t for t in missing],
        replaced=[t for t in replaced if t not in missing],
        gains=gains_out,
        height_planes=planes_out,
    )


def write_synthetic_set(root: Path, scan: SyntheticScan, *, exr: bool = True) -> None:
    """Write a synthetic scan as a tile-maps set folder (tilemaps.json + one folder per tile)."""
    write_tile_maps_set_info(root, scan.set_info)
    for t in scan.tiles:
        write_tile_maps(root / t.info.tile_id, t, exr=exr)


def registration_rms_px(
    solved_px: dict[str, tuple[float, float]], true_px: dict[str, tuple[float, float]]
) -> float:
    """RMS of |solved - true| over tiles after removing the mean translation (the gauge), px."""
    ids = sorted(set(solved_px) & set(true_px))
    d = np.array([np.subtract(solved_px[t], true_px[t]) for t in ids], dtype=np.float64)
    d -= d.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))
