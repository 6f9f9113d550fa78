"""The printer profile: resolution, layers, inks, glossmeter calibration.

A profile is one TOML file. Example (also shipped as
``processing/data/printer_profile_default.toml``)::

    name = "Elevated printing, 450 dpi"
    resolution_dpi = 450
    layer_thickness_um = 10.0
    max_height_mm = 5.0
    inks = ["C", "M", "Y", "K", "W", "clear"]
    color_icc = ""                  # printer ICC profile; empty = sRGB fallback
    gloss_layers = 6

    [glossmeter]
    model = "power"                 # G60 = g0 + (g1 - g0) * (P / 100) ** gamma
    print_value = [0, 20, 40, 60, 80, 100]
    gloss_units = [4.1, 9.0, 17.5, 30.2, 47.8, 71.0]

    [printable_gloss]
    min_gu = 4.1
    max_gu = 71.0
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from scipy.optimize import curve_fit

from processing.config_errors import key_problems
from processing.export.errors import PrinterProfileError

INCH_MM = 25.4


class GlossmeterTable(BaseModel):
    """Measured 60° gloss of printed patches, one per print value."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    model: Literal["power"] = "power"
    print_value: list[float] = Field(min_length=3)
    gloss_units: list[float] = Field(min_length=3)

    @model_validator(mode="after")
    def _check_pairs(self) -> GlossmeterTable:
        if len(self.print_value) != len(self.gloss_units):
            raise ValueError(
                f"glossmeter.print_value has {len(self.print_value)} entries but "
                f"glossmeter.gloss_units has {len(self.gloss_units)}"
            )
        p = np.asarray(self.print_value)
        if np.any(p < 0) or np.any(p > 100):
            raise ValueError("glossmeter.print_value must lie in 0..100")
        if np.any(np.diff(p) <= 0):
            raise ValueError("glossmeter.print_value must be strictly increasing")
        if np.any(np.asarray(self.gloss_units) < 0):
            raise ValueError("glossmeter.gloss_units must be >= 0")
        return self


class PrintableGloss(BaseModel):
    """The 60° gloss range the printer can make, in gloss units."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    min_gu: float = Field(ge=0)
    max_gu: float = Field(gt=0)

    @model_validator(mode="after")
    def _check_order(self) -> PrintableGloss:
        if self.max_gu <= self.min_gu:
            raise ValueError("printable_gloss.max_gu must be larger than min_gu")
        return self


class PrinterProfile(BaseModel):
    """Everything export needs to know about the printer."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    resolution_dpi: float = Field(default=450.0, gt=0, le=4800)
    layer_thickness_um: float = Field(default=10.0, gt=0, le=1000)
    max_height_mm: float = Field(default=5.0, gt=0, le=100)
    inks: list[str] = Field(default_factory=lambda: ["C", "M", "Y", "K", "W", "clear"])
    color_icc: str = ""
    gloss_layers: int = Field(default=6, ge=1, le=32)
    glossmeter: GlossmeterTable
    printable_gloss: PrintableGloss

    @property
    def pixel_mm(self) -> float:
        """Planar pixel pitch of the printer, mm."""
        return INCH_MM / self.resolution_dpi


@dataclass(frozen=True)
class GlossmeterFit:
    """Fitted relation G60 = g0 + (g1 - g0) * (P / 100) ** gamma and its inverse.

    ``P`` is the print value (0-100), ``G60`` the 60° specular gloss in GU.
    """

    g0: float
    g1: float
    gamma: float
    rms_residual_gu: float

    def gloss_units(self, print_value: NDArray[np.floating] | float) -> NDArray[np.float64]:
        """Forward relation: print value (0-100) to 60° gloss (GU)."""
        p = np.clip(np.asarray(print_value, dtype=np.float64) / 100.0, 0.0, 1.0)
        return np.asarray(self.g0 + (self.g1 - self.g0) * p**self.gamma)

    def print_value(self, gloss_units: NDArray[np.floating] | float) -> NDArray[np.float64]:
        """Inverse relation: 60° gloss (GU) to print value (0-100), clipped to 0-100."""
        g = np.asarray(gloss_units, dtype=np.float64)
        frac = np.clip((g - self.g0) / (self.g1 - self.g0), 0.0, 1.0)
        return np.asarray(100.0 * frac ** (1.0 / self.gamma))


def fit_glossmeter(table: GlossmeterTable) -> GlossmeterFit:
    """Least-squares fit of the power-law glossmeter relation.

    Parameters
    ----------
    table
        Measured pairs of print value (0-100) and 60° gloss (GU).

    Returns
    -------
    GlossmeterFit
        The fitted relation; its inverse maps gloss units to print values.
    """
    p = np.asarray(table.print_value, dtype=np.float64)
    g = np.asarray(table.gloss_units, dtype=np.float64)

    def model(pv: NDArray[np.float64], g0: float, g1: float, gamma: float) -> NDArray[np.float64]:
        return g0 + (g1 - g0) * (pv / 100.0) ** gamma

    start = (float(g.min()), float(g.max()), 1.0)
    try:
        params, _ = curve_fit(
            model, p, g, p0=start, bounds=([-np.inf, -np.inf, 0.05], [np.inf, np.inf, 20.0])
        )
    except RuntimeError as exc:
        raise PrinterProfileError(f"glossmeter table cannot be fitted: {exc}") from exc
    g0, g1, gamma = (float(v) for v in params)
    if g1 <= g0:
        raise PrinterProfileError(
            "glossmeter table: gloss does not increase with print value, so it has no inverse"
        )
    residual = float(np.sqrt(np.mean((model(p, g0, g1, gamma) - g) ** 2)))
    return GlossmeterFit(g0=g0, g1=g1, gamma=gamma, rms_residual_gu=residual)


def _format_validation_error(exc: ValidationError, source: str) -> str:
    parts = [
        f"unknown key '{p.key}'" if p.unknown else f"{p.key}: {p.message}"
        for p in key_problems(exc)
    ]
    return f"{source}: " + "; ".join(parts)


def load_printer_profile(path: Path) -> PrinterProfile:
    """Read and check a printer profile TOML file.

    Raises
    ------
    PrinterProfileError
        When the file is missing, is not TOML, or has an unknown key or a wrong value;
        the message names the file and the key.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PrinterProfileError(f"{path}: cannot read printer profile ({exc.strerror})") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PrinterProfileError(f"{path}: not valid TOML ({exc})") from exc
    try:
        return PrinterProfile.model_validate(data)
    except ValidationError as exc:
        raise PrinterProfileError(_format_validation_error(exc, str(path))) from exc


def default_printer_profile() -> PrinterProfile:
    """The profile shipped with paintscan (450 dpi, 10 µm layers, 5 mm, CMYK + W + clear)."""
    text = (
        resources.files("processing")
        .joinpath("data/printer_profile_default.toml")
        .read_text(encoding="utf-8")
    )
    return PrinterProfile.model_validate(tomllib.loads(text))
