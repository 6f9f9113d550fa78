"""Types shared by the calibration tests (a module with a unique name, unlike conftest)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from processing.archive.reader import Archive
from processing.calibration.calibration_file import CalibrationFile
from processing.calibration.solve import CalibrationSolution
from processing.virtual_rig.rig import Rig


@dataclass(frozen=True)
class Calibrated:
    """A simulated archive, its true rig (for measuring error only) and its calibration."""

    archive: Archive
    true_rig: Rig
    solution: CalibrationSolution
    file: Path
    doc: CalibrationFile
