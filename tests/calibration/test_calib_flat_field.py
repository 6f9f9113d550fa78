"""The Spectralon flat field removes vignetting and the light's fall-off to within 1 %."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from calibration_fixtures import Calibrated

from processing.calibration.calibration_file import load_flat_field
from processing.calibration.flat_field import fit_flat_field, reflectance_image
from processing.calibration.frame_index import load_frame, read_index
from processing.virtual_rig.calibration import render_calibration

BLOCK = 16  # px: block means average out shot noise (~0.7 % per pixel) to < 0.1 %


def block_means(image: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
    h, w = image.shape[:2]
    hb, wb = h // BLOCK, w // BLOCK
    cut = image[: hb * BLOCK, : wb * BLOCK].reshape(hb, BLOCK, wb, BLOCK, -1)
    return np.asarray(cut.mean(axis=(1, 3)), dtype=np.float64)


def spread(image: npt.NDArray[np.float32], raw: npt.NDArray[np.uint16], black: float) -> float:
    """Largest relative deviation of a block mean from the median block, on the white only.

    Blocks where the target does not cover the field (the gloss camera sees
    past the simulated 320 mm Spectralon at +x) are left out.
    """
    m = block_means(image)
    signal = raw.astype(np.float32) - np.float32(black)
    covered = (signal >= 0.15 * np.percentile(signal, 90)).astype(np.float32)
    on_target = block_means(covered) == 1.0  # blocks wholly on the white
    med = np.median(m[on_target])
    return float(np.max(np.abs(m[on_target] / med - 1.0)))


@pytest.mark.parametrize("key", ("left", "right", "gloss_pol90"))
def test_flat_field_flattens_its_own_spectralon_frame(calibrated: Calibrated, key: str) -> None:
    folder = calibrated.archive.calibration_path()
    assert folder is not None
    entry = calibrated.doc.flat_field_entry(key)
    frame = next(f for f in read_index(folder).frames if f.name == entry.source_frame)
    raw = load_frame(folder, frame)
    flat = load_flat_field(calibrated.file, calibrated.doc, key)
    black = calibrated.doc.black_level_dn
    corrected = reflectance_image(raw, flat, black_level_dn=black, exposure_s=frame.exposure_s)
    uncorrected = raw.astype(np.float32) - black
    assert spread(uncorrected, raw, black) > 0.03  # the vignetting is really there
    assert spread(corrected, raw, black) < 0.01
    assert np.median(corrected) == pytest.approx(0.99, abs=0.01)


@pytest.mark.parametrize("camera", ("left", "right"))
def test_flat_field_flattens_a_second_spectralon_frame(calibrated: Calibrated, camera: str) -> None:
    """An independent frame (new noise) of the white, corrected with the stored flat field."""
    second = render_calibration(
        calibrated.true_rig, kind="spectralon", seed=991, cameras=(camera,)
    ).frames[0]
    flat = load_flat_field(calibrated.file, calibrated.doc, camera)
    corrected = reflectance_image(
        second.image,
        flat,
        black_level_dn=calibrated.doc.black_level_dn,
        exposure_s=second.exposure_s,
    )
    assert spread(corrected, second.image, calibrated.doc.black_level_dn) < 0.01


def test_floor_keeps_dark_corners_bounded() -> None:
    """A frame dark in one corner: the relative response never drops below the floor."""
    h, w = 64, 96
    v, u = np.mgrid[0:h, 0:w]
    signal = 8000.0 * np.clip(1.0 - ((u / w) ** 2 + (v / h) ** 2) / 1.2, 0.0, None)
    raw = (signal[..., None] + 600.0).repeat(3, axis=2).astype(np.uint16)
    flat = fit_flat_field(raw, black_level_dn=600.0, exposure_s=0.04, floor=0.1, block_px=4)
    assert float(flat.relative.min()) == pytest.approx(0.1, abs=1e-6)
    assert float(flat.relative.max()) == pytest.approx(1.0, abs=1e-6)
