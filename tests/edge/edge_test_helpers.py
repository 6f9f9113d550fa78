"""Helpers of the edge service tests: configs, child scans, log and archive checks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from edge.config import ScanConfig
from edge.plan.scan_plan import ScanPlan
from processing.archive.validate import check_archive, is_clean

#: Twin speed of the tests: 20x real time keeps a 2 x 2 scan to a few seconds.
SPEED = 20.0
REPO = Path(__file__).resolve().parents[2]


def config_text(
    folder: Path,
    port: str,
    *,
    width: float = 300,
    height: float = 170,
    extra: str = "",
    simulation: str = "",
    cameras: str = "",
    output: str = "",
    camera_timeout_s: float = 10.0,
    time_scale: float = SPEED,
) -> str:
    """A scan config at the ``tiny`` preset against the twin on ``port``."""
    return f"""
overlap = 0.3
[rig]
preset = "tiny"
[device]
port = "{port}"
time_scale = {time_scale}
reconnect_attempts = 40
reconnect_wait_s = 0.25
[cameras]
timeout_s = {camera_timeout_s}
{cameras}
[painting]
name = "test painting"
width_mm = {width}
height_mm = {height}
origin_x_mm = 100
origin_y_mm = 100
[simulation]
painting = "flat"
{simulation}
[output]
folder = "{folder}"
{output}
{extra}
"""


MakeConfig = Callable[..., tuple[Path, ScanConfig, ScanPlan]]


def scan_command(config: Path, *more: str) -> list[str]:
    """``paintscan scan CONFIG`` as a child process command line."""
    return [sys.executable, "-c", "from edge.cli import main; main()", "scan", str(config), *more]


def start_scan(config: Path, *more: str) -> subprocess.Popen[bytes]:
    """Start ``paintscan scan`` in a child process (its own process group)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        scan_command(config, *more),
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def log_events(folder: Path) -> list[dict[str, Any]]:
    """The JSON-lines log of the archive at ``folder``."""
    path = folder / "logs" / "scan.jsonl"
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            continue  # a line cut by kill -9
    return out


def assert_complete(folder: Path, plan: ScanPlan) -> None:
    """The archive passes check_archive and holds every planned tile exactly once."""
    problems = check_archive(folder)
    assert is_clean(problems), [str(p) for p in problems]
    tiles = sorted(p.name for p in (folder / "tiles").iterdir() if p.name != ".partial")
    assert tiles == sorted(t.tile_id for t in plan.grid.tiles)
    assert not any((folder / "tiles" / ".partial").iterdir())
