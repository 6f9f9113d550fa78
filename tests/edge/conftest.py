"""Fixtures of the edge service tests: a SIMULATED twin and small scan configs."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from edge_test_helpers import SPEED, MakeConfig, config_text

from edge.config import ScanConfig, load_scan_config
from edge.emulator.twin import TwinDevice
from edge.plan.scan_plan import ScanPlan, make_plan


@pytest.fixture
def twin(tmp_path: Path) -> Iterator[TwinDevice]:
    """The Python twin (SIMULATED controller) at 20x speed."""
    work = tmp_path / "twin"
    work.mkdir()
    with TwinDevice(speed=SPEED, workdir=work) as dev:
        yield dev


@pytest.fixture
def make_config(tmp_path: Path) -> MakeConfig:
    """Write a config; returns (path, config, plan). The scan is SIMULATED."""

    def make(port: str, name: str = "scan", **kw: Any) -> tuple[Path, ScanConfig, ScanPlan]:
        path = tmp_path / f"{name}.toml"
        folder = kw.pop("folder", tmp_path / name)
        path.write_text(config_text(folder, port, **kw))
        cfg = load_scan_config(path)
        return path, cfg, make_plan(cfg)

    return make
