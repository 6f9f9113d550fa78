"""Colour correction from the ColorChecker SG frame: patch sampling, a 3 × 3 fit, ΔE2000.

The camera's flat-fielded reflectance RGB of each of the 140 patches is
mapped to CIE XYZ under D50 (the chart's reference illuminant) by one 3 × 3
matrix: first by linear least squares in XYZ, then refined to minimise the
patches' CIEDE2000 differences (colour-science's ``delta_E``, method
"CIE 2000", with a robust Cauchy loss of scale 1 ΔE) so the error that is
reported is the error that is fitted, and patches that no matrix can reach
do not bias the others.
Reference values are colour-science's "ColorCheckerSG - After November 2014".
"""

from __future__ import annotations

from dataclasses import dataclass

import colour
import cv2
import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from processing.virtual_rig.rig import PinholeModel

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
CHART_NAME = "ColorCheckerSG - After November 2014"
D50_XY = np.asarray(colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D50"])


@dataclass(frozen=True)
class ChartPatch:
    """A patch of the chart: name, reference xyY under D50, centre on the painting plane (mm)."""

    name: str
    xyy_d50: tuple[float, float, float]
    centre_mm: tuple[float, float]


@dataclass(frozen=True, eq=False)
class ColorFit:
    """A fitted colour matrix and how well it does on the chart.

    Attributes
    ----------
    matrix_xyz_d50 : (3, 3) camera reflectance RGB (column vector) -> XYZ D50 (Y = 1 white)
    delta_e2000 : (N,) CIEDE2000 per patch, in ``names`` order
    names : patch names
    """

    matrix_xyz_d50: F64
    delta_e2000: F64
    names: tuple[str, ...]

    @property
    def matrix_linear_srgb(self) -> F64:
        """(3, 3) camera RGB -> linear sRGB (D65, Bradford-adapted from D50)."""
        return xyz_d50_to_linear_srgb_matrix() @ self.matrix_xyz_d50

    @property
    def mean_delta_e(self) -> float:
        """Mean ΔE2000 over the patches."""
        return float(np.mean(self.delta_e2000))

    @property
    def max_delta_e(self) -> float:
        """Largest ΔE2000 over the patches."""
        return float(np.max(self.delta_e2000))


def xyz_d50_to_linear_srgb_matrix() -> F64:
    """(3, 3) XYZ (D50) -> linear sRGB (D65) with Bradford adaptation, from colour-science."""
    rows = colour.XYZ_to_RGB(
        np.eye(3),
        colour.RGB_COLOURSPACES["sRGB"],
        illuminant=D50_XY,
        chromatic_adaptation_transform="Bradford",
        apply_cctf_encoding=False,
    )
    return np.asarray(rows, dtype=np.float64).T


def reference_patches(
    centres_mm: dict[str, tuple[float, float]],
) -> tuple[ChartPatch, ...]:
    """The chart's patches with colour-science's reference xyY and the given centres.

    Raises ``KeyError`` naming a patch the reference chart does not have.
    """
    data = colour.CCS_COLOURCHECKERS[CHART_NAME].data
    out = []
    for name, centre in centres_mm.items():
        if name not in data:
            raise KeyError(f"patch {name!r} is not in colour-science's {CHART_NAME!r}")
        x, y, big_y = (float(v) for v in data[name])
        out.append(ChartPatch(name=name, xyy_d50=(x, y, big_y), centre_mm=centre))
    return tuple(out)


def sample_patches(
    reflectance: F32,
    camera: PinholeModel,
    patches: tuple[ChartPatch, ...],
    *,
    sample_mm: float = 5.0,
    step_mm: float = 0.25,
    offset_px: tuple[float, float] = (0.0, 0.0),
) -> F64:
    """Median reflectance RGB of each patch's central square, seen through the calibrated camera.

    Parameters
    ----------
    reflectance : (H, W, 3) flat-fielded frame of the chart
    camera : calibrated camera, world frame at the chart's stage position
    patches : the patches, centres on z = 0
    sample_mm : side of the central square sampled, mm (the patches are 9 mm;
        the margin absorbs pose error and edge blur)
    step_mm : spacing of the sample points, mm
    offset_px : image shift (du, dv) of the chart from its projection (``chart_offset_px``)

    Returns
    -------
    (N, 3) float64 median reflectance RGB; NaN for a patch outside the frame.
    """
    offs = np.arange(-sample_mm / 2, sample_mm / 2 + 1e-9, step_mm)
    gx, gy = np.meshgrid(offs, offs)
    out = np.full((len(patches), 3), np.nan)
    h, w = reflectance.shape[:2]
    for i, p in enumerate(patches):
        pts = np.stack(
            [gx.ravel() + p.centre_mm[0], gy.ravel() + p.centre_mm[1], np.zeros(gx.size)], axis=1
        )
        uv = camera.project(pts) + np.asarray(offset_px)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
        if not inside.all():
            continue
        vals = cv2.remap(
            np.ascontiguousarray(reflectance, dtype=np.float32),
            uv[:, 0].astype(np.float32).reshape(1, -1),
            uv[:, 1].astype(np.float32).reshape(1, -1),
            cv2.INTER_LINEAR,
        ).reshape(-1, 3)
        out[i] = np.median(vals, axis=0)
    return out


def _lab(xyz: F64) -> F64:
    return np.asarray(colour.XYZ_to_Lab(xyz, D50_XY))


def delta_e2000(rgb: F64, matrix_xyz_d50: F64, patches: tuple[ChartPatch, ...]) -> F64:
    """CIEDE2000 between the corrected camera RGB (N, 3) and the patches' references."""
    xyy = np.array([p.xyy_d50 for p in patches])
    ref = _lab(np.asarray(colour.xyY_to_XYZ(xyy), dtype=np.float64))
    est = _lab(rgb @ matrix_xyz_d50.T)
    return np.asarray(colour.delta_E(est, ref, method="CIE 2000"), dtype=np.float64)


def fit_color_matrix(rgb: F64, patches: tuple[ChartPatch, ...]) -> ColorFit:
    """Fit camera RGB -> XYZ (D50) on the chart, minimising ΔE2000.

    Parameters
    ----------
    rgb : (N, 3) flat-fielded reflectance RGB of the patches (NaN rows are skipped)
    patches : the N patches, same order

    Returns
    -------
    ColorFit with ΔE2000 of every usable patch.
    """
    ok = np.all(np.isfinite(rgb), axis=1)
    if ok.sum() < 12:
        raise ValueError(f"only {int(ok.sum())} chart patches are inside the frame, need 12")
    used = tuple(p for p, k in zip(patches, ok, strict=True) if k)
    x = rgb[ok]
    ref_xyz = np.asarray(colour.xyY_to_XYZ(np.array([p.xyy_d50 for p in used])), dtype=np.float64)
    m0, *_ = np.linalg.lstsq(x, ref_xyz, rcond=None)
    ref_lab = _lab(ref_xyz)

    def residual(m: F64) -> F64:
        est = _lab(x @ m.reshape(3, 3).T)
        return np.asarray(colour.delta_E(est, ref_lab, method="CIE 2000"))

    # Cauchy loss, scale 1 ΔE: the few patches no 3 × 3 matrix can reach (here the ones
    # the renderer clipped to the sRGB gamut) must not pull the matrix off for the rest.
    sol = least_squares(
        residual, m0.T.ravel(), method="trf", loss="cauchy", f_scale=1.0, max_nfev=100
    )
    m = sol.x.reshape(3, 3)
    return ColorFit(
        matrix_xyz_d50=m,
        delta_e2000=delta_e2000(x, m, used),
        names=tuple(p.name for p in used),
    )
