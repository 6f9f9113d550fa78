"""The plan: serpentine grid with the requested overlap, tile steps, estimates, CLI."""

from __future__ import annotations

import math
from pathlib import Path

from edge_test_helpers import config_text
from typer.testing import CliRunner

from edge.cli import app
from edge.config import parse_scan_config
from edge.plan.estimate import frame_bytes, move_time_s
from edge.plan.scan_plan import make_plan
from edge.plan.tile_program import (
    Expose,
    GlossSequence,
    Meter,
    Move,
    ProjectorPower,
    exposed_at,
    gloss_sequence_lines,
)


def _plan(**kw: object):  # type: ignore[no-untyped-def]
    return make_plan(parse_scan_config(config_text(Path("/tmp/o"), "/dev/null", **kw)))  # type: ignore[arg-type]


def test_grid_is_serpentine_and_keeps_the_requested_overlap() -> None:
    plan = _plan(width=430, height=240)
    g = plan.grid
    assert (g.cols, g.rows) == (3, 3)
    ids = [t.tile_id for t in g.tiles]
    assert ids[:6] == ["r00_c00", "r00_c01", "r00_c02", "r01_c02", "r01_c01", "r01_c00"]
    assert 1 - g.step_x_mm / g.tile_width_mm >= 0.3 - 1e-9
    assert 1 - g.step_y_mm / g.tile_height_mm >= 0.3 - 1e-9
    # the tiles cover the painting
    xs = [t.x_mm for t in g.tiles]
    assert min(xs) - g.tile_width_mm / 2 <= 100 and max(xs) + g.tile_width_mm / 2 >= 530


def test_tile_steps_pair_the_stereo_cameras_and_sequence_the_gloss() -> None:
    plan = _plan(extra='[capture]\nfringe_exposure = "fixed"')
    steps = plan.steps(plan.grid.tiles[0])
    assert isinstance(steps[0], Move) and steps[1] == ProjectorPower(True)
    assert not any(isinstance(s, Meter) for s in steps)
    exposures = [s for s in steps if isinstance(s, Expose)]
    assert len(exposures) == 13  # 1 colour + 12 fringe patterns, both 3D cameras each
    assert exposures[0].frames[0].kind == "color"
    assert all(e.mask == 3 and {f.camera for f in e.frames} == {"left", "right"} for e in exposures)
    assert all(e.exposure == "fixed" and e.duration_ms == 40 for e in exposures)
    gloss = [s for s in steps if isinstance(s, GlossSequence)]
    assert len(gloss) == 1 and [f.polarizer_deg for f in gloss[0].frames] == [0.0, 90.0]
    lines = gloss_sequence_lines(gloss[0])
    assert lines[:4] == [("POL", "A=0"), ("LED", "L=255"), ("SHUT", "C=4", "D=100"), ("LED", "L=0")]
    assert len(lines) <= 24
    taken = sorted(f.name for s in steps if isinstance(s, Expose | GlossSequence) for f in s.frames)
    assert taken == sorted(f.name for f in plan.routine)
    assert len(plan.routine) == 28  # the paper's routine


def test_metered_steps_meter_after_the_colour_frames_with_the_projector_off() -> None:
    plan = _plan()  # metered is the default
    steps = plan.steps(plan.grid.tiles[0])
    kinds = [type(s).__name__ for s in steps]
    assert kinds[:6] == [
        "Move",
        "ProjectorPower",
        "Expose",
        "ProjectorPower",
        "GlossSequence",
        "Meter",
    ]
    assert steps[1] == ProjectorPower(True) and steps[3] == ProjectorPower(False)
    meter = steps[5]
    assert isinstance(meter, Meter) and [f.name for f in meter.frames] == [
        "left_color",
        "right_color",
    ]
    fringes = [s for s in steps[6:] if isinstance(s, Expose)]
    assert steps[6] == ProjectorPower(True) and steps[-1] == ProjectorPower(False)
    assert len(fringes) == 24 and all(e.exposure == "metered" for e in fringes)
    assert [e.bracket for e in fringes] == [None] * 12 + [8.0] * 12
    # Resolved at a metered base of 123 ms: the bracket is exactly 8 x, in whole ms.
    base, bracket = exposed_at(fringes[0], 0.1234), exposed_at(fringes[12], 0.123)
    assert base.duration_ms == 123 and bracket.duration_ms == 984
    assert {f.exposure_s for f in bracket.frames} == {0.984}
    assert len(plan.routine) == 52  # colour, base fringes, bracket fringes, gloss


def test_metered_estimates_are_the_worst_case_and_say_so() -> None:
    fixed = _plan(extra='[capture]\nfringe_exposure = "fixed"').estimate
    plan = _plan()
    metered = plan.estimate
    assert fixed.worst_case is None and "max_gain" in (metered.worst_case or "")
    assert "worst case" in metered.describe()
    # Every fringe at 8 x 40 ms and again at 8 x that: 12 x (0.32 + 2.56) s more projector.
    extra = metered.light_on_s["PROJ"] - fixed.light_on_s["PROJ"]
    assert extra >= 12 * (0.32 + 2.56) - 12 * 0.04
    brackets = [f for f in plan.routine if f.name.endswith("_x8")]
    assert len(brackets) == 24
    bracket_bytes = sum(frame_bytes(plan.shapes[f.name]) for f in brackets)
    assert metered.tile_bytes == fixed.tile_bytes + bracket_bytes
    assert metered.tile_s > fixed.tile_s + 12 * (0.32 + 2.56 - 0.04)


def test_estimates_follow_the_motion_model_and_frame_sizes() -> None:
    assert move_time_s(0, 150, 500) == 0
    assert math.isclose(move_time_s(10, 150, 500), 2 * math.sqrt(10 / 500))
    assert math.isclose(move_time_s(150, 150, 500), 1.0 + 0.3)
    plan = _plan()
    per_tile = sum(frame_bytes(plan.shapes[f.name]) for f in plan.routine)
    assert plan.estimate.tile_bytes > per_tile
    assert plan.estimate.total_bytes >= per_tile * len(plan.grid.tiles)
    assert plan.estimate.tile_s > 13 * 0.04 + 2 * 0.1


def test_plan_command_prints_and_draws_without_a_device(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(config_text(tmp_path / "out", "/dev/does-not-exist"))
    r = CliRunner().invoke(app, ["plan", str(cfg), "--png", str(tmp_path / "layout.png")])
    assert r.exit_code == 0, r.output
    assert "2 x 2 = 4 tiles" in r.output and "estimate:" in r.output
    out = " ".join(r.output.split())
    assert "colour 40 ms, projector off, gloss sequence (2 angles), meter, projector on" in out
    assert "fringe exposure: metered per tile" in out and "worst case:" in out
    assert (tmp_path / "layout.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (tmp_path / "out").exists()


def test_scan_command_reports_a_bad_config_in_one_line(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(config_text(tmp_path / "out", "/dev/null").replace("[rig]", "[rig]\nspeed = 2"))
    r = CliRunner().invoke(app, ["scan", str(cfg)])
    assert r.exit_code == 2
    assert "rig.speed: unknown key" in r.output and "Traceback" not in r.output


def test_scan_refuses_to_start_when_the_disk_is_too_small(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    # A 1500 x 1200 mm painting at full resolution needs terabytes.
    text = config_text(tmp_path / "out", "/dev/null", width=1150, height=1150)
    cfg.write_text(text.replace('preset = "tiny"', 'preset = "full"'))
    r = CliRunner().invoke(app, ["scan", str(cfg)])
    assert r.exit_code == 2
    assert "GB free, the scan needs about" in r.output
