"""Light dose on the painting, per area, in lux·hours, from firmware light-on intervals.

The painting is divided into ``cell_mm`` squares (row 0 at its top, column 0 at
its left). A light interval of ``t`` seconds adds ``lux × level × t / 3600`` to
every cell whose centre lies in that light's footprint, centred on the tile
where it was on. The LED panel's level is its PWM fraction (``L/255``); the
projector counts as full white (an upper bound: fringes average half of it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from edge.config import LightSection, PaintingSection
from edge.journal import LightRow

LIGHTS = ("LED", "PROJ")


@dataclass
class DoseMap:
    """Accumulated dose, (rows, cols) float64 lux·hours over the painting's cells."""

    painting: PaintingSection
    light: LightSection
    lux_h: npt.NDArray[np.float64]
    on_s: dict[str, float]
    estimated_intervals: int = 0

    @classmethod
    def empty(cls, painting: PaintingSection, light: LightSection) -> DoseMap:
        """No light yet."""
        rows = max(1, math.ceil(painting.height_mm / light.cell_mm))
        cols = max(1, math.ceil(painting.width_mm / light.cell_mm))
        return cls(painting, light, np.zeros((rows, cols)), dict.fromkeys(LIGHTS, 0.0))

    def _footprint(self, src: str, x_mm: float, y_mm: float) -> npt.NDArray[np.bool_]:
        w, h = self.light.led_footprint_mm if src == "LED" else self.light.projector_footprint_mm
        c = self.light.cell_mm
        rows, cols = self.lux_h.shape
        cx = self.painting.origin_x_mm + (np.arange(cols) + 0.5) * c
        cy = self.painting.origin_y_mm + (np.arange(rows) + 0.5) * c
        inside_x = np.abs(cx - x_mm) <= w / 2
        inside_y = np.abs(cy - y_mm) <= h / 2
        return np.asarray(inside_y[:, None] & inside_x[None, :])

    def lux(self, src: str, level: float) -> float:
        """Illuminance on the painting of light ``src`` at ``level`` (fraction of full)."""
        return (self.light.led_lux if src == "LED" else self.light.projector_lux) * level

    def add(self, src: str, level: float, x_mm: float, y_mm: float, seconds: float) -> None:
        """Add one light-on interval."""
        if src not in LIGHTS or seconds <= 0:
            return
        self.on_s[src] += seconds
        self.lux_h[self._footprint(src, x_mm, y_mm)] += self.lux(src, level) * seconds / 3600.0

    def predicted_max(self, x_mm: float, y_mm: float, on_s: dict[str, float], led: float) -> float:
        """The largest cell dose after a tile at (x, y) with these light-on times."""
        extra = np.zeros_like(self.lux_h)
        for src, seconds in on_s.items():
            level = led if src == "LED" else 1.0
            extra[self._footprint(src, x_mm, y_mm)] += self.lux(src, level) * seconds / 3600.0
        return float((self.lux_h + extra).max())

    @property
    def max_lux_h(self) -> float:
        """Dose of the most-exposed cell."""
        return float(self.lux_h.max())

    def to_json(self) -> dict[str, object]:
        """The dose record stored in the archive (``logs/dose.json``)."""
        return {
            "unit": "lux_hours",
            "cell_mm": self.light.cell_mm,
            "origin_mm": [self.painting.origin_x_mm, self.painting.origin_y_mm],
            "rows_top_to_bottom": [[round(v, 6) for v in row] for row in self.lux_h.tolist()],
            "max_lux_h": round(self.max_lux_h, 6),
            "on_s": {k: round(v, 6) for k, v in self.on_s.items()},
            "illuminance_lux": {"LED": self.light.led_lux, "PROJ": self.light.projector_lux},
            "budget_lux_h": self.light.budget_lux_h,
            "estimated_intervals": self.estimated_intervals,
            "note": "from firmware LIGHT events; intervals cut by a crash are counted to the "
            "firmware's maximum on-time (an upper bound) and listed as estimated",
        }


def dose_from_lights(
    rows: Iterable[LightRow], painting: PaintingSection, light: LightSection
) -> DoseMap:
    """The dose map of every closed interval in the journal."""
    dose = DoseMap.empty(painting, light)
    for r in rows:
        if r.off_us is None:
            continue
        dose.add(r.src, r.level, r.x_mm, r.y_mm, (r.off_us - r.on_us) / 1e6)
        dose.estimated_intervals += int(r.estimated)
    return dose
