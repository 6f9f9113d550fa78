"""Smooth random fields defined in millimetres, so a painting looks the same at any pixel size."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from scipy.interpolate import CubicSpline

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Grid:
    """A painting's sampling grid: ``rows`` x ``cols`` pixels of ``pixel_mm``, origin at (0, 0)."""

    rows: int
    cols: int
    pixel_mm: float

    @classmethod
    def for_size(cls, width_mm: float, height_mm: float, pixel_mm: float) -> Grid:
        """The grid covering ``width_mm`` x ``height_mm`` (rounded to whole pixels)."""
        cols = max(1, round(width_mm / pixel_mm))
        rows = max(1, round(height_mm / pixel_mm))
        return cls(rows=rows, cols=cols, pixel_mm=pixel_mm)

    @property
    def width_mm(self) -> float:
        """Width covered by the grid in mm."""
        return self.cols * self.pixel_mm

    @property
    def height_mm(self) -> float:
        """Height covered by the grid in mm."""
        return self.rows * self.pixel_mm

    def x_mm(self) -> F64:
        """Column-centre x coordinates (W,) in mm."""
        return (np.arange(self.cols, dtype=np.float64) + 0.5) * self.pixel_mm

    def y_mm(self) -> F64:
        """Row-centre y coordinates (H,) in mm."""
        return (np.arange(self.rows, dtype=np.float64) + 0.5) * self.pixel_mm


def smooth_field(grid: Grid, *, scale_mm: float, rng: np.random.Generator) -> F64:
    """A zero-mean, unit-std random field with features of about ``scale_mm``.

    White noise on a lattice of ``scale_mm / 4`` spacing laid over the painting
    in millimetres is smoothed and then interpolated at the pixel centres, so the
    field depends on the seed and the painting size, not on the pixel size.

    Returns
    -------
    (H, W) float64
    """
    step = scale_mm / 4.0
    ny = int(np.ceil(grid.height_mm / step)) + 8
    nx = int(np.ceil(grid.width_mm / step)) + 8
    lattice = ndimage.gaussian_filter(rng.standard_normal((ny, nx)), sigma=2.0, mode="wrap")
    lattice = (lattice - lattice.mean()) / max(float(lattice.std()), 1e-12)
    # Lattice node (i, j) sits at ((j - 4) * step, (i - 4) * step) mm. The pixel grid is
    # separable, so interpolate along y then along x with cubic splines (fast, exact knots).
    ly = grid.y_mm() / step + 4.0
    lx = grid.x_mm() / step + 4.0
    along_y = CubicSpline(np.arange(ny), lattice, axis=0)(ly)
    out = CubicSpline(np.arange(nx), along_y, axis=1)(lx)
    return np.asarray(out, dtype=np.float64)


def box_averaged_cos_gain(period_mm: float, pixel_mm: float) -> float:
    """Gain of a cosine of ``period_mm`` averaged over a pixel of ``pixel_mm``.

    A pixel integrates the surface, so ``cos(2 pi x / P)`` becomes
    ``sinc(p / P) cos(2 pi x / P)``. At and past Nyquist (P <= 2p) the term is dropped
    rather than aliased, since the pixel average of such fine detail is ~flat.
    """
    if period_mm <= 2.0 * pixel_mm:
        return 0.0
    return float(np.sinc(pixel_mm / period_mm))
