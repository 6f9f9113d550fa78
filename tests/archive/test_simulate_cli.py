"""`paintscan simulate` end to end (2 x 2 tiles at the smallest preset), then `paintscan check`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from edge.cli import app
from processing.archive.reader import open_archive
from processing.archive.truth import read_true_tiles, read_truth, truth_dir_for
from processing.virtual_rig.rig import nominal_rig, perturbed_rig
from processing.virtual_rig.rig_file import load_rig, rig_to_dict


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("sim") / "scan"
    result = CliRunner().invoke(
        app,
        [
            "simulate", str(out), "--preset", "sixteenth", "--painting", "sunflowers",
            "--tiles-x", "2", "--tiles-y", "2", "--charuco-poses", "2", "--workers", "2",
            "--seed", "3",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return out, result.output


def test_simulate_writes_an_archive_that_check_passes(simulated: tuple[Path, str]) -> None:
    out, output = simulated
    assert "SIMULATED" in output and str(out) in output
    result = CliRunner().invoke(app, ["check", str(out)])
    assert result.exit_code == 0, result.output
    assert "clean" in result.output


def test_archive_holds_every_frame_of_every_tile(simulated: tuple[Path, str]) -> None:
    arc = open_archive(simulated[0])
    assert arc.manifest.simulated
    assert (arc.manifest.grid.cols, arc.manifest.grid.rows) == (2, 2)
    # The paper's routine, plus one optional 8x exposure bracket of its 24 fringe frames.
    cap = arc.manifest.capture
    assert cap.fringe_exposure == "metered"
    assert len(cap.frames) == 52 and sum(not f.optional for f in cap.frames) == 28
    assert all(f.meta.name.endswith("_x8") for f in cap.frames if f.optional)
    order = [t.id for t in arc.manifest.grid.tiles]
    assert order == ["r00_c00", "r00_c01", "r01_c01", "r01_c00"]  # serpentine
    for view in arc.tiles():
        metering = view.record.capture.fringe_exposure
        assert metering is not None and metering.base_s > 0
        n = 28 + 24 * len(metering.brackets)
        assert len(view.record.frames) == n
        assert [e.meta.kind for e in view.record.frames[:2]] == ["color", "color"]
        base = view.entry("left_fringe_h_p16_s0").meta.exposure_s
        assert base == pytest.approx(metering.base_s)
        gloss0 = view.frame("gloss_pol0")
        gloss90 = view.frame("gloss_pol90")
        assert gloss0.dtype == np.uint16 and gloss0.ndim == 3
        assert int(gloss0.max()) <= arc.nominal_rig().sensor.max_dn
        # the specular reflection is polarised: the 90 deg frame is darker
        assert float(gloss90.mean()) < float(gloss0.mean())
        kinds = [e.kind for e in view.record.capture.events]
        assert kinds.count("exposure_start") == n and "led_on" in kinds


def test_manifest_has_the_nominal_rig_and_truth_lies_beside(simulated: tuple[Path, str]) -> None:
    out = simulated[0]
    arc = open_archive(out)
    nominal = nominal_rig("sixteenth")
    assert arc.manifest.rig.geometry == json.loads(json.dumps(rig_to_dict(nominal)))
    truth_dir = truth_dir_for(out)
    assert truth_dir.parent == out.parent
    true_rig = load_rig(truth_dir / "rig_true.toml")
    expected = perturbed_rig("sixteenth", 3)
    for cam in ("left", "right", "gloss"):
        c_true = true_rig.camera(cam).centre
        assert np.allclose(c_true, expected.camera(cam).centre, atol=1e-9)
        assert np.linalg.norm(c_true - nominal.camera(cam).centre) > 0.1  # truth != design
    names = {p.name for p in out.rglob("*")}
    assert not names & {
        "rig_true.toml",
        "height_um.tiff",
        "tiles_true.json",
        "calibration_poses.json",
    }
    truth = read_truth(truth_dir)
    assert truth.pixel_mm == pytest.approx(0.4)
    assert truth.height_um.max() <= 1100.0
    for t in read_true_tiles(truth_dir):
        dx = t.true_mm[0] - t.commanded_mm[0]
        dy = t.true_mm[1] - t.commanded_mm[1]
        assert 0.0 < np.hypot(dx, dy) < 0.2


def test_calibration_frames_and_contact_sheet_are_written(simulated: tuple[Path, str]) -> None:
    out = simulated[0]
    index = json.loads((out / "calibration" / "calibration.json").read_text())
    kinds = {(f["kind"], f["camera"]) for f in index["frames"]}
    for kind in ("charuco", "spectralon", "colorchecker_sg"):
        for cam in ("left", "right", "gloss"):
            assert (kind, cam) in kinds
    assert "charuco_board" in index and len(index["colorchecker_sg"]) == 140
    sheet = truth_dir_for(out) / "contact_sheet_r00_c00.png"
    with Image.open(sheet) as im:
        assert im.format == "PNG" and im.width > 800


def test_check_names_the_broken_frame_and_exits_1(
    simulated: tuple[Path, str], tmp_path: Path
) -> None:
    import shutil

    copy = tmp_path / "scan"
    shutil.copytree(simulated[0], copy)
    (copy / "tiles" / "r01_c00" / "right_color.tiff").unlink()
    result = CliRunner().invoke(app, ["check", str(copy)])
    assert result.exit_code == 1
    assert "tiles/r01_c00/right_color.tiff" in result.output
    assert "frame-missing" in result.output
    as_json = CliRunner().invoke(app, ["check", "--json", str(copy)])
    rows = [json.loads(line) for line in as_json.output.splitlines()]
    assert {"severity": "error", "code": "frame-missing"}.items() <= rows[0].items()


def test_check_on_something_that_is_not_an_archive_exits_2(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["check", str(tmp_path)])
    assert result.exit_code == 2
    assert "not a scan archive" in result.output
    assert "Traceback" not in result.output


def test_simulate_refuses_a_grid_that_cannot_cover_the_painting(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app,
        ["simulate", str(tmp_path / "s"), "--preset", "sixteenth", "--size-mm", "600", "300",
         "--tiles-x", "2", "--tiles-y", "2"],
    )  # fmt: skip
    assert result.exit_code == 2
    assert "cannot cover" in result.output
    assert "Traceback" not in result.output


def test_simulate_with_fixed_exposure_writes_the_papers_28_frames(tmp_path: Path) -> None:
    out = tmp_path / "fixed"
    result = CliRunner().invoke(
        app,
        ["simulate", str(out), "--preset", "sixteenth", "--tiles-x", "1", "--tiles-y", "1",
         "--charuco-poses", "2", "--exposure", "fixed"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "0 tile(s) bracketed (fixed exposure)" in " ".join(result.output.split())
    arc = open_archive(out)
    assert arc.manifest.capture.fringe_exposure == "fixed"
    assert len(arc.manifest.capture.frames) == 28
    assert not any(f.optional for f in arc.manifest.capture.frames)
    (view,) = list(arc.tiles())
    assert view.record.capture.fringe_exposure is None
    assert {e.meta.exposure_s for e in view.record.frames if e.meta.kind == "fringe"} == {0.04}
    assert CliRunner().invoke(app, ["check", str(out)]).exit_code == 0


def test_simulate_refuses_an_unknown_exposure_mode(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["simulate", str(tmp_path / "s"), "--exposure", "auto"])
    assert result.exit_code == 2
    assert "--exposure 'auto': choose metered or fixed" in result.output
    assert "Traceback" not in result.output


def _simulate_one_tile(out: Path, *options: str) -> str:
    result = CliRunner().invoke(
        app,
        ["simulate", str(out), "--preset", "sixteenth", "--tiles-x", "1", "--tiles-y", "1",
         "--charuco-poses", "2", *options],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return " ".join(result.output.split())


def _sampled_share(masks: tuple[np.ndarray, ...], step: int) -> float:
    """The meter's share: the smaller camera's share of its sampled frame that is metered."""
    return min(float(m[::step, ::step].mean()) for m in masks)


def test_simulate_meter_whole_frame_meters_every_pixel(tmp_path: Path) -> None:
    out = tmp_path / "whole"
    output = _simulate_one_tile(out, "--meter-whole-frame")
    assert "(metered exposure, on the whole frame)" in output
    (view,) = list(open_archive(out).tiles())
    metering = view.record.capture.fringe_exposure
    assert metering is not None and metering.metered_share == 1.0
    assert CliRunner().invoke(app, ["check", str(out)]).exit_code == 0


def test_simulate_meter_margin_mm_sets_the_painting_margin(tmp_path: Path) -> None:
    from processing.exposure import ExposurePolicy
    from processing.meter_mask import PaintingRect, policy_meter_masks

    out = tmp_path / "margin"
    output = _simulate_one_tile(out, "--meter-margin-mm", "30")
    assert "(metered exposure, on the painting less 30 mm)" in output
    arc = open_archive(out)
    (view,) = list(arc.tiles())
    metering = view.record.capture.fringe_exposure
    assert metering is not None
    # The share the nominal rig's masks give at 30 mm, not at the default 10 mm.
    truth = read_truth(truth_dir_for(out))
    rect = PaintingRect(truth.origin_x_mm, truth.origin_y_mm, *truth.size_mm)
    (tile,) = arc.manifest.grid.tiles
    shares = {}
    for margin in (10.0, 30.0):
        policy = ExposurePolicy(painting_margin_mm=margin)
        masks = policy_meter_masks(arc.nominal_rig(), (tile.x_mm, tile.y_mm), rect, policy)
        assert masks is not None
        shares[margin] = _sampled_share(masks, policy.sample_step)
    assert metering.metered_share == pytest.approx(shares[30.0], abs=1e-12)
    assert shares[30.0] < 0.6 * shares[10.0]


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--meter-whole-frame", "--meter-margin-mm", "5"], "exclude each other"),
        (["--exposure", "fixed", "--meter-whole-frame"], "need --exposure metered"),
        (["--meter-margin-mm", "-1"], "--meter-margin-mm must be a finite number >= 0, got -1"),
        (["--meter-margin-mm", "1000"], "metering (painting_margin_mm): tile r00_c00"),
    ],
)
def test_simulate_refuses_meter_options_that_cannot_hold(
    tmp_path: Path, options: list[str], message: str
) -> None:
    out = tmp_path / "s"
    result = CliRunner().invoke(
        app,
        ["simulate", str(out), "--preset", "sixteenth", "--tiles-x", "1", "--tiles-y", "1",
         *options],
    )  # fmt: skip
    assert result.exit_code == 2
    assert message in " ".join(result.output.split())
    assert "Traceback" not in result.output
    assert not out.exists()  # refused before anything is written
