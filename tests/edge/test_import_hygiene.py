"""The edge's scan path starts without the processing stack's heavy libraries.

OpenCV and colour-science take seconds to import on the edge computer; a real
scan never needs them (only the SIMULATED cameras and calibration do), so the
scan runner, the session and the CLI must not import them at module level.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("cv2", "colour")


@pytest.mark.parametrize("module", ["edge.scan.runner", "edge.scan.session", "edge.cli"])
def test_importing_scan_path_does_not_import_cv2_or_colour(module: str) -> None:
    # A fresh interpreter: this test process has long imported both.
    code = f"import sys, {module}\nprint(' '.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "", f"importing {module} imported {out.stdout.strip()}"
