"""Infill of masked gloss pixels: local maximum (the paper) or Poisson (optional).

Arrays are (rows, cols) float32 on the tile grid.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt
from scipy import ndimage, sparse
from scipy.sparse.linalg import spsolve

F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]


def local_max(values: F32, usable: BoolArray, *, radius_px: float) -> F32:
    """Largest usable value within ``radius_px`` of every pixel (−inf where there is none).

    The disc is approximated by the union of three rectangles (an octagon within
    8 % of the disc's area), which keeps the cost independent of the radius
    (separable max filters).

    Parameters
    ----------
    values : (rows, cols) float32 (NaN = not measured, never used)
    usable : (rows, cols) bool, pixels that may supply the maximum
    radius_px : reach, grid pixels

    Returns
    -------
    (rows, cols) float32
    """
    r = max(1, round(radius_px))
    src = np.where(usable & np.isfinite(values), values, np.float32(-np.inf)).astype(np.float32)
    a = max(1, round(r * 0.924))  # cos 22.5°: the octagon's half-width
    b = max(1, round(r * 0.383))  # sin 22.5°
    best = np.full_like(src, -np.inf)
    for kw, kh in ((2 * a + 1, 2 * b + 1), (2 * b + 1, 2 * a + 1), (2 * (a + b) // 2 + 1,) * 2):
        k = cv2.getStructuringElement(cv2.MORPH_RECT, (kw, kh))
        best = np.maximum(
            best, cv2.dilate(src, k, borderType=cv2.BORDER_CONSTANT, borderValue=-np.inf)
        )
    return best


def local_max_infill(gloss: F32, mask: BoolArray, *, radius_px: float) -> F32:
    """Fill masked pixels with the maximum of the unmasked pixels within ``radius_px``.

    The paper's rule (40 px at 25 µm), with the octagon of ``local_max``.
    Masked pixels with no unmasked pixel in reach stay NaN.

    Parameters
    ----------
    gloss : (rows, cols) float32 (NaN = not measured)
    mask : (rows, cols) bool, True = replace
    radius_px : reach, grid pixels
    """
    best = local_max(gloss, ~mask, radius_px=radius_px)
    out = gloss.copy()
    fill = mask & np.isfinite(best)
    out[fill] = best[fill]
    out[mask & ~np.isfinite(best)] = np.nan
    return out


def poisson_infill(gloss: F32, mask: BoolArray) -> F32:
    """Fill masked pixels by solving Laplace's equation with the unmasked pixels as boundary.

    The smoothest membrane through the surrounding values (Pérez et al. 2003
    with a zero guidance field). One sparse direct solve over the masked
    pixels: fine for reduced tiles; a full-resolution tile with ~10 % masked
    needs minutes.

    Parameters
    ----------
    gloss : (rows, cols) float32
    mask : (rows, cols) bool, True = replace
    """
    known = np.isfinite(gloss) & ~mask
    unknown = ~known
    if not unknown.any() or not known.any():
        return gloss.copy()
    rows, cols = gloss.shape
    idx = np.full(gloss.shape, -1, np.int64)
    n = int(unknown.sum())
    idx[unknown] = np.arange(n)
    rr, cc = np.nonzero(unknown)
    data, ii, jj = [], [], []
    rhs = np.zeros(n)
    diag = np.zeros(n)
    vals = np.nan_to_num(gloss.astype(np.float64))
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        r2, c2 = rr + dr, cc + dc
        inside = (r2 >= 0) & (r2 < rows) & (c2 >= 0) & (c2 < cols)
        diag[inside] += 1.0
        rs, cs, me = r2[inside], c2[inside], np.flatnonzero(inside)
        nb_unknown = unknown[rs, cs]
        ii.append(me[nb_unknown])
        jj.append(idx[rs[nb_unknown], cs[nb_unknown]])
        data.append(-np.ones(int(nb_unknown.sum())))
        np.add.at(rhs, me[~nb_unknown], vals[rs[~nb_unknown], cs[~nb_unknown]])
    ii.append(np.arange(n))
    jj.append(np.arange(n))
    data.append(diag)
    a = sparse.csr_matrix(
        (np.concatenate(data), (np.concatenate(ii), np.concatenate(jj))), shape=(n, n)
    )
    # Unknown regions not touching a known pixel are singular: pin them by a tiny diagonal.
    lab, _ = ndimage.label(unknown)
    touching = np.unique(lab[ndimage.binary_dilation(known) & unknown])
    isolated = ~np.isin(lab[unknown], touching)
    a = a + sparse.diags(np.where(isolated, 1e-9, 0.0))
    sol = spsolve(a.tocsc(), rhs)
    out = gloss.copy()
    out[unknown] = np.where(isolated, np.nan, sol).astype(np.float32)
    return out
