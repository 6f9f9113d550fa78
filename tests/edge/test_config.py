"""The scan config refuses unknown keys and impossible values, naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest
from edge_test_helpers import config_text

from edge.config import ConfigError, load_scan_config, parse_scan_config

EXAMPLE = Path(__file__).resolve().parents[2] / "edge" / "data" / "example_scan.toml"


def _text(**kw: object) -> str:
    return config_text(Path("/tmp/out"), "/dev/ttyACM0", **kw)  # type: ignore[arg-type]


def test_the_example_config_is_valid_and_simulated() -> None:
    cfg = load_scan_config(EXAMPLE)
    assert cfg.simulated and cfg.device.emulator is not None
    assert cfg.output.folder.is_absolute()


def test_unknown_key_is_refused_naming_it() -> None:
    with pytest.raises(ConfigError, match=r"cfg.toml: painting\.colour: unknown key"):
        parse_scan_config(
            _text().replace("[painting]", "[painting]\ncolour = 1"), source="cfg.toml"
        )


def test_unknown_table_is_refused_naming_it() -> None:
    with pytest.raises(ConfigError, match=r"lights: unknown key"):
        parse_scan_config(_text(extra="[lights]\nled_lux = 3"))


def test_painting_larger_than_the_frame_is_refused() -> None:
    with pytest.raises(
        ConfigError, match=r"does not fit the 1300.0 mm frame \(rig.frame_width_mm\)"
    ):
        parse_scan_config(_text(width=1250))


def test_overlap_of_100_percent_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"overlap: Input should be less than 1"):
        parse_scan_config(_text().replace("overlap = 0.3", "overlap = 1.0"))


def test_port_and_emulator_are_exclusive() -> None:
    with pytest.raises(ConfigError, match=r"exactly one of device\.port"):
        parse_scan_config(_text(extra="[device.emulator]\nspeed = 2"))


def test_bad_toml_names_the_file() -> None:
    with pytest.raises(ConfigError, match=r"x.toml: not valid TOML"):
        parse_scan_config("overlap = = 1", source="x.toml")


def test_polarizer_angles_must_fit_the_firmware_sequence() -> None:
    text = _text(extra="[capture]\npolarizer_deg = [0, 30, 60, 90, 120, 150, 170]")
    with pytest.raises(ConfigError, match="at most 6 angles"):
        parse_scan_config(text)


def test_a_relative_output_folder_is_relative_to_the_config_file(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(_text().replace('folder = "/tmp/out"', 'folder = "scans/one"'))
    assert load_scan_config(path).output.folder == tmp_path / "scans" / "one"


def test_a_whole_file_problem_is_named_top_level_without_pydantics_prefix() -> None:
    with pytest.raises(ConfigError) as info:
        parse_scan_config(_text(width=1250), source="c.toml")
    assert str(info.value).startswith("c.toml: (top level): painting: 1250.0 mm wide")
    assert "Value error" not in str(info.value)


def test_metered_exposure_is_the_default_and_fixed_is_a_choice() -> None:
    assert parse_scan_config(_text()).capture.fringe_exposure == "metered"
    cfg = parse_scan_config(_text(extra='[capture]\nfringe_exposure = "fixed"'))
    assert not cfg.capture.metered and cfg.capture.brackets == ()
    assert cfg.capture.longest_fringe_s == cfg.capture.fringe_s


@pytest.mark.parametrize(
    ("capture", "message"),
    [
        (
            'fringe_exposure = "auto"',
            r"capture\.fringe_exposure: Input should be 'metered' or 'fixed'",
        ),
        (
            "target_fraction = 1.5",
            r"capture\.target_fraction: Input should be less than or equal to 1",
        ),
        ("max_gain = 0.5", r"capture\.max_gain: Input should be greater than or equal to 1"),
        ("min_gain = 2", r"capture\.min_gain: Input should be less than or equal to 1"),
        ("bracket_ratio = 2.5", r"capture\.bracket_ratio must be a whole number"),
        (
            "bracket_dark_fraction = -0.1",
            r"capture\.bracket_dark_fraction: Input should be greater",
        ),
        ("fringe_s = 1.0", r"fringe_s x max_gain x bracket_ratio = 64 s, exceeds 30 s"),
        ("exposure_mode = 1", r"capture\.exposure_mode: unknown key"),
        ('max_gain = "lots"', r"capture\.max_gain: Input should be a valid number"),
    ],
)
def test_exposure_settings_are_checked_naming_the_key(capture: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_scan_config(_text(extra=f"[capture]\n{capture}"), source="c.toml")


def test_simulated_albedo_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match=r"simulation\.uniform_albedo: Input should be less"):
        parse_scan_config(_text(simulation="uniform_albedo = 2"))
