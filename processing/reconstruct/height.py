"""Height of one tile: fringe frames of both 3D cameras → heights on the tile's world grid.

Steps (the paper's section 3.1, and issue 6): wrapped phase per direction and
frequency; unwrapping (temporal with several frequencies, or spatial with the
fringe order fixed by sparse stereo matches, the paper's way); dense matching
by absolute phase; triangulation; best-fit plane; resampling to the grid.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Literal

import numpy as np
import numpy.typing as npt

from processing.reconstruct.errors import FrameInputError, ReconstructionFailedError
from processing.reconstruct.geometry import TileGeometry
from processing.reconstruct.height_grid import (
    GridSpec,
    fill_flagged_holes,
    resample_to_grid,
    sample_camera_map,
)
from processing.reconstruct.phase import wrapped_phase_bracketed
from processing.reconstruct.smoothing import exact_median, smooth_weighted
from processing.reconstruct.stereo import (
    PhaseMaps,
    match_by_phase,
    phase_maps,
    plane_guess_map,
    sparse_matches,
)
from processing.reconstruct.threads import run_strips
from processing.reconstruct.triangulate import Plane, fit_plane, triangulate_pixels
from processing.reconstruct.unwrap import fix_fringe_order, spatial_unwrap, temporal_unwrap

F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]
FrameSource = Callable[[str], npt.NDArray[np.uint16]]
UnwrapMethod = Literal["auto", "temporal", "spatial"]

#: Height uncertainty at which the quality is 0.5, µm (the issue's 10 µm RMSE target).
QUALITY_SIGMA_UM = 10.0


def period_tag(period: float) -> str:
    """Frame-name tag of a fringe period, as the routine writes it (16 → "16", 12.5 → "12p5")."""
    return f"{period:g}".replace(".", "p")


@dataclass(frozen=True)
class FringeSet:
    """Which fringe frames the tile holds: periods (projector px, coarse → fine) and steps."""

    periods_px: tuple[float, ...]
    steps: tuple[int, ...]
    directions: tuple[str, ...] = ("h", "v")
    #: Exposure brackets: (frame-name suffix, exposure as a multiple of the base set's),
    #: ascending, e.g. (("_x8", 8.0),); empty for the paper's single exposure.
    brackets: tuple[tuple[str, float], ...] = ()

    def names(self, camera: str, direction: str, index: int, suffix: str = "") -> list[str]:
        """Frame names of one camera, direction and frequency, in step order.

        ``suffix`` selects an exposure bracket's set (``""``: the base set).
        """
        tag = period_tag(self.periods_px[index])
        return [
            f"{camera}_fringe_{direction}_p{tag}_s{k}{suffix}" for k in range(self.steps[index])
        ]


@dataclass(frozen=True)
class SensorParams:
    """Raw sensor constants for noise and validity, from the calibration and the rig's sensor."""

    black_level_dn: float
    saturation_dn: int
    gain_e_per_dn: float
    read_noise_e: float


@dataclass(frozen=True, eq=False)
class HeightResult:
    """Heights of one tile on its grid.

    Attributes
    ----------
    grid : GridSpec
    z_um : (rows, cols) float32, height above the calibrated painting plane z = 0, µm;
        holes filled (see ``valid``)
    valid : (rows, cols) bool, measured (False where filled)
    sigma_um : (rows, cols) float32, 1-σ height uncertainty from modulation and noise
    quality : (rows, cols) float32 in [0, 1], ``1 / (1 + (σ / 10 µm)²)``, 0 where not measured
    plane : best-fit plane of the triangulated points (world mm)
    method : unwrapping used ("temporal" or "spatial")
    n_matches : sparse stereo matches used (0 for temporal)
    """

    grid: GridSpec
    z_um: F32
    valid: BoolArray
    sigma_um: F32
    quality: F32
    plane: Plane
    method: str
    n_matches: int


#: What unwrapping keeps of a wrapped phase: phase (rad), σ (rad), valid.
_Phase = tuple[F32, F32, BoolArray]


