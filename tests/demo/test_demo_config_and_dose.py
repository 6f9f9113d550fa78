"""The demo's embedded scan config is valid, and the report reads the recorded light dose."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from edge.config import parse_scan_config
from edge.demo import DEMO_SCAN_CONFIG, MQTT_TABLE
from processing.export.errors import ExportError
from processing.export.scan_report import read_light_dose


@pytest.mark.parametrize("mqtt", ["", MQTT_TABLE])
def test_demo_config_is_a_valid_simulated_scan_with_calibration(mqtt: str) -> None:
    cfg = parse_scan_config(DEMO_SCAN_CONFIG.format(mqtt=mqtt), source="demo")
    assert cfg.simulated
    assert cfg.simulation.painting == "astronaut"
    assert cfg.simulation.calibration_frames is True
    assert (cfg.mqtt is not None) == bool(mqtt)


def test_light_dose_is_read_from_the_archive_log(tmp_path: Path) -> None:
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "dose.json").write_text(
        json.dumps({"max_lux_h": 1.5, "on_s": {"LED": 2.0, "PROJ": 30.0}}), encoding="utf-8"
    )
    dose = read_light_dose(tmp_path)
    assert (dose.lux_hours, dose.led_on_s, dose.projector_on_s) == (1.5, 2.0, 30.0)


def test_missing_light_dose_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(ExportError, match=r"logs/dose\.json: missing"):
        read_light_dose(tmp_path)
