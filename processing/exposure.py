"""Metered fringe exposure and exposure brackets, from a tile's white-lit colour frames.

The fringe pattern's peak (A + B = full white) lights a pixel like the colour
frame's projector white does, so the colour frame taken at ``exposure_s``
predicts every fringe frame's level at any other exposure by the ratio of
the exposure times (the sensor is linear above black). One exposure serves
both 3D cameras, because both expose together for each projected pattern:
the most restrictive camera sets it. Where a share of the view stays dark at
that exposure, the fringe set is taken again ``bracket_ratio`` times longer
(Zhang & Yau 2009, "High dynamic range scanning technique"); processing then
uses, per pixel, the longest exposure that did not saturate.

Pure numpy; the same function runs on the edge (real frames) and in the
virtual rig (SIMULATED frames).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

#: Default margin in from the painting's edge that the meter leaves out, mm: the edge's
#: nominal rig model is off the as-built rig by ~3 mm (sigma) on the painting (0.3 deg,
#: 1 mm mounting errors, ``perturbed_rig``), plus the relief and a tape-measured rectangle.
DEFAULT_PAINTING_MARGIN_MM = 10.0


@dataclass(frozen=True)
class ExposurePolicy:
    """How the fringe exposure is metered and when it is bracketed.

    Attributes
    ----------
    target_fraction : float in (0, 1]
        Level the metered percentile reaches at the base exposure, fraction of
        full scale (``max_dn - black``); below 1 to leave room for noise and for
        fringe pixels brighter than the colour frame's percentile.
    percentile : float in (0, 100]
        Percentile of the brightest colour channel's net DN (per pixel) metered.
    max_gain, min_gain : float
        The base exposure stays within ``nominal × [min_gain, max_gain]``.
    bracket_ratio : float
        The bracket's exposure, multiple of the base; ``<= 1`` disables brackets.
    bracket_dark_fraction : float in [0, 1]
        Bracket when more than this share of a camera's pixels stays below
        ``full scale / bracket_ratio`` in the fringe channel at the base exposure.
    fringe_channel : int
        Colour channel the fringe frames record (the D800E's green, 1): the
        dark test reads it, because the fringes' noise floor is in that channel.
    sample_step : int >= 1
        Every ``sample_step``-th row and column is metered (a full D800E frame
        is 36 M values; 1 in 16 pixels keeps the percentile within a DN or two).
    painting_margin_mm : float >= 0 or None
        For the callers that know the painting's rectangle (the edge, ``paintscan
        simulate``): meter only the pixels that image the painting at least this far
        in from its edge (``processing.meter_mask``); None meters the whole frame.
        The meter itself takes the masks it is given.
    """

    target_fraction: float = 0.85
    percentile: float = 99.9
    max_gain: float = 8.0
    min_gain: float = 0.125
    bracket_ratio: float = 8.0
    bracket_dark_fraction: float = 0.02
    fringe_channel: int = 1
    sample_step: int = 4
    painting_margin_mm: float | None = DEFAULT_PAINTING_MARGIN_MM

    def __post_init__(self) -> None:
        checks = (
            (0.0 < self.target_fraction <= 1.0, "target_fraction must be in (0, 1]"),
            (0.0 < self.percentile <= 100.0, "percentile must be in (0, 100]"),
            (0.0 < self.min_gain <= 1.0 <= self.max_gain, "need 0 < min_gain <= 1 <= max_gain"),
            (math.isfinite(self.bracket_ratio), "bracket_ratio must be finite"),
            (0.0 <= self.bracket_dark_fraction <= 1.0, "bracket_dark_fraction must be in [0, 1]"),
            (self.fringe_channel in (0, 1, 2), "fringe_channel must be 0, 1 or 2"),
            (self.sample_step >= 1, "sample_step must be >= 1"),
            (
                self.painting_margin_mm is None or self.painting_margin_mm >= 0.0,
                "painting_margin_mm must be >= 0 (or None: the whole frame)",
            ),
        )
        for ok, message in checks:
            if not ok:
                raise ValueError(f"ExposurePolicy: {message}")

    @property
    def brackets_enabled(self) -> bool:
        """False when ``bracket_ratio <= 1``."""
        return self.bracket_ratio > 1.0


@dataclass(frozen=True)
class FringeExposure:
    """The metered fringe exposure of one tile.

    Attributes
    ----------
    base_s : float
        Exposure of the base fringe set, seconds.
    brackets : tuple of float
        Extra fringe sets, as multiples of ``base_s`` (e.g. ``(8.0,)`` or ``()``).
    metered_fraction : float
        Level of the metered percentile at ``base_s``, fraction of full scale
        (the most restrictive camera's; above 1 means it clips there).
    dark_fraction : float
        Share of pixels below ``full scale / bracket_ratio`` in the fringe channel
        at ``base_s`` (the darkest camera's); 0 when brackets are disabled.
    clipped_fraction : float
        Share of colour pixels (any channel) at saturation in the metering frames
        (the worse camera's). A large share means the percentile was clipped and
        the metering under-estimates the brightness: retake colour shorter.
    metered_share : float in (0, 1]
        Share of each camera's (sampled) frame that was metered, the smaller
        camera's: 1 for the whole frame, less when masks left out the view
        beyond the painting's edge (NaN for a fixed exposure).
    """

    base_s: float
    brackets: tuple[float, ...]
    metered_fraction: float
    dark_fraction: float
    clipped_fraction: float
    metered_share: float = 1.0

    def record(self) -> dict[str, object]:
        """The JSON-ready form stored in tile.json (``capture.fringe_exposure``)."""
        return {
            "base_s": self.base_s,
            "brackets": list(self.brackets),
            "metered_fraction": self.metered_fraction,
            "dark_fraction": self.dark_fraction,
            "clipped_fraction": self.clipped_fraction,
            "metered_share": self.metered_share,
        }

    @classmethod
    def from_record(cls, data: Mapping[str, object]) -> FringeExposure:
        """Back from ``record`` (e.g. a journaled metering), checking each value's type.

        ``metered_share`` may be missing (records written before masks existed
        metered the whole frame: 1).

        Raises
        ------
        ValueError
            A key missing, or a value that is not a number (``brackets``: a list of
            numbers); the message names the key.
        """

        def number(key: str, value: object) -> float:
            return record_number(key, value, record="fringe exposure record")

        def get(key: str) -> object:
            if key not in data:
                raise ValueError(f"fringe exposure record: {key} is missing")
            return data[key]

        brackets = get("brackets")
        if not isinstance(brackets, list | tuple):
            raise ValueError(f"fringe exposure record: brackets = {brackets!r} is not a list")
        return cls(
            base_s=number("base_s", get("base_s")),
            brackets=tuple(number("brackets", b) for b in brackets),
            metered_fraction=number("metered_fraction", get("metered_fraction")),
            dark_fraction=number("dark_fraction", get("dark_fraction")),
            clipped_fraction=number("clipped_fraction", get("clipped_fraction")),
            metered_share=number("metered_share", data.get("metered_share", 1.0)),
        )


def record_number(key: str, value: object, *, record: str) -> float:
    """``value`` of a JSON record's ``key`` as a float; ``ValueError`` naming ``record`` and
    the key when it is not a number (bool is an int in Python, but never a measurement)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{record}: {key} = {value!r} is not a number")
    return float(value)


def fixed_fringe_exposure(nominal_fringe_s: float) -> FringeExposure:
    """No metering: the nominal exposure, no brackets (levels unknown: NaN)."""
    if not nominal_fringe_s > 0.0:
        raise ValueError(f"nominal_fringe_s must be > 0 s, got {nominal_fringe_s}")
    nan = float("nan")
    return FringeExposure(float(nominal_fringe_s), (), nan, nan, nan, nan)


def meter_fringe_exposure(
    color_frames: Sequence[npt.NDArray[np.uint16]],
    *,
    exposure_s: float,
    nominal_fringe_s: float,
    black_level_dn: float,
    max_dn: int,
    policy: ExposurePolicy,
    masks: Sequence[npt.NDArray[np.bool_] | None] | None = None,
) -> FringeExposure:
    """Meter one tile's fringe exposure from its 3D cameras' colour frames.

    Parameters
    ----------
    color_frames : sequence of (H, W, 3) uint16, one per 3D camera
        Raw DN (rows = image v, columns = image u, channels R, G, B), white-lit
        by the projector; the cameras may differ in size.
    exposure_s : float
        Exposure of ``color_frames``, seconds.
    nominal_fringe_s : float
        The routine's fringe exposure, seconds; the gains are relative to it.
    black_level_dn, max_dn : float, int
        Sensor black level and saturation code (from the rig or calibration).
    policy : ExposurePolicy
    masks : sequence of (H, W) bool or None, one per frame, optional
        The pixels to meter (e.g. those that image the painting, not the
        frame's black surround beyond its edge: ``processing.meter_mask``);
        None meters every pixel. The result's ``metered_share`` says how much.

    Returns
    -------
    FringeExposure

    Raises
    ------
    ValueError
        No frames, a frame that is not (H, W, 3) uint16, a mask of another size
        or with no pixel, or non-physical settings; the message names the frame
        or the setting.
    """
    if len(color_frames) == 0:
        raise ValueError("meter_fringe_exposure: no colour frames given")
    if not (exposure_s > 0.0 and nominal_fringe_s > 0.0):
        raise ValueError(
            f"meter_fringe_exposure: exposures must be > 0 s "
            f"(exposure_s={exposure_s}, nominal_fringe_s={nominal_fringe_s})"
        )
    full = float(max_dn) - float(black_level_dn)
    if not full > 0.0:
        raise ValueError(
            f"meter_fringe_exposure: max_dn {max_dn} must exceed the black level {black_level_dn}"
        )
    for k, f in enumerate(color_frames):
        if not isinstance(f, np.ndarray) or f.dtype != np.uint16:
            raise ValueError(f"meter_fringe_exposure: colour frame {k} is not uint16")
        if f.ndim != 3 or f.shape[2] != 3 or f.shape[0] == 0 or f.shape[1] == 0:
            raise ValueError(
                f"meter_fringe_exposure: colour frame {k} has shape {f.shape}, expected (H, W, 3)"
            )
    if masks is not None and len(masks) != len(color_frames):
        raise ValueError(
            f"meter_fringe_exposure: {len(masks)} masks for {len(color_frames)} colour frames"
        )
    st = policy.sample_step
    levels: list[float] = []  # percentile per camera, net DN at exposure_s
    samples = []
    clipped = 0.0
    share = 1.0
    for k, f in enumerate(color_frames):
        s = f[::st, ::st]
        sampled = s.shape[0] * s.shape[1]
        mask = None if masks is None else masks[k]
        if mask is not None:
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
                raise ValueError(f"meter_fringe_exposure: mask {k} is not a bool array")
            if mask.shape != f.shape[:2]:
                raise ValueError(
                    f"meter_fringe_exposure: mask {k} has shape {mask.shape}, "
                    f"colour frame {k} is {f.shape[:2]}"
                )
            s = s[mask[::st, ::st]]  # (n, 3): the metered pixels only
            if s.shape[0] == 0:
                raise ValueError(f"meter_fringe_exposure: mask {k} selects no sampled pixel")
            share = min(share, s.shape[0] / sampled)
        brightest = s.max(axis=-1)
        clipped = max(clipped, float(np.count_nonzero(brightest >= max_dn)) / brightest.size)
        levels.append(float(np.percentile(brightest, policy.percentile)) - float(black_level_dn))
        samples.append(s[..., policy.fringe_channel])
    # The brightest camera limits the shared exposure; a black view gives no limit.
    level = max(*levels, 1e-6)
    wanted = exposure_s * policy.target_fraction * full / level
    base_s = min(
        max(wanted, nominal_fringe_s * policy.min_gain), nominal_fringe_s * policy.max_gain
    )
    scale = base_s / exposure_s
    dark = 0.0
    if policy.brackets_enabled:
        # A pixel is dark when its full-white level at base_s is below full / ratio,
        # i.e. its bracket (ratio × longer) would still not reach full scale.
        limit = black_level_dn + full / policy.bracket_ratio / scale
        dark = max(float(np.count_nonzero(s < limit)) / s.size for s in samples)
    brackets = (
        (float(policy.bracket_ratio),)
        if policy.brackets_enabled and dark > policy.bracket_dark_fraction
        else ()
    )
    return FringeExposure(
        base_s=float(base_s),
        brackets=brackets,
        metered_fraction=level * scale / full,
        dark_fraction=dark,
        clipped_fraction=clipped,
        metered_share=share,
    )
