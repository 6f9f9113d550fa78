"""Corrected gloss map to printer gloss values (the paper's P = f(G60)^-1 * I_g,cor).

The corrected gloss from processing is relative. It is scaled between a low
and a high reference value of the measured map (the measured minimum and
maximum by default, as in the paper) onto the printable 60° gloss range, and
each target gloss is turned into a print value through the inverse of the
fitted glossmeter relation, so the printed gloss is linear in the measured one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from processing.export.errors import ExportError
from processing.export.printer_profile import GlossmeterFit, PrintableGloss


@dataclass(frozen=True)
class GlossRange:
    """Reference values of the measured map that map to the printable extremes."""

    low: float
    high: float


@dataclass(frozen=True)
class ClippingReport:
    """How much of the measured gloss falls outside the mapped range.

    Fractions are of the valid (finite) pixels.
    """

    measured_min: float
    measured_max: float
    mapped_low: float
    mapped_high: float
    fraction_below: float
    fraction_above: float
    printable_min_gu: float
    printable_max_gu: float

    @property
    def fraction_clipped(self) -> float:
        """Fraction of pixels clipped at either end."""
        return self.fraction_below + self.fraction_above

    def describe(self) -> str:
        """One plain sentence for the report and the terminal."""
        return (
            f"measured gloss {self.measured_min:.4g}..{self.measured_max:.4g}; "
            f"{self.mapped_low:.4g}..{self.mapped_high:.4g} mapped onto "
            f"{self.printable_min_gu:.1f}..{self.printable_max_gu:.1f} GU; "
            f"{100 * self.fraction_clipped:.2f}% of pixels clipped "
            f"({100 * self.fraction_below:.2f}% below, {100 * self.fraction_above:.2f}% above)"
        )


def measured_gloss_range(
    gloss: NDArray[np.floating], *, low_percentile: float = 0.0, high_percentile: float = 100.0
) -> GlossRange:
    """Reference range of a gloss map from percentiles of its finite values.

    Parameters
    ----------
    gloss
        (H, W) corrected gloss, any units; NaN marks pixels without data.
    low_percentile, high_percentile
        Percentiles (0-100) taken as the matte and glossy ends. 0 and 100 give the
        paper's min-max scaling, so nothing is clipped.
    """
    if not 0.0 <= low_percentile < high_percentile <= 100.0:
        raise ExportError(
            f"gloss percentiles must satisfy 0 <= low < high <= 100, got "
            f"{low_percentile} and {high_percentile}"
        )
    finite = gloss[np.isfinite(gloss)]
    if finite.size == 0:
        raise ExportError("gloss map has no finite values")
    low, high = np.percentile(finite, [low_percentile, high_percentile])
    if high <= low:
        # A uniform map: print it at the middle of the range rather than divide by zero.
        high = low + 1.0
    return GlossRange(low=float(low), high=float(high))


def gloss_to_print_value(
    gloss: NDArray[np.floating],
    *,
    reference: GlossRange,
    fit: GlossmeterFit,
    printable: PrintableGloss,
) -> tuple[NDArray[np.float32], ClippingReport]:
    """Map corrected gloss to print values 0-100.

    Parameters
    ----------
    gloss
        (H, W) corrected gloss (relative units). NaN pixels become print value 0.
    reference
        Measured values mapped to ``printable.min_gu`` and ``printable.max_gu``.
    fit
        Fitted glossmeter relation of the printer.
    printable
        The printable 60° gloss range in GU.

    Returns
    -------
    print_value
        (H, W) float32, 0-100: the input gloss of the printer's gloss layers.
    report
        How much of the measured range was clipped.
    """
    g = np.asarray(gloss, dtype=np.float64)
    finite = np.isfinite(g)
    valid = g[finite]
    span = reference.high - reference.low
    frac = (g - reference.low) / span
    below = float(np.count_nonzero(valid < reference.low)) / max(valid.size, 1)
    above = float(np.count_nonzero(valid > reference.high)) / max(valid.size, 1)
    frac = np.clip(np.where(finite, frac, 0.0), 0.0, 1.0)
    target_gu = printable.min_gu + frac * (printable.max_gu - printable.min_gu)
    pv = fit.print_value(target_gu).astype(np.float32)
    report = ClippingReport(
        measured_min=float(valid.min()) if valid.size else float("nan"),
        measured_max=float(valid.max()) if valid.size else float("nan"),
        mapped_low=reference.low,
        mapped_high=reference.high,
        fraction_below=below,
        fraction_above=above,
        printable_min_gu=printable.min_gu,
        printable_max_gu=printable.max_gu,
    )
    return pv, report
