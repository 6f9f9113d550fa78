"""Helpers of the virtual-rig tests (fixtures live in conftest.py)."""

from __future__ import annotations

import numpy as np

from processing.virtual_rig import PaintingTruth


def flat_truth(
    *,
    size_mm: tuple[float, float] = (320.0, 200.0),
    pixel_mm: float = 0.4,
    albedo: float = 0.5,
    specular: float = 0.0,
    roughness: float = 0.3,
    height_um: np.ndarray | None = None,
) -> PaintingTruth:
    """A uniform painting centred on the world origin."""
    w, h = round(size_mm[0] / pixel_mm), round(size_mm[1] / pixel_mm)
    hm = np.zeros((h, w), np.float32) if height_um is None else height_um.astype(np.float32)
    return PaintingTruth(
        albedo=np.full((h, w, 3), albedo, np.float32),
        height_um=hm,
        specular=np.full((h, w), specular, np.float32),
        roughness=np.full((h, w), roughness, np.float32),
        pixel_mm=pixel_mm,
        name="flat test",
        origin_x_mm=-w * pixel_mm / 2,
        origin_y_mm=-h * pixel_mm / 2,
    )
