"""A SIMULATED scan can record a calibration session, so its archive can be processed."""

from __future__ import annotations

import json

import pytest
from edge_test_helpers import MakeConfig

from edge.emulator.twin import TwinDevice
from edge.scan.session import run_scan
from processing.archive.validate import check_archive

pytestmark = pytest.mark.timeout(180)


async def test_scan_with_calibration_frames_references_them_in_the_manifest(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    _, cfg, plan = make_config(
        twin.port, width=150, height=90, simulation="calibration_frames = true"
    )
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    folder = cfg.output.folder
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["calibration"]["kind"] == "frames"
    index = json.loads((folder / "calibration" / "calibration.json").read_text())
    kinds = {f["kind"] for f in index["frames"]}
    assert {"charuco", "spectralon", "colorchecker_sg"} <= kinds
    for frame in index["frames"]:
        assert (folder / "calibration" / frame["file"]).is_file()
    problems = check_archive(folder)
    assert not [p for p in problems if "calibration" in str(p)], problems
