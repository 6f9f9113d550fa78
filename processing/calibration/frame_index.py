"""The archive's calibration folder: its index (``calibration/calibration.json``) and frames.

The index lists every calibration frame with its metadata, the ChArUco board
definition and the ColorChecker SG reference values (see
``docs/scan-archive.md``). Every object refuses unknown keys.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt
import tifffile
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from processing.calibration.errors import CalibrationInputError

INDEX_NAME = "calibration.json"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class IndexedFrame(_Strict):
    """One calibration frame: file (relative to the calibration folder) and metadata."""

    file: str
    name: str
    camera: Literal["left", "right", "gloss"]
    kind: Literal["charuco", "spectralon", "colorchecker_sg"]
    pose_index: int = Field(ge=0)
    exposure_s: float = Field(gt=0)
    polarizer_deg: float | None = None
    bits: int = Field(ge=8, le=16)
    simulated: bool


class BoardDefinition(_Strict):
    """A ChArUco board as OpenCV defines it (origin top-left, mm)."""

    squares_x: int = Field(ge=2)
    squares_y: int = Field(ge=2)
    square_mm: float = Field(gt=0)
    marker_mm: float = Field(gt=0)
    dictionary: str


class PatchReference(_Strict):
    """A ColorChecker SG patch: name (A1..N10), reference xyY under D50, nominal world centre."""

    name: str
    xyY_d50: tuple[float, float, float]  # noqa: N815 (the file's key)
    nominal_centre_mm: tuple[float, float]


class CalibrationIndex(_Strict):
    """``calibration/calibration.json`` of a scan archive."""

    simulated: bool
    frames: tuple[IndexedFrame, ...]
    charuco_board: BoardDefinition | None = None
    colorchecker_sg: tuple[PatchReference, ...] = ()

    def frames_of(self, kind: str, camera: str) -> list[IndexedFrame]:
        """Frames of one kind seen by one camera, in index order."""
        return [f for f in self.frames if f.kind == kind and f.camera == camera]


def read_index(folder: Path) -> CalibrationIndex:
    """The index of a calibration-frames folder (``CalibrationInputError`` naming file and key)."""
    path = folder / INDEX_NAME
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CalibrationInputError(f"{path}: cannot be read ({exc.strerror})") from exc
    try:
        return CalibrationIndex.model_validate_json(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"]) or "<root>"
        raise CalibrationInputError(f"{path}: key {key}: {err['msg']}") from exc


def load_frame(folder: Path, entry: IndexedFrame) -> npt.NDArray[np.uint16]:
    """The raw frame (H, W) or (H, W, 3) uint16, DN with black level, never rescaled."""
    path = folder / entry.file
    try:
        image = tifffile.imread(path)
    except (OSError, ValueError, tifffile.TiffFileError) as exc:
        raise CalibrationInputError(f"{path}: not a readable TIFF ({exc})") from exc
    if image.dtype != np.uint16:
        raise CalibrationInputError(f"{path}: expected uint16 raw DN, got {image.dtype}")
    if int(image.max(initial=0)) >= 1 << entry.bits:
        raise CalibrationInputError(f"{path}: values beyond {entry.bits} bits")
    return np.asarray(image)
