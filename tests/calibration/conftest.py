"""Fixtures of the calibration tests: one SIMULATED 1/16 archive, calibrated once."""

from __future__ import annotations

from pathlib import Path

import pytest
from calibration_fixtures import Calibrated

from processing.archive.reader import open_archive
from processing.archive.truth import truth_dir_for
from processing.calibration.solve import solve_calibration, write_solution
from processing.synthetic.simulate_scan import SimulationRequest, simulate_scan
from processing.virtual_rig.rig_file import load_rig


@pytest.fixture(scope="session")
def simulated_archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 1 x 1-tile archive at the smallest preset, rendered by the virtual rig."""
    out = tmp_path_factory.mktemp("calib") / "scan"
    simulate_scan(
        SimulationRequest(
            out=out, preset="sixteenth", painting="flat", tiles=(1, 1), seed=4, contact_sheet=False
        )
    )
    return out


@pytest.fixture(scope="session")
def calibrated(simulated_archive: Path) -> Calibrated:
    """The archive calibrated with the default options and written beside it."""
    archive = open_archive(simulated_archive)
    solution = solve_calibration(archive)
    file = simulated_archive.with_name("scan.calibration") / "calibration.json"
    doc = write_solution(solution, file)
    true_rig = load_rig(truth_dir_for(simulated_archive) / "rig_true.toml")
    return Calibrated(archive, true_rig, solution, file, doc)
