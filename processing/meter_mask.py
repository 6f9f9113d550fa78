"""Which pixels of a 3D camera image the painting: the fringe meter's masks.

An outer tile's view holds the black beyond the painting's edge (the easel,
the wall). Metered on the whole frame, that black counts as dark painting: the
tile gets an exposure bracket (×16 light on the painting, ×2.35 tile time) and
a base exposure set partly by pixels that are not the painting. These masks
restrict ``processing.exposure.meter_fringe_exposure`` to the pixels whose ray
meets the painting plane (z = 0) inside the painting's rectangle, at least
``margin_mm`` in from its edge (for the relief, a tape-measured rectangle and
the rig model's pose error: the edge masks with the nominal rig).

Pixels are back-projected with the camera model's own rays
(``PinholeModel.rays``: OpenCV distortion, undone iteratively) at the corners
of square cells (64, then 16, then 4 px); a cell whose corners all lie
farther from the rectangle's edge than the cell spans on the plane is wholly
in or out, only the cells the edge may cross are cut smaller, and the last
ones are back-projected pixel by pixel. The mask is
therefore exact to the camera model (not an interpolation) at a small cost.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from processing.exposure import DEFAULT_PAINTING_MARGIN_MM, ExposurePolicy
from processing.virtual_rig.rig import PinholeModel, Rig

BoolMask = npt.NDArray[np.bool_]
F64 = npt.NDArray[np.float64]


class NoPaintingInViewError(ValueError):
    """A camera's view holds no pixel of the painting (less the margin)."""


@dataclass(frozen=True)
class PaintingRect:
    """The painting's rectangle on the painting plane (z = 0), world/gantry mm.

    ``origin`` is its top-left corner (smallest x and y); x to the painting's
    right, y towards its bottom (docs/virtual-rig.md).
    """

    origin_x_mm: float
    origin_y_mm: float
    width_mm: float
    height_mm: float

    def __post_init__(self) -> None:
        if not (self.width_mm > 0 and self.height_mm > 0):
            raise ValueError(
                f"painting rectangle must have a positive size, got "
                f"{self.width_mm} x {self.height_mm} mm"
            )

    def describe(self, margin_mm: float) -> str:
        """Human-readable extent, for error messages."""
        return (
            f"painting x {self.origin_x_mm:g}..{self.origin_x_mm + self.width_mm:g} mm, "
            f"y {self.origin_y_mm:g}..{self.origin_y_mm + self.height_mm:g} mm, "
            f"less a {margin_mm:g} mm margin"
        )


def _plane_points(camera: PinholeModel, u: F64, v: F64) -> tuple[F64, F64]:
    """World (x, y) mm where the rays of pixels (u, v) (1-D, equal length) meet z = 0."""
    origins, d = camera.rays(np.stack([u, v], axis=1))
    t = -origins[:, 2] / d[:, 2]
    return origins[:, 0] + t * d[:, 0], origins[:, 1] + t * d[:, 1]


def _inside_mm(x: F64, y: F64, rect: PaintingRect, margin_mm: float) -> F64:
    """Signed distance-like value, mm: > 0 inside the shrunk rectangle, <= 0 outside.

    Inside, it is the distance to the nearest edge; outside, its magnitude is at
    most the true distance (the largest violated axis), which keeps the cell test safe.
    """
    x0, y0 = rect.origin_x_mm + margin_mm, rect.origin_y_mm + margin_mm
    x1 = rect.origin_x_mm + rect.width_mm - margin_mm
    y1 = rect.origin_y_mm + rect.height_mm - margin_mm
    return np.minimum(np.minimum(x - x0, x1 - x), np.minimum(y - y0, y1 - y))