def _phase_maps(
    frames: FrameSource, fringes: FringeSet, camera: str, direction: str, sensor: SensorParams
) -> list[_Phase]:
    out = []
    for i in range(len(fringes.periods_px)):
        stack = [frames(n) for n in fringes.names(camera, direction, i)]
        # Brackets: frames are memory maps, read a block of rows at a time for all sets.
        sets = [(1.0, stack)] + [
            (m, [frames(n) for n in fringes.names(camera, direction, i, suffix)])
            for suffix, m in fringes.brackets
        ]
        w = wrapped_phase_bracketed(
            sets,
            black_level_dn=sensor.black_level_dn,
            saturation_dn=sensor.saturation_dn,
            gain_e_per_dn=sensor.gain_e_per_dn,
            read_noise_e=sensor.read_noise_e,
        )
        out.append((w.phase, w.sigma_rad, w.valid))  # modulation and offset are let go
    return out


def _coords(
    frames: FrameSource,
    fringes: FringeSet,
    geometry: TileGeometry,
    sensor: SensorParams,
    method: str,
    threads: int = 1,
) -> tuple[dict[str, F32], dict[str, F32], int]:
    """Projector coordinate maps per "<camera>_<direction>", their σ (px) and the match count."""
    keys = [f"{c}_{d}" for c in ("left", "right") for d in ("h", "v")]
    wp: dict[str, list[_Phase]] = {}

    def phase_of(i: int) -> None:
        c, d = keys[i].split("_")
        wp[keys[i]] = _phase_maps(frames, fringes, c, d, sensor)

    run_strips(phase_of, range(len(keys)), threads)
    p_fine = fringes.periods_px[-1]
    sigma = {k: wp[k][-1][1] * np.float32(p_fine / (2 * np.pi)) for k in keys}
    valid = {c: wp[f"{c}_h"][-1][2] & wp[f"{c}_v"][-1][2] for c in ("left", "right")}
    if method == "temporal":
        coords = {
            k: temporal_unwrap([x[0] for x in wp[k]], fringes.periods_px, valid[k.split("_")[0]])
            for k in keys
        }
        return coords, sigma, 0
    # The paper's way: spatial unwrapping, fringe order fixed by sparse stereo matches.
    lp, rp = sparse_matches(
        frames("left_color"),
        frames("right_color"),
        black_level_dn=sensor.black_level_dn,
        threads=threads,
    )
    width = geometry.left.width
    period_cam_px = p_fine * width / 800.0 * 1.2  # projector spans ~1.2 camera widths
    decimation = max(1, int(period_cam_px // 12))
    unwrapped: dict[str, tuple[F32, npt.NDArray[np.int32]]] = {}

    def unwrap_of(i: int) -> None:
        k = keys[i]
        unwrapped[k] = spatial_unwrap(wp[k][-1][0], valid[k.split("_")[0]], decimation=decimation)

    run_strips(unwrap_of, range(len(keys)), threads)
    wp.clear()
    coords = {}

    def fix_of(i: int) -> None:
        d = ("h", "v")[i]
        (ul, ll), (ur, lr) = unwrapped[f"left_{d}"], unwrapped[f"right_{d}"]
        coords[f"left_{d}"], coords[f"right_{d}"] = fix_fringe_order(
            ul, ll, ur, lr, lp, rp, period_px=p_fine
        )

    run_strips(fix_of, range(2), threads)
    unwrapped.clear()
    return coords, sigma, len(lp)


def _dense_strip(
    r0: int,
    *,
    rows: int,
    geometry: TileGeometry,
    left_coords: tuple[F32, F32],
    right_maps: PhaseMaps,
    sigma: tuple[F32, F32],
    gap_limit_mm: float,
    out: tuple[F32, F32],
    point: Literal["midpoint", "left"] = "left",
) -> None:
    """Match, triangulate and write left rows ``r0 : r0 + rows`` (points and pair σ).

    The points are taken on the left pixel's ray (``point="left"``): the left pixel is
    exact, the match carries the noise, so the resampling's xy check then sees only its
    own convergence, not the right ray's lateral noise.
    """
    left, right = geometry.left, geometry.right
    r1 = min(left.height, r0 + rows)
    planes, sig_px = out
    assert planes.flags.c_contiguous and sig_px.flags.c_contiguous  # written through flat views
    gu, gv = plane_guess_map(left, right, range(r0, r1))
    lh, lv = left_coords[0][r0:r1], left_coords[1][r0:r1]
    m = match_by_phase(lh, lv, right_maps, gu, gv)
    w = left.width
    # Flat indices into the strip (rows r0:r1): 1-D gathers and scatters, not 2-D ones.
    u, v, res = m.u.reshape(-1), m.v.reshape(-1), m.residual_px.reshape(-1)
    f = np.flatnonzero(np.isfinite(res) & np.isfinite(lh).reshape(-1) & np.isfinite(lv).reshape(-1))
    # Accept a residual within the 0.05 px tolerance or within 3 σ of the pair's noise:
    # where the noise is ~ the map's slope (full resolution) the noisy bilinear map
    # often has no exact root, and a fixed tolerance rejected good matches (holes).
    s_r = sample_right_sigma(sigma[1], u[f], v[f])
    s_pair = np.hypot(sigma[0][r0:r1].reshape(-1)[f], s_r)
    keep = res[f] < np.maximum(np.float32(0.05), np.float32(3.0) * s_pair)
    f, s_pair = f[keep], s_pair[keep]
    if f.size == 0:
        return
    rr, cc = np.divmod(f, w)
    ru, rv = u[f].astype(np.float64), v[f].astype(np.float64)
    x, y, z, gap = triangulate_pixels(
        left, right, cc.astype(np.float64), rr.astype(np.float64) + r0, ru, rv, point=point
    )
    jr = np.clip(np.round(rv).astype(np.intp), 0, right.height - 1)
    jc = np.clip(np.round(ru).astype(np.intp), 0, right.width - 1)
    jac = right_maps.jacobian.reshape(-1, 4)[jr * right.width + jc]
    limit = epipolar_gap_limit_mm(
        s_pair, jac, fixed_mm=gap_limit_mm, footprint_mm=left.footprint_mm()
    )
    good = np.flatnonzero(gap < limit)
    at = f[good] + r0 * w
    for plane, val in zip(planes, (x, y, z), strict=True):
        plane.reshape(-1)[at] = val[good]
    sig_px.reshape(-1)[at] = s_pair[good]


def reconstruct_height(
    frames: FrameSource,
    fringes: FringeSet,
    geometry: TileGeometry,
    grid: GridSpec,
    *,
    sensor: SensorParams,
    unwrap: UnwrapMethod = "auto",
    max_gap_px: float = 2.0,
    smoothing_px: float = 0.0,
    block_rows: int = 64,
    threads: int = 1,
) -> HeightResult:
    """Height map of one tile on ``grid``.

    Parameters
    ----------
    frames : callable name → (H, W) or (H, W, 3) uint16 raw frame
    fringes : FringeSet of the archive's pattern set
    geometry : TileGeometry at the tile's stage position (calibrated)
    grid : GridSpec of the tile
    unwrap : "auto" (temporal when there are several frequencies, else spatial),
        "temporal", or "spatial" (the paper's: on the finest frequency only)
    max_gap_px : rays passing further apart than this many camera footprints are rejected
    smoothing_px : σ of the noise-weighted Gaussian applied to the absolute-phase maps,
        camera pixels (0 = none); trades lateral resolution for height noise
    block_rows : left-camera rows matched and triangulated together
    threads : row strips (and phase maps) worked on at once; NumPy and OpenCV
        release the GIL in the array work, so threads share the cores

    Returns
    -------
    HeightResult
    """
    method = unwrap
    if method == "auto":
        method = "temporal" if len(fringes.periods_px) > 1 else "spatial"
    if method == "temporal" and len(fringes.periods_px) < 2:
        raise FrameInputError("temporal unwrapping needs several fringe frequencies")
    if method == "spatial" and len(fringes.periods_px) > 1:
        fringes = replace(fringes, periods_px=fringes.periods_px[-1:], steps=fringes.steps[-1:])
    coords, sigma, n_matches = _coords(frames, fringes, geometry, sensor, method, threads)
    keys = list(coords)

    def smooth(i: int) -> None:
        k = keys[i]
        coords[k], sigma[k] = smooth_weighted(coords[k], sigma[k], sigma_px=smoothing_px)

    run_strips(smooth, range(len(keys)), threads)
    left, right = geometry.left, geometry.right
    h, w = left.height, left.width
    del sigma["left_h"], sigma["right_h"]  # only weights of the smoothing
    right_maps = phase_maps(coords.pop("right_h"), coords.pop("right_v"), threads=threads)
    # Planar (3, H, W): each coordinate plane is contiguous for the resampling's remaps.
    planes = np.full((3, h, w), np.nan, np.float32)
    sig_px = np.full((h, w), np.nan, np.float32)  # projector-px σ of the matched pair
    work = partial(
        _dense_strip,
        rows=block_rows,
        geometry=geometry,
        left_coords=(coords.pop("left_h"), coords["left_v"]),
        right_maps=right_maps,
        sigma=(sigma["left_v"], sigma["right_v"]),
        gap_limit_mm=max_gap_px * left.footprint_mm(),
        out=(planes, sig_px),
    )
    run_strips(work, range(0, h, block_rows), threads)
    del work, right_maps
    points = np.moveaxis(planes, 0, -1)  # (H, W, 3) view
    idx = np.flatnonzero(np.isfinite(planes[2]))
    if idx.size < 100:
        raise ReconstructionFailedError(f"only {idx.size} pixels triangulated")
    idx = idx[:: max(1, idx.size // 200_000)]
    plane = fit_plane(np.stack([p.reshape(-1)[idx] for p in planes], 1).astype(np.float64))
    del idx
    # σ of height from the projector-coordinate σ: mm per projector px on the painting,
    # over the stereo parallax factor 2 tan(half the ray angle).
    mm_per_proj = _mm_per_projector_px(points, coords["left_v"])
    cos_angle = float(left.optical_axis @ right.optical_axis)
    parallax = 2.0 * np.tan(0.5 * np.arccos(np.clip(cos_angle, -1.0, 1.0)))
    sigma_mm_cam = sig_px * np.float32(mm_per_proj / parallax)
    cx = grid.origin_x_mm + 0.5 * grid.cols * grid.pixel_mm
    cy = grid.origin_y_mm + 0.5 * grid.rows * grid.pixel_mm
    z_mm, xy_err, var_factor = resample_to_grid(
        points,
        left,
        grid,
        z_start_mm=float(plane.z(np.array(cx), np.array(cy))),
        noise_smoothing_px=smoothing_px,  # smoothed pixels' noise is correlated (H4)
        threads=threads,
    )
    valid = np.isfinite(z_mm) & (xy_err < 0.5 * grid.pixel_mm)
    # σ read NaN-aware, as the heights are: a plain bilinear read left a valid cell next to
    # an unmatched pixel without σ (quality 0; 0.77 % of the valid full-resolution cells).
    sig_ok = np.isfinite(sigma_mm_cam)
    sig_w = sample_camera_map(
        np.stack([np.where(sig_ok, sigma_mm_cam, 0.0), sig_ok], axis=-1).astype(np.float32),
        left,
        grid,
        z_mm,
        threads=threads,
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma_cell = np.where(sig_w[..., 1] > 0, sig_w[..., 0] / sig_w[..., 1], np.nan)
    sigma_um = sigma_cell.astype(np.float32) * np.sqrt(var_factor) * np.float32(1000.0)
    z_um = np.where(valid, z_mm * np.float32(1000.0), np.float32(np.nan)).astype(np.float32)
    z_filled = fill_flagged_holes(z_um, ~valid)
    quality = quality_from_sigma(sigma_um, valid)
    return HeightResult(
        grid=grid,
        z_um=z_filled,
        valid=valid,
        sigma_um=np.where(valid, sigma_um, np.float32(np.nan)).astype(np.float32),
        quality=quality,
        plane=plane,
        method=method,
        n_matches=n_matches,
    )


def quality_from_sigma(sigma_um: F32, valid: npt.NDArray[np.bool_]) -> F32:
    """The quality map: 1 / (1 + (σ / ``QUALITY_SIGMA_UM``)²) where valid, 0 elsewhere.

    ``sigma_um`` (rows, cols) float32, µm (NaN: no σ, quality ~0); returns float32 in [0, 1].
    """
    return np.where(
        valid, 1.0 / (1.0 + (np.nan_to_num(sigma_um, nan=1e6) / QUALITY_SIGMA_UM) ** 2), 0.0
    ).astype(np.float32)


def epipolar_gap_limit_mm(
    sigma_pair_px: F32, jacobian: F32, *, fixed_mm: float, footprint_mm: float, k: float = 3.0
) -> npt.NDArray[np.float64]:
    """Largest accepted gap between a match's two rays, mm, per match.

    The gap is the match's error across the epipolar line. It is accepted within
    ``fixed_mm`` or within ``k`` σ of the match position's noise, whichever is larger:
    the pair's projector-coordinate σ over the right maps' slope √|det J| (projector px
    per camera px) is the position σ in camera px, times the footprint in mm. At full
    resolution a dark pixel's position noise exceeds the fixed 2 footprints, and the
    fixed limit alone rejected good matches (holes).

    Parameters
    ----------
    sigma_pair_px : (N,) float32, projector px, σ of the left–right pair
    jacobian : (N, 4) float32, the right maps' (∂x_h/∂u, ∂x_h/∂v, ∂x_v/∂u, ∂x_v/∂v) at
        the matches (``PhaseMaps.jacobian``; NaN → the fixed limit)
    fixed_mm, footprint_mm : mm
    """
    j = jacobian.astype(np.float64)
    slope = np.sqrt(np.abs(j[:, 0] * j[:, 3] - j[:, 1] * j[:, 2]))
    with np.errstate(invalid="ignore", divide="ignore"):
        noise_mm = k * sigma_pair_px.astype(np.float64) / slope * footprint_mm
    return np.asarray(np.fmax(fixed_mm, noise_mm), np.float64)


def sample_right_sigma(sigma: F32, u: F32, v: F32) -> F32:
    """σ map of the right camera at its matched sub-pixel positions (nearest pixel), any shape."""
    hh, ww = sigma.shape
    c = np.clip(np.round(np.nan_to_num(u)).astype(int), 0, ww - 1)
    r = np.clip(np.round(np.nan_to_num(v)).astype(int), 0, hh - 1)
    return np.asarray(sigma.reshape(-1)[r * ww + c], np.float32)


def _mm_per_projector_px(points: F32, coord_v: F32) -> float:
    dx = np.diff(points[..., 0], axis=1)
    dc = np.diff(coord_v, axis=1)
    ok = np.isfinite(dx) & np.isfinite(dc) & (np.abs(dc) > 1e-3)
    if not ok.any():
        return 0.28
    return float(exact_median(np.abs(dx[ok] / dc[ok])))


def fringe_set_from_names(
    names: Sequence[str],
    periods: Sequence[float],
    steps: Sequence[int],
    exposures_s: Mapping[str, float] | None = None,
) -> FringeSet:
    """The FringeSet of a pattern description, checked against the frame names present.

    Exposure brackets are found by their names (the base names plus ``_x<m>``,
    ``routine.bracket_tag``); a bracket's multiple of the base exposure is read
    from ``exposures_s`` (frame name → exposure, s) when given, else from its name.
    A bracket set must be complete and uniformly exposed.
    """
    fs = FringeSet(tuple(float(p) for p in periods), tuple(int(s) for s in steps))
    present = set(names)
    base = [
        n
        for cam in ("left", "right")
        for d in fs.directions
        for i in range(len(fs.periods_px))
        for n in fs.names(cam, d, i)
    ]
    for n in base:
        if n not in present:
            raise FrameInputError(f"fringe frame {n!r} is not in the tile")
    suffixes = sorted({n[len(base[0]) :] for n in present if n.startswith(base[0] + "_x")})
    brackets = []
    for suffix in suffixes:
        ratios = []
        for n in base:
            if n + suffix not in present:
                raise FrameInputError(f"bracket frame {n + suffix!r} is not in the tile")
            if exposures_s is not None:
                ratios.append(exposures_s[n + suffix] / exposures_s[n])
        try:
            m = float(np.median(ratios)) if ratios else float(suffix[2:])
        except ValueError:
            raise FrameInputError(f"fringe frame {base[0] + suffix!r}: unknown suffix") from None
        if not m > 1.0 or any(abs(r - m) > 1e-6 * m for r in ratios):
            raise FrameInputError(
                f"bracket {suffix!r}: exposures are not one multiple > 1 of the base set's "
                f"(from {min(ratios, default=m):.6g} to {max(ratios, default=m):.6g})"
            )
        brackets.append((suffix, m))
    return replace(fs, brackets=tuple(sorted(brackets, key=lambda b: b[1])))
