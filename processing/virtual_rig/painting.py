"""The ground truth of a painting: the maps the virtual rig renders from.

World frame (see ``docs/virtual-rig.md``): painting plane z = 0, +z towards the
rig, x to the painting's right, y towards its bottom, millimetres. Maps are
row-major: row index along +y, column along +x; pixel (r, c) has its centre at
``(origin_x_mm + (c + 0.5) * pixel_mm, origin_y_mm + (r + 0.5) * pixel_mm)``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

FloatMap = npt.NDArray[np.float32]

_ROTATIONS = (0, 90, 180, 270)


class PaintingError(ValueError):
    """A painting truth whose maps are inconsistent or out of range."""


@dataclass(frozen=True)
class PaintingTruth:
    """Ground-truth appearance of a painting, sampled on a regular grid.

    Attributes
    ----------
    albedo : (H, W, 3) float32
        Diffuse reflectance, linear RGB, in [0, 1].
    height_um : (H, W) float32
        Height above the canvas plane in micrometres, >= 0.
    specular : (H, W) float32
        Specular magnitude rho_s in [0, 1].
    roughness : (H, W) float32
        GGX alpha (about 0.02 for glossy varnish, 0.5 for matte paint), in (0, 1].
    pixel_mm : float
        Sampling pitch in millimetres (0.025 at full resolution).
    name : str
        Human-readable name of the painting.
    origin_x_mm, origin_y_mm : float
        World position of the top-left corner of pixel (0, 0).
    rotation_deg : int
        How far this truth has been turned counter-clockwise (as seen from the
        rig) from the painting's upright orientation: 0, 90, 180 or 270.
    """

    albedo: FloatMap
    height_um: FloatMap
    specular: FloatMap
    roughness: FloatMap
    pixel_mm: float
    name: str
    origin_x_mm: float = 0.0
    origin_y_mm: float = 0.0
    rotation_deg: int = 0

    def __post_init__(self) -> None:
        validate_truth(self)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the maps."""
        h, w = self.height_um.shape
        return int(h), int(w)

    @property
    def size_mm(self) -> tuple[float, float]:
        """(width, height) of the painting in millimetres."""
        h, w = self.shape
        return w * self.pixel_mm, h * self.pixel_mm

    @property
    def centre_mm(self) -> tuple[float, float]:
        """World (x, y) of the painting's centre in millimetres."""
        w, h = self.size_mm
        return self.origin_x_mm + w / 2.0, self.origin_y_mm + h / 2.0

    def moved_to(self, origin_x_mm: float, origin_y_mm: float) -> PaintingTruth:
        """The same painting hung with its top-left corner at a new world position."""
        return replace(self, origin_x_mm=float(origin_x_mm), origin_y_mm=float(origin_y_mm))

    def rotated(self, degrees: int) -> PaintingTruth:
        """The painting turned counter-clockwise (as seen from the rig) about its centre.

        Parameters
        ----------
        degrees : int
            0, 90, 180 or 270. Rotations accumulate in ``rotation_deg``.

        Returns
        -------
        PaintingTruth
            New maps (width and height swap for 90 and 270), centred where this
            painting was centred.
        """
        if degrees not in _ROTATIONS:
            raise PaintingError(f"rotation must be one of {_ROTATIONS}, got {degrees}")
        k = degrees // 90
        # np.rot90 with k>0 turns counter-clockwise as displayed with row 0 on top,
        # which is the view from the rig (x right, y down).
        albedo = np.ascontiguousarray(np.rot90(self.albedo, k, axes=(0, 1)))
        maps = [
            np.ascontiguousarray(np.rot90(m, k))
            for m in (self.height_um, self.specular, self.roughness)
        ]
        cx, cy = self.centre_mm
        h, w = maps[0].shape
        return PaintingTruth(
            albedo=albedo,
            height_um=maps[0],
            specular=maps[1],
            roughness=maps[2],
            pixel_mm=self.pixel_mm,
            name=self.name,
            origin_x_mm=cx - w * self.pixel_mm / 2.0,
            origin_y_mm=cy - h * self.pixel_mm / 2.0,
            rotation_deg=(self.rotation_deg + degrees) % 360,
        )

    def cropped(self, row0: int, row1: int, col0: int, col1: int) -> PaintingTruth:
        """Rows ``row0:row1`` and columns ``col0:col1``, with the origin moved to match.

        Bounds are clipped to the maps; an empty result raises ``PaintingError``.
        """
        h, w = self.shape
        r0, r1 = max(0, row0), min(h, row1)
        c0, c1 = max(0, col0), min(w, col1)
        if r1 <= r0 or c1 <= c0:
            raise PaintingError(f"crop rows {row0}:{row1} cols {col0}:{col1} is empty")
        return PaintingTruth(
            albedo=self.albedo[r0:r1, c0:c1],
            height_um=self.height_um[r0:r1, c0:c1],
            specular=self.specular[r0:r1, c0:c1],
            roughness=self.roughness[r0:r1, c0:c1],
            pixel_mm=self.pixel_mm,
            name=self.name,
            origin_x_mm=self.origin_x_mm + c0 * self.pixel_mm,
            origin_y_mm=self.origin_y_mm + r0 * self.pixel_mm,
            rotation_deg=self.rotation_deg,
        )

    def cropped_mm(
        self, x0: float, y0: float, x1: float, y1: float, *, margin_px: int = 0
    ) -> PaintingTruth:
        """The part covering the world rectangle [x0, x1] x [y0, y1] mm, plus a margin."""
        c0 = int(np.floor((x0 - self.origin_x_mm) / self.pixel_mm)) - margin_px
        c1 = int(np.ceil((x1 - self.origin_x_mm) / self.pixel_mm)) + margin_px
        r0 = int(np.floor((y0 - self.origin_y_mm) / self.pixel_mm)) - margin_px
        r1 = int(np.ceil((y1 - self.origin_y_mm) / self.pixel_mm)) + margin_px
        return self.cropped(r0, r1, c0, c1)

    def pixel_centres_mm(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """World x of each column centre (W,) and world y of each row centre (H,), mm."""
        h, w = self.shape
        xs = self.origin_x_mm + (np.arange(w, dtype=np.float64) + 0.5) * self.pixel_mm
        ys = self.origin_y_mm + (np.arange(h, dtype=np.float64) + 0.5) * self.pixel_mm
        return xs, ys


def validate_truth(truth: PaintingTruth) -> None:
    """Raise ``PaintingError`` naming the first map that breaks the contract."""
    if truth.height_um.ndim != 2:
        raise PaintingError(f"height_um must be (H, W), got shape {truth.height_um.shape}")
    h, w = truth.height_um.shape
    if h == 0 or w == 0:
        raise PaintingError("painting maps are empty")
    expected = {
        "albedo": (h, w, 3),
        "height_um": (h, w),
        "specular": (h, w),
        "roughness": (h, w),
    }
    for name, shape in expected.items():
        arr = getattr(truth, name)
        if not isinstance(arr, np.ndarray) or arr.dtype != np.float32:
            raise PaintingError(
                f"{name} must be a float32 array, got {getattr(arr, 'dtype', type(arr))}"
            )
        if arr.shape != shape:
            raise PaintingError(f"{name} must have shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise PaintingError(f"{name} has non-finite values")
    ranges = {
        "albedo": (0.0, 1.0),
        "specular": (0.0, 1.0),
        "roughness": (1e-4, 1.0),
    }
    for name, (lo, hi) in ranges.items():
        arr = getattr(truth, name)
        if float(arr.min()) < lo or float(arr.max()) > hi:
            raise PaintingError(
                f"{name} must lie in [{lo}, {hi}], "
                f"got [{float(arr.min()):.4g}, {float(arr.max()):.4g}]"
            )
    if float(truth.height_um.min()) < 0.0:
        raise PaintingError(f"height_um must be >= 0, got min {float(truth.height_um.min()):.4g}")
    if not truth.pixel_mm > 0.0:
        raise PaintingError(f"pixel_mm must be positive, got {truth.pixel_mm}")
    if truth.rotation_deg not in _ROTATIONS:
        raise PaintingError(f"rotation_deg must be one of {_ROTATIONS}, got {truth.rotation_deg}")
