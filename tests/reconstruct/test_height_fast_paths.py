"""The height steps' fast paths give their plain forms' values (median, NaN mask, fill, denoise)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from processing.reconstruct.height_grid import _fill_window, fill_flagged_holes
from processing.reconstruct.smoothing import denoise_height, exact_median, keep_or_nan


@pytest.mark.parametrize("n", [7, 1000, 80_005, 300_000, 300_001])
def test_exact_median_is_numpys_median(n: int) -> None:
    rng = np.random.default_rng(n)
    for x in (
        rng.normal(size=n),
        rng.exponential(size=n),  # skewed
        np.round(rng.normal(size=n) * 2),  # many ties
        np.full(n, 3.0),
    ):
        x32 = x.astype(np.float32)
        assert exact_median(x32).tobytes() == np.float32(np.nanmedian(x32)).tobytes()


def test_keep_or_nan_is_np_where_byte_for_byte() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(64, 999)).astype(np.float32)
    x[3, :10] = np.nan
    keep = rng.random(x.shape) < 0.5
    want = np.where(keep, x, np.float32(np.nan))
    got = keep_or_nan(x, keep)
    assert got.dtype == np.float32 and got.tobytes() == want.tobytes()


def test_windowed_hole_fill_equals_the_whole_map_fill() -> None:
    rng = np.random.default_rng(2)
    z = np.cumsum(rng.normal(size=(300, 500)), axis=1).astype(np.float32)
    holes = rng.random(z.shape) < 0.002
    holes[0:20, 0:30] = True  # at a corner
    holes[150:190, 200:320] = True  # far from measured pixels at its centre
    holes[-1, -1] = True
    z[holes] = np.nan
    z[50:53, 60:63] = np.nan  # unknown but not flagged: stays NaN, serves no neighbour
    known = np.isfinite(z) & ~holes
    whole = _fill_window(z, holes, known)
    windowed = fill_flagged_holes(z, holes)  # < 2 % unknown: the windowed path
    assert windowed.tobytes() == whole.tobytes()
    assert np.isfinite(windowed[holes]).all()


def _denoise_reference(z, s, ok, *, sigma_px, above, cliff, rho1):  # type: ignore[no-untyped-def]
    """denoise_height's formula pixel by pixel, float64."""
    zo, so = z.astype(np.float64), s.astype(np.float64)
    rows, cols = z.shape
    offs = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
    for r in range(rows):
        for c in range(cols):
            if not ok[r, c] or not s[r, c] > above:
                continue
            ws = []
            for dr, dc in offs:
                rr, cc = r + dr, c + dc
                if not (0 <= rr < rows and 0 <= cc < cols) or not ok[rr, cc]:
                    continue
                if (dr, dc) != (0, 0) and abs(z[rr, cc] - z[r, c]) > cliff * np.hypot(
                    s[r, c], s[rr, cc]
                ):
                    continue
                w = np.exp(-0.5 * (dr * dr + dc * dc) / sigma_px**2) / s[rr, cc] ** 2
                ws.append((w, dr, dc, rr, cc))
            total = sum(w for w, *_ in ws)
            zo[r, c] = sum(w * z[rr, cc] for w, _, _, rr, cc in ws) / total
            var = 0.0
            for wa, ar, ac, ra, ca in ws:
                for wb, br, bc, rb, cb in ws:
                    rho = rho1 ** ((ar - br) ** 2 + (ac - bc) ** 2)
                    if rho >= 1e-3:
                        var += wa * s[ra, ca] * wb * s[rb, cb] * rho
            so[r, c] = np.sqrt(var) / total
    return zo, so


@pytest.mark.parametrize("above", [0.0, 3.0])
def test_packed_denoise_follows_its_formula(above: float) -> None:
    rng = np.random.default_rng(3)
    rows, cols = 23, 31
    s = rng.uniform(1.0, 6.0, (rows, cols)).astype(np.float32)
    z = (rng.normal(size=(rows, cols)) * s).astype(np.float32)
    z[:, 20:] += 100.0  # a cliff: not smoothed across
    ok = rng.random((rows, cols)) > 0.1
    kw: dict[str, Any] = dict(
        sigma_px=1.0, above_um=above, neighbour_correlation=0.6, cliff_sigmas=3.0
    )
    zd, sd = denoise_height(z, np.where(ok, s, np.nan).astype(np.float32), ok, **kw)
    zr, sr = _denoise_reference(z, s, ok, sigma_px=1.0, above=above, cliff=3.0, rho1=0.6)
    np.testing.assert_allclose(zd[ok], zr[ok], rtol=0, atol=2e-4)
    np.testing.assert_allclose(sd[ok], sr[ok], rtol=1e-5)
    assert (zd[~ok] == z[~ok]).all()
    z2, s2 = denoise_height(
        z, np.where(ok, s, np.nan).astype(np.float32), ok, block_rows=5, threads=2, **kw
    )
    assert z2.tobytes() == zd.tobytes() and s2.tobytes() == sd.tobytes()
