"""Printer profile validation, glossmeter fit and the gloss mapping against hand values."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from processing.export.errors import PrinterProfileError
from processing.export.gloss_mapping import (
    GlossRange,
    gloss_to_print_value,
    measured_gloss_range,
)
from processing.export.printer_profile import (
    default_printer_profile,
    fit_glossmeter,
    load_printer_profile,
)

# Glossmeter table lying exactly on G60 = 5 + 60 * (P / 100) ** 2.
EXACT_PROFILE = """
name = "test printer"
resolution_dpi = 450
layer_thickness_um = 10.0
max_height_mm = 5.0
gloss_layers = 6

[glossmeter]
print_value = [0, 25, 50, 75, 100]
gloss_units = [5.0, 8.75, 20.0, 38.75, 65.0]

[printable_gloss]
min_gu = 5.0
max_gu = 65.0
"""


def write_profile(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "printer.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_default_profile_is_450_dpi_with_six_gloss_layers() -> None:
    profile = default_printer_profile()
    assert profile.resolution_dpi == 450
    assert profile.gloss_layers == 6
    assert profile.max_height_mm == 5.0
    assert profile.pixel_mm == pytest.approx(25.4 / 450)


def test_unknown_key_is_refused_with_its_name(tmp_path: Path) -> None:
    path = write_profile(tmp_path, "resolutoin_dpi = 300\n" + EXACT_PROFILE)
    with pytest.raises(PrinterProfileError, match="unknown key 'resolutoin_dpi'") as info:
        load_printer_profile(path)
    assert str(path) in str(info.value)


def test_nested_unknown_key_is_named_with_its_table(tmp_path: Path) -> None:
    text = EXACT_PROFILE.replace("[printable_gloss]", "[printable_gloss]\nmax_gloss = 3")
    with pytest.raises(PrinterProfileError, match=r"unknown key 'printable_gloss\.max_gloss'"):
        load_printer_profile(write_profile(tmp_path, text))


def test_mismatched_glossmeter_pairs_are_refused(tmp_path: Path) -> None:
    text = EXACT_PROFILE.replace("gloss_units = [5.0, 8.75,", "gloss_units = [8.75,")
    with pytest.raises(PrinterProfileError, match=r"print_value has 5 entries"):
        load_printer_profile(write_profile(tmp_path, text))


def test_missing_profile_file_names_the_path(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    with pytest.raises(PrinterProfileError, match=r"nope\.toml: cannot read"):
        load_printer_profile(missing)


def test_glossmeter_fit_recovers_an_exact_power_law(tmp_path: Path) -> None:
    fit = fit_glossmeter(load_printer_profile(write_profile(tmp_path, EXACT_PROFILE)).glossmeter)
    assert fit.g0 == pytest.approx(5.0, abs=1e-6)
    assert fit.g1 == pytest.approx(65.0, abs=1e-6)
    assert fit.gamma == pytest.approx(2.0, abs=1e-6)
    assert fit.rms_residual_gu < 1e-6


def test_gloss_mapping_matches_a_hand_computed_print_value(tmp_path: Path) -> None:
    profile = load_printer_profile(write_profile(tmp_path, EXACT_PROFILE))
    fit = fit_glossmeter(profile.glossmeter)
    gloss = np.array([[0.0, 0.25, 1.0]], dtype=np.float32)
    # By hand: 0.25 of the measured range -> 5 + 0.25 * 60 = 20 GU -> P = 100 * sqrt(15 / 60) = 50.
    pv, report = gloss_to_print_value(
        gloss,
        reference=measured_gloss_range(gloss),
        fit=fit,
        printable=profile.printable_gloss,
    )
    np.testing.assert_allclose(pv, [[0.0, 50.0, 100.0]], atol=1e-4)
    assert report.fraction_clipped == 0.0


def test_clipping_is_reported_for_percentile_scaling() -> None:
    profile = default_printer_profile()
    fit = fit_glossmeter(profile.glossmeter)
    gloss = np.linspace(0.0, 1.0, 1000, dtype=np.float32).reshape(10, 100)
    reference = measured_gloss_range(gloss, low_percentile=5.0, high_percentile=90.0)
    pv, report = gloss_to_print_value(
        gloss, reference=reference, fit=fit, printable=profile.printable_gloss
    )
    assert report.fraction_below == pytest.approx(0.05, abs=0.002)
    assert report.fraction_above == pytest.approx(0.10, abs=0.002)
    assert "15.00% of pixels clipped" in report.describe()
    assert pv.min() == 0.0 and pv.max() == 100.0


def test_uniform_gloss_does_not_divide_by_zero() -> None:
    gloss = np.full((4, 4), 0.3, dtype=np.float32)
    reference = measured_gloss_range(gloss)
    assert reference == GlossRange(low=pytest.approx(0.3), high=pytest.approx(1.3))  # type: ignore[arg-type]