def _classify(
    camera: PinholeModel,
    painting: PaintingRect,
    margin_mm: float,
    u0: npt.NDArray[np.int64],
    v0: npt.NDArray[np.int64],
    size: int,
) -> tuple[BoolMask, BoolMask]:
    """(inside, unsure) per cell of ``size`` px with top-left pixels (u0, v0).

    A cell is sure when its four corner pixels agree and each lies farther from the
    rectangle's edge than the cell spans on the plane (its longer diagonal, 25 %
    spare for the curvature of the mapping): every pixel of it is then on the same side.
    """
    w, h = camera.width, camera.height
    u1 = np.minimum(u0 + size - 1, w - 1)
    v1 = np.minimum(v0 + size - 1, h - 1)
    cu = np.concatenate([u0, u1, u0, u1]).astype(np.float64)
    cv = np.concatenate([v0, v0, v1, v1]).astype(np.float64)
    x, y = _plane_points(camera, cu, cv)
    n = len(u0)
    x, y = x.reshape(4, n), y.reshape(4, n)
    d = _inside_mm(x, y, painting, margin_mm)
    diagonals = np.hypot(x[3] - x[0], y[3] - y[0]), np.hypot(x[2] - x[1], y[2] - y[1])
    reach = 1.25 * np.maximum(*diagonals)
    sure = np.min(np.abs(d), axis=0) > reach
    inside = np.all(d > 0, axis=0)
    outside = np.all(d <= 0, axis=0)
    return sure & inside, ~(sure & (inside | outside))


