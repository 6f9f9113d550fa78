"""The camera sensor: illuminance → photo-electrons → noisy raw codes (DN).

The D800E's 14-bit DN at the full preset; quarter-DN 16-bit codes at the
binned presets (``SensorModel.binned``).

Random numbers come from a numpy Generator per (seed, frame name, row chunk),
so a frame's bytes depend only on the seed, never on the worker count.
"""

from __future__ import annotations

import zlib

import numpy as np
import numpy.typing as npt

from processing.virtual_rig.rig import CameraModel, SensorModel

F32 = npt.NDArray[np.float32]

#: Below this mean the shot noise is drawn from the exact Poisson law; above it
#: the normal approximation (skewness 1/√λ ≤ 0.1) is used because it is ~4× faster.
POISSON_EXACT_BELOW_E = 100.0


def frame_rng(seed: int, frame_name: str, chunk: int) -> np.random.Generator:
    """The Generator for one row chunk of one frame."""
    return np.random.default_rng(
        np.random.SeedSequence([seed, zlib.crc32(frame_name.encode()), chunk])
    )


def sensor_illuminance_per_luminance(cam: CameraModel) -> float:
    """Sensor-plane lux per cd/m² of scene luminance on the optical axis.

    ``E = π T L / (4 N_w²)`` with the working f-number ``N_w = N (1 + m)``
    (the lens focused at the tile centre, magnification ``m = f / (u − f)``).
    The cos⁴ fall-off off-axis is applied per pixel by the renderer.
    """
    # Focus distance along the axis to the painting plane: unchanged by the gantry.
    u = float(cam.centre[2] / max(-cam.optical_axis[2], 1e-6))
    m = cam.focal_length_mm / max(u - cam.focal_length_mm, 1e-6)
    n_w = cam.f_number * (1.0 + m)
    return float(np.pi * cam.lens_transmission / (4.0 * n_w * n_w))


def expose(
    illuminance_lux: F32,
    exposure_s: float,
    sensor: SensorModel,
    rng: np.random.Generator | None,
) -> npt.NDArray[np.uint16]:
    """Raw DN of one exposure.

    Parameters
    ----------
    illuminance_lux : array, any shape, float32
        Sensor-plane illuminance per pixel (and channel), lux.
    exposure_s : float
        Shutter time, seconds.
    sensor : SensorModel
    rng : Generator or None
        ``None`` renders the noise-free expectation (still quantised and clipped).

    Returns
    -------
    uint16 array, same shape: black level + signal, 0 … ``sensor.max_dn``, never rescaled.
    """
    electrons = illuminance_lux * np.float32(exposure_s * sensor.electrons_per_lux_s) + np.float32(
        sensor.dark_current_e_per_s * exposure_s
    )
    electrons = np.minimum(electrons, np.float32(sensor.full_well_e * 4.0))
    if rng is not None:
        read = np.float32(sensor.read_noise_e)
        # Shot and read noise are independent Gaussians here: one draw of their sum.
        z = rng.standard_normal(electrons.shape, dtype=np.float32)
        noisy = electrons + np.sqrt(electrons + read * read) * z
        low = electrons < POISSON_EXACT_BELOW_E
        if low.any():
            shot = rng.poisson(electrons[low]).astype(np.float32)
            noisy[low] = shot + read * rng.standard_normal(shot.shape, dtype=np.float32)
        electrons = noisy
    electrons = np.minimum(electrons, np.float32(sensor.full_well_e))
    dn = electrons / np.float32(sensor.gain_e_per_dn) + np.float32(sensor.black_level_dn)
    return np.clip(np.rint(dn), 0, sensor.max_dn).astype(np.uint16)
