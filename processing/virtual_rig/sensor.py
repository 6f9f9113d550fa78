"""The camera sensor: illuminance → photo-electrons → noisy raw codes (DN).

The D800E's 14-bit DN at the full preset; quarter-DN 16-bit codes at the
binned presets (``SensorModel.binned``).

Random numbers come from a numpy Generator per (seed, frame name, row chunk),
so a frame's bytes depend only on the seed, never on the worker count.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from processing.virtual_rig.errors import RenderError

if TYPE_CHECKING:
    from processing.virtual_rig.rig import CameraModel

F32 = npt.NDArray[np.float32]

#: Below this mean the shot noise is drawn from the exact Poisson law; above it
#: the normal approximation (skewness 1/√λ ≤ 0.1) is used because it is ~4× faster.
POISSON_EXACT_BELOW_E = 100.0


#: Fractional bits of a binned preset's mean: its codes are 4 × the D800E's DN.
BINNED_FRACTION_BITS = 2


@dataclass(frozen=True)
class SensorModel:
    """The raw response of one virtual pixel: the D800E's, binned at reduced presets.

    ``electrons_per_lux_s`` converts sensor-plane illuminance × time to
    photo-electrons (ISO-100 saturation at ~0.8 lux·s ↔ 45 000 e⁻ for one
    4.88 µm D800E pixel). The defaults are one D800E pixel (the full preset):
    14-bit DN, black level 600, clip at 16383. ``binned`` gives the sensor of a
    reduced preset, whose codes are quarter DN. "DN" in every field and
    everywhere downstream means this sensor's output code; read ``bits``,
    ``black_level_dn`` and ``max_dn`` from here, never assume the D800E's.
    """

    bits: int = 14
    gain_e_per_dn: float = 2.75
    read_noise_e: float = 3.0
    black_level_dn: float = 600.0
    full_well_e: float = 45000.0
    electrons_per_lux_s: float = 57000.0
    dark_current_e_per_s: float = 0.5
    #: Saturation code, the clip of every frame: ``2**bits - 1`` for the D800E.
    max_dn: int = 16383

    def __post_init__(self) -> None:
        if not 1 <= self.bits <= 16:
            raise RenderError(f"sensor bits must be 1..16 (uint16 frames), got {self.bits}")
        if not self.black_level_dn < self.max_dn <= (1 << self.bits) - 1:
            raise RenderError(
                f"sensor max_dn {self.max_dn} must exceed the black level "
                f"{self.black_level_dn:g} and fit in {self.bits} bits"
            )

    @classmethod
    def binned(cls, k: float) -> SensorModel:
        """k × k D800E pixels binned in software, reported as their mean in quarter DN.

        The same sensor area in k² pixels: a virtual pixel collects k² the
        photo-electrons (and dark current), the read noise of k² reads adds in
        quadrature (× k), the full well is k² pixels'. The mean of the k²
        pixels' 14-bit codes is stored with 2 fractional bits, as 16-bit codes
        = 4 × the D800E's DN: black level 2400, clip 65532 = 4 × 16383 (the
        mean of k² clipped 14-bit codes can never exceed 16383, and the same
        clip keeps the saturation in electrons), gain k² × 2.75 / 4 e⁻/code.
        Rounding to a quarter DN adds 1/12 code² (1/192 DN², 16 × less than
        whole DN): below the shot noise down to ~0.1 % albedo (1/16 at 0.04 s:
        0.011 DN² there), comparable to the read noise of a black pixel.
        ``k = 1`` is the D800E itself, 14-bit DN exactly (bit-identical frames).
        """
        if k < 1:
            raise RenderError(f"binning factor must be >= 1, got {k}")
        d = cls()
        if k == 1:
            return d
        a = k * k
        q = 1 << BINNED_FRACTION_BITS
        return cls(
            bits=d.bits + BINNED_FRACTION_BITS,
            gain_e_per_dn=d.gain_e_per_dn * a / q,
            read_noise_e=d.read_noise_e * k,
            black_level_dn=d.black_level_dn * q,
            full_well_e=d.full_well_e * a,
            electrons_per_lux_s=d.electrons_per_lux_s * a,
            dark_current_e_per_s=d.dark_current_e_per_s * a,
            max_dn=d.max_dn * q,
        )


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