def _split(
    u0: npt.NDArray[np.int64], v0: npt.NDArray[np.int64], size: int, sub: int, w: int, h: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Top-left pixels of the ``sub`` px cells of the ``size`` px cells (u0, v0), in the frame."""
    k = np.arange(0, size, sub)
    su = (u0[:, None, None] + k[None, None, :]).repeat(len(k), axis=1)
    sv = (v0[:, None, None] + k[None, :, None]).repeat(len(k), axis=2)
    keep = (su < w) & (sv < h)
    return su[keep], sv[keep]


def painting_mask(
    camera: PinholeModel,
    painting: PaintingRect,
    *,
    margin_mm: float = DEFAULT_PAINTING_MARGIN_MM,
    cells_px: tuple[int, ...] = (64, 16, 4),
) -> BoolMask:
    """The pixels of ``camera`` that image the painting at least ``margin_mm`` inside it.

    Parameters
    ----------
    camera : PinholeModel
        The camera where it is for this tile (``Rig.at_stage(stage).camera(name)``).
    painting : PaintingRect
        The painting's rectangle on the plane z = 0, world mm.
    margin_mm : float >= 0
        Distance in from the painting's edge that is not metered, mm.
    cells_px : tuple of int
        Cell sides, px, each a multiple of the next: the frame is cut into cells of
        the first, the cells the edge may cross into cells of the next, and so on;
        the last level's unsure cells are back-projected pixel by pixel.

    Returns
    -------
    (H, W) bool
        ``camera.height`` rows (image v) by ``camera.width`` columns (image u);
        True where the pixel's ray meets z = 0 inside the shrunk rectangle.

    Raises
    ------
    NoPaintingInViewError
        No pixel of the view lies inside the shrunk rectangle (the message names
        the camera and the rectangle).
    ValueError
        A negative margin, or cell sides that do not divide each other.
    """
    if not margin_mm >= 0.0:
        raise ValueError(f"painting_mask: margin_mm must be >= 0, got {margin_mm}")
    sizes = (*cells_px, 1)
    if not cells_px or any(a < 2 or a % b for a, b in itertools.pairwise(sizes)):
        raise ValueError(f"painting_mask: cells_px {cells_px} must each be >= 2 and divisible")
    w, h = camera.width, camera.height
    top = sizes[0]
    gu, gv = np.meshgrid(np.arange(0, w, top), np.arange(0, h, top))
    inside, unsure = _classify(camera, painting, margin_mm, gu.ravel(), gv.ravel(), top)
    # The first level's cells, expanded to pixels (rows, then columns).
    cells = inside.reshape(gu.shape)
    mask = np.repeat(np.repeat(cells, top, axis=0)[:h], top, axis=1)[:, :w]
    u0, v0 = gu.ravel()[unsure], gv.ravel()[unsure]
    for size, sub in itertools.pairwise(sizes):
        u0, v0 = _split(u0, v0, size, sub, w, h)
        if sub == 1:  # pixels: back-projected one by one
            x, y = _plane_points(camera, u0.astype(np.float64), v0.astype(np.float64))
            mask[v0, u0] = _inside_mm(x, y, painting, margin_mm) > 0
            break
        inside, unsure = _classify(camera, painting, margin_mm, u0, v0, sub)
        iu, iv = _split(u0[inside], v0[inside], sub, 1, w, h)
        mask[iv, iu] = True
        u0, v0 = u0[unsure], v0[unsure]
    if not mask.any():
        raise NoPaintingInViewError(
            f"camera {camera.name}: the view holds no pixel of the {painting.describe(margin_mm)}"
        )
    return mask


def meter_masks(
    rig: Rig,
    stage_xy_mm: tuple[float, float],
    painting: PaintingRect,
    *,
    cameras: Sequence[str] = ("left", "right"),
    margin_mm: float = DEFAULT_PAINTING_MARGIN_MM,
) -> tuple[BoolMask, ...]:
    """``painting_mask`` of each 3D camera of ``rig`` with its carriage at ``stage_xy_mm``.

    Parameters
    ----------
    rig : Rig
        The rig model the metering uses (the edge: its plan's nominal rig).
    stage_xy_mm : (float, float)
        The tile centre on the painting plane, world mm (x, y).
    painting : PaintingRect
    cameras : sequence of str
        Camera names, in the order of the colour frames they meter.
    margin_mm : float
        As ``painting_mask``.

    Returns
    -------
    tuple of (H, W) bool, one per camera

    Raises
    ------
    NoPaintingInViewError
        A camera sees none of the painting.
    """
    at = rig.at_stage(stage_xy_mm)
    return tuple(painting_mask(at.camera(name), painting, margin_mm=margin_mm) for name in cameras)


def policy_meter_masks(
    rig: Rig, stage_xy_mm: tuple[float, float], painting: PaintingRect, policy: ExposurePolicy
) -> tuple[BoolMask, ...] | None:
    """``meter_masks`` at the policy's ``painting_margin_mm``; None when it meters the whole
    frame. ``rig`` is the one the meter knows (the edge and the simulator: the nominal rig)."""
    if policy.painting_margin_mm is None:
        return None
    return meter_masks(rig, stage_xy_mm, painting, margin_mm=policy.painting_margin_mm)


def _holds_painting(camera: PinholeModel, painting: PaintingRect, margin_mm: float) -> bool:
    """True when some pixel of ``camera`` images the shrunk rectangle (cheap: ~32 x 21
    cells, pixel by pixel only when the painting's edge alone crosses the view)."""
    size = max(2, -(-max(camera.width, camera.height) // 32))
    gu, gv = np.meshgrid(np.arange(0, camera.width, size), np.arange(0, camera.height, size))
    inside, unsure = _classify(camera, painting, margin_mm, gu.ravel(), gv.ravel(), size)
    if inside.any():
        return True
    if not unsure.any():
        return False
    try:
        painting_mask(camera, painting, margin_mm=margin_mm)
    except NoPaintingInViewError:
        return False
    return True


def check_views_hold_painting(
    rig: Rig,
    tiles: Iterable[tuple[str, tuple[float, float]]],
    painting: PaintingRect,
    *,
    margin_mm: float = DEFAULT_PAINTING_MARGIN_MM,
    cameras: Sequence[str] = ("left", "right"),
) -> None:
    """Refuse a scan whose tile would meter no painting (before anything is captured).

    A grid planned over the painting always sees it; a view without it means the
    painting's rectangle is wrong or the margin is wider than half the painting.
    Metering the black there would give the longest exposure and a bracket, so
    this is an error rather than a silent whole-frame metering.

    Parameters
    ----------
    rig : Rig
    tiles : iterable of (tile id, (x, y) stage mm)
    painting : PaintingRect
    margin_mm : float
    cameras : sequence of str

    Raises
    ------
    NoPaintingInViewError
        Naming the first such tile and camera, and the rectangle.
    """
    for tile_id, stage in tiles:
        at = rig.at_stage(stage)
        for name in cameras:
            if not _holds_painting(at.camera(name), painting, margin_mm):
                raise NoPaintingInViewError(
                    f"tile {tile_id}: camera {name} (carriage at x {stage[0]:g}, "
                    f"y {stage[1]:g} mm) sees no pixel of the {painting.describe(margin_mm)}"
                )
