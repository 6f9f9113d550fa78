"""A metered capture: per-tile fringe exposure and optional exposure-bracket frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from processing.archive.errors import FrameError
from processing.archive.manifest_builder import build_manifest
from processing.archive.models import (
    FrameMeta,
    FringeExposureRecord,
    Manifest,
    Painting,
    PatternSetRef,
    TileCapture,
)
from processing.archive.tiling import plan_tile_grid
from processing.archive.validate import check_archive, is_clean
from processing.archive.writer import ArchiveWriter

SHAPE = (8, 10)
NOMINAL = 0.04


def _fringe(name: str, camera: str, exposure_s: float) -> FrameMeta:
    return FrameMeta(
        name=name,
        camera=camera,  # type: ignore[arg-type]
        kind="fringe",
        direction="h",
        period_px=16.0,
        step=0,
        n_steps=6,
        projector_on=True,
        led_level=0.0,
        exposure_s=exposure_s,
        bits=14,
        simulated=True,
    )


def _plan() -> list[FrameMeta]:
    return [
        _fringe("left_fringe_h_p16_s0", "left", NOMINAL),
        _fringe("right_fringe_h_p16_s0", "right", NOMINAL),
        _fringe("left_fringe_h_p16_s0_x8", "left", NOMINAL * 8),
        _fringe("right_fringe_h_p16_s0_x8", "right", NOMINAL * 8),
    ]


def _manifest(metered: bool) -> Manifest:
    from processing.virtual_rig.rig import nominal_rig
    from processing.virtual_rig.rig_file import rig_to_dict

    grid = plan_tile_grid(
        x0_mm=0.0, y0_mm=0.0, width_mm=300.0, height_mm=100.0,
        tile_width_mm=180.0, tile_height_mm=100.0, overlap=0.3,
    )  # fmt: skip
    return build_manifest(
        painting=Painting(name="t", width_mm=300.0, height_mm=100.0, origin_x_mm=0, origin_y_mm=0),
        rig_geometry=rig_to_dict(nominal_rig("sixteenth")),
        rig_preset="sixteenth",
        grid=grid,
        frames=[(m, SHAPE) for m in _plan()],
        patterns=PatternSetRef(name="paper", periods_px=(16.0,), steps=(6,), directions=("h",)),
        polarizer_deg=(0.0, 90.0),
        led_level=1.0,
        exposures_s={"fringe": NOMINAL, "color": 0.04, "gloss": 0.1},
        simulated=True,
        fringe_exposure="metered" if metered else "fixed",
        optional_frames=[m.name for m in _plan() if m.name.endswith("_x8")],
    )


def _record(base_s: float | None, brackets: tuple[float, ...] = ()) -> TileCapture:
    return TileCapture(
        stage_commanded_mm=(0.0, 0.0),
        capture_start_utc="2026-12-17T01:00:00.000Z",
        capture_end_utc="2026-12-17T01:01:00.000Z",
        fringe_exposure=None
        if base_s is None
        else FringeExposureRecord(
            base_s=base_s,
            brackets=brackets,
            metered_fraction=0.85,
            dark_fraction=0.1,
            clipped_fraction=0.0,
        ),
    )


def _frames(base_s: float, bracket: bool) -> list[tuple[FrameMeta, np.ndarray]]:
    img = np.full(SHAPE, 700, np.uint16)
    out = []
    for m in _plan():
        is_bracket = m.name.endswith("_x8")
        if is_bracket and not bracket:
            continue
        t = base_s * (8.0 if is_bracket else 1.0)
        out.append((m.model_copy(update={"exposure_s": t}), img))
    return out


def test_metered_tiles_with_and_without_brackets_check_clean(tmp_path: Path) -> None:
    w = ArchiveWriter.create(tmp_path / "a", _manifest(metered=True))
    ids = [t.id for t in w.manifest.grid.tiles]
    rec = w.write_tile(ids[0], _frames(0.1, bracket=True), _record(0.1, (8.0,)))
    assert rec.capture.fringe_exposure is not None and rec.capture.fringe_exposure.base_s == 0.1
    assert [f.meta.exposure_s for f in rec.frames] == pytest.approx([0.1, 0.1, 0.8, 0.8])
    rec = w.write_tile(ids[1], _frames(0.03, bracket=False), _record(0.03))
    assert len(rec.frames) == 2
    assert w.done_tiles() == ids
    problems = check_archive(tmp_path / "a")
    assert is_clean(problems), problems


def test_metered_tile_must_agree_with_its_record(tmp_path: Path) -> None:
    w = ArchiveWriter.create(tmp_path / "a", _manifest(metered=True))
    tid = w.manifest.grid.tiles[0].id
    with pytest.raises(FrameError, match=r"exposed 0\.1 s, metering says 0\.2"):
        w.write_tile(tid, _frames(0.1, bracket=False), _record(0.2))
    with pytest.raises(FrameError, match=r"bracket frame .* against the tile's brackets"):
        w.write_tile(tid, _frames(0.1, bracket=True), _record(0.1))
    with pytest.raises(FrameError, match=r"needs capture\.fringe_exposure"):
        w.write_tile(tid, _frames(0.1, bracket=False), _record(None))
    with pytest.raises(FrameError, match=r"brackets \[4\.0\] are not in the capture plan"):
        w.write_tile(tid, _frames(0.1, bracket=False), _record(0.1, (4.0,)))
    assert w.done_tiles() == []


def test_fixed_capture_refuses_another_exposure_and_needs_every_frame(tmp_path: Path) -> None:
    w = ArchiveWriter.create(tmp_path / "a", _manifest(metered=False))
    tid = w.manifest.grid.tiles[0].id
    with pytest.raises(FrameError, match="metadata differs from the capture plan"):
        w.write_tile(tid, _frames(0.1, bracket=False), _record(None))
    # Optional (bracket) frames may be left out of a fixed capture too.
    rec = w.write_tile(tid, _frames(NOMINAL, bracket=False), _record(None))
    assert len(rec.frames) == 2


def test_the_metered_share_is_kept_and_checked(tmp_path: Path) -> None:
    # A tile metered on the painting only records the share of its frame metered.
    w = ArchiveWriter.create(tmp_path / "a", _manifest(metered=True))
    tid, other = (t.id for t in w.manifest.grid.tiles)
    w.write_tile(other, _frames(0.1, bracket=False), _record(0.1))
    record = _record(0.1)
    assert record.fringe_exposure is not None
    fe = record.fringe_exposure.model_copy(update={"metered_share": 0.42})
    w.write_tile(
        tid, _frames(0.1, bracket=False), record.model_copy(update={"fringe_exposure": fe})
    )
    path = tmp_path / "a" / "tiles" / tid / "tile.json"
    data = json.loads(path.read_text())
    assert data["capture"]["fringe_exposure"]["metered_share"] == 0.42
    assert is_clean(check_archive(tmp_path / "a"))
    # paintscan check refuses a share outside (0, 1].
    data["capture"]["fringe_exposure"]["metered_share"] = 1.5
    path.write_text(json.dumps(data))
    problems = check_archive(tmp_path / "a")
    assert not is_clean(problems)
    assert any("metered_share" in f"{p.where} {p.message}" for p in problems), problems
