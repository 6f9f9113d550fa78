"""Metered fringe exposure on the edge: each tile meters its colour frames, then brackets.

SIMULATED paintings (``[simulation] uniform_albedo`` / ``albedo_scale``) under the
twin at 20x; every archive must pass ``check_archive``.
"""

from __future__ import annotations

import asyncio
import json
import signal
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tifffile
from edge_test_helpers import MakeConfig, assert_complete, config_text, log_events, start_scan
from typer.testing import CliRunner

from edge.cli import app
from edge.emulator.twin import TwinDevice
from edge.hardware.sim_world import SimulatedWorld
from edge.journal import Journal
from edge.scan.archive_setup import JOURNAL_NAME
from edge.scan.metering import METERED
from edge.scan.session import run_scan
from processing.archive.writer import MANIFEST_NAME

pytestmark = pytest.mark.timeout(120)

FIXED = '[capture]\nfringe_exposure = "fixed"'


def _tile(folder: Path, tile_id: str) -> dict[str, Any]:
    record: dict[str, Any] = json.loads((folder / "tiles" / tile_id / "tile.json").read_text())
    return record


def _metas(record: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {f["meta"]["name"]: f["meta"] for f in record["frames"]}


def _exposed_ms(record: dict[str, Any], frame: str) -> list[float]:
    """Shutter-line durations (ms, firmware clock) of every exposure that took ``frame``."""
    ev = [e for e in record["capture"]["events"] if e.get("frame") == frame]
    starts = [e["t_ms"] for e in ev if e["kind"] == "exposure_start"]
    ends = [e["t_ms"] for e in ev if e["kind"] == "exposure_end"]
    return [b - a for a, b in zip(starts, ends, strict=True)]


def _net(folder: Path, tile_id: str, frame: str, black: float) -> np.ndarray:
    img = tifffile.imread(folder / "tiles" / tile_id / f"{frame}.tiff")
    return img.astype(np.float64) - black


async def test_a_dark_painting_gets_a_longer_exposure_and_a_bracket(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    _, cfg, plan = make_config(twin.port, width=180, height=100, simulation="uniform_albedo = 0.02")
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    folder = cfg.output.folder
    assert_complete(folder, plan)
    rec = _tile(folder, "r00_c00")
    fe = rec["capture"]["fringe_exposure"]
    # Too dark to reach the target even at max_gain: the longest base, and a bracket.
    assert fe["base_s"] == pytest.approx(0.04 * 8) and fe["brackets"] == [8.0]
    assert fe["metered_fraction"] < 0.85 and fe["dark_fraction"] > 0.02
    metas = _metas(rec)
    assert len(metas) == 52
    assert metas["left_fringe_h_p16_s0"]["exposure_s"] == pytest.approx(0.32)
    assert metas["right_fringe_v_p16_s5_x8"]["exposure_s"] == pytest.approx(2.56)
    assert metas["left_color"]["exposure_s"] == pytest.approx(0.04)
    # The firmware's shutter line gave those exposures.
    assert _exposed_ms(rec, "left_fringe_h_p16_s0") == [pytest.approx(320, abs=1)]
    assert _exposed_ms(rec, "left_fringe_h_p16_s0_x8") == [pytest.approx(2560, abs=1)]
    # The SIMULATED cameras honour it: 8 x the exposure, 8 x the signal (above black).
    black = plan.rig.sensor.black_level_dn
    base = _net(folder, "r00_c00", "left_fringe_h_p16_s0", black).mean()
    long = _net(folder, "r00_c00", "left_fringe_h_p16_s0_x8", black).mean()
    assert long / base == pytest.approx(8.0, rel=0.05)
    # The dose counts the real projector on-time: the twin's own record of its light.
    truth = twin.lights()
    proj_s = sum(i.duration_us(truth.now_us) for i in truth.of("PROJ")) / 1e6
    assert result.dose is not None and result.dose.on_s["PROJ"] == pytest.approx(proj_s, abs=1e-3)
    assert proj_s > 12 * (0.32 + 2.56)
    manifest = json.loads((folder / MANIFEST_NAME).read_text())
    assert manifest["capture"]["fringe_exposure"] == "metered"


async def test_a_bright_painting_is_metered_to_full_scale_without_a_bracket(
    make_config: MakeConfig, tmp_path: Path
) -> None:
    # 3 x 3 tiles: the centre tile sees only painting (the edge tiles also see past it).
    # The twin runs at 50x to keep nine tiles to a few seconds.
    (tmp_path / "twin50").mkdir()
    with TwinDevice(speed=50, workdir=tmp_path / "twin50") as twin:
        _, cfg, plan = make_config(
            twin.port,
            width=430,
            height=240,
            simulation="uniform_albedo = 0.8",
            time_scale=50,
        )
        result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    folder = cfg.output.folder
    assert_complete(folder, plan)
    rec = _tile(folder, "r01_c01")
    fe = rec["capture"]["fringe_exposure"]
    assert fe["brackets"] == [] and fe["dark_fraction"] <= 0.02
    assert 0.04 <= fe["base_s"] < 0.32 and fe["metered_fraction"] == pytest.approx(0.85, abs=0.01)
    metas = _metas(rec)
    assert len(metas) == 28 and not any(n.endswith("_x8") for n in metas)
    # The meter's prediction holds on the fringe frames taken: the per-pixel peak over the
    # six phase steps (A + B = white) puts the brightest passage at ~85 % of full scale.
    s = plan.rig.sensor
    for cam in ("left", "right"):
        steps = [
            _net(folder, "r01_c01", f"{cam}_fringe_h_p16_s{k}", s.black_level_dn) for k in range(6)
        ]
        peak = np.percentile(np.max(steps, axis=0), 99.9) / (s.max_dn - s.black_level_dn)
        assert peak == pytest.approx(0.85, abs=0.06), cam
    # The centre tile sees only painting; a corner tile also sees past its edges, but
    # meters only the painting: no bracket there either.
    assert fe["metered_share"] == 1.0
    corner = _tile(folder, "r00_c00")["capture"]["fringe_exposure"]
    assert corner["brackets"] == [] and corner["dark_fraction"] == 0.0
    assert 0.3 < corner["metered_share"] < 0.8


async def test_an_outer_tile_brackets_on_the_whole_frame_not_on_the_painting(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    # One tile over a light 110 x 70 mm painting: about 2/3 of the view is the black
    # beyond its edges. Metered on the whole frame, that black is "dark" and brackets.
    scans, folders = {}, {}
    for name, extra in (("painting", ""), ("whole", "[capture]\nmeter_painting_only = false")):
        _, cfg, plan = make_config(
            twin.port,
            name=name,
            width=110,
            height=70,
            simulation="uniform_albedo = 0.8",
            extra=extra,
        )
        result = await run_scan(plan, resume=False, install_signals=False)
        assert result.outcome == "finished", result.reason
        assert_complete(cfg.output.folder, plan)
        folders[name] = cfg.output.folder
        scans[name] = _tile(cfg.output.folder, "r00_c00")
    whole = scans["whole"]["capture"]["fringe_exposure"]
    painted = scans["painting"]["capture"]["fringe_exposure"]
    assert whole["brackets"] == [8.0] and whole["dark_fraction"] > 0.5
    assert whole["metered_share"] == 1.0 and len(_metas(scans["whole"])) == 52
    assert painted["brackets"] == [] and painted["dark_fraction"] == 0.0
    assert 0.1 < painted["metered_share"] < 0.4 and len(_metas(scans["painting"])) == 28
    # The painting's own level sets the base (the black does not pull it to max_gain).
    assert painted["base_s"] < 0.32 and painted["metered_fraction"] == pytest.approx(0.85, abs=0.01)
    # The log carries the same share.
    (logged,) = [e for e in log_events(folders["painting"]) if e["event"] == "tile_metered"]
    assert logged["metered_share"] == painted["metered_share"]


async def test_fixed_exposure_gives_todays_frames(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    _, cfg, plan = make_config(twin.port, width=180, height=100, extra=FIXED)
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    folder = cfg.output.folder
    assert_complete(folder, plan)
    rec = _tile(folder, "r00_c00")
    assert rec["capture"]["fringe_exposure"] is None
    metas = _metas(rec)
    assert len(metas) == 28
    expected = {"fringe": 0.04, "color": 0.04, "gloss": 0.1}
    assert all(m["exposure_s"] == expected[m["kind"]] for m in metas.values())
    manifest = json.loads((folder / MANIFEST_NAME).read_text())
    assert manifest["capture"]["fringe_exposure"] == "fixed"
    assert not any(f.get("optional") for f in manifest["capture"]["frames"])
    assert not any(e["event"] == "tile_metered" for e in log_events(folder))
    # One projector-lit block (colour, then the fringes), then the gloss sequence.
    kinds = [e["kind"] for e in rec["capture"]["events"] if e["kind"].startswith("projector")]
    assert kinds == ["projector_on", "projector_off"]
    with Journal(folder / JOURNAL_NAME) as j:
        assert j.entries(METERED) == []


async def test_clipped_colour_is_retaken_shorter(twin: TwinDevice, make_config: MakeConfig) -> None:
    # 0.2 s of white on a light painting saturates the colour frames.
    _, cfg, plan = make_config(
        twin.port,
        width=180,
        height=100,
        simulation="uniform_albedo = 0.8",
        extra="[capture]\ncolor_s = 0.2",
    )
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    folder = cfg.output.folder
    assert_complete(folder, plan)
    (metered,) = [e for e in log_events(folder) if e["event"] == "tile_metered"]
    assert metered["color_retakes"] >= 1 and metered["color_s"] < 0.2
    assert metered["clipped_fraction"] <= cfg.capture.color_clip_fraction
    rec = _tile(folder, "r00_c00")
    colour = _metas(rec)["left_color"]
    assert colour["exposure_s"] == pytest.approx(metered["color_s"])
    # Each take is in the record; the kept frame is the last, unclipped one.
    takes = _exposed_ms(rec, "left_color")
    assert len(takes) == metered["color_retakes"] + 1
    assert takes[0] == pytest.approx(200, abs=1) and takes[-1] == pytest.approx(
        1000 * metered["color_s"], abs=1
    )
    img = tifffile.imread(folder / "tiles" / "r00_c00" / "left_color.tiff")
    assert np.mean(img >= plan.rig.sensor.max_dn) <= cfg.capture.color_clip_fraction
    truth = twin.lights()
    proj_s = sum(i.duration_us(truth.now_us) for i in truth.of("PROJ")) / 1e6
    assert result.dose is not None and result.dose.on_s["PROJ"] == pytest.approx(proj_s, abs=1e-3)


def _journal_rows(path: Path, sql: str) -> list[tuple[Any, ...]]:
    if not path.exists():
        return []
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1.0) as db:
            return db.execute(sql).fetchall()
    except sqlite3.Error:
        return []  # the child is creating it


async def test_resume_keeps_the_tiles_metering(twin: TwinDevice, make_config: MakeConfig) -> None:
    # 2 x 1 tiles of the flat painting; no brackets, to keep the tiles short.
    path, cfg, plan = make_config(
        twin.port, width=300, height=100, extra="[capture]\nbracket_ratio = 1"
    )
    folder = cfg.output.folder
    jpath = folder / JOURNAL_NAME
    proc = start_scan(path)
    cut: str | None = None
    try:
        # Kill the scan once a tile is metered (journaled) but not yet done.
        async with asyncio.timeout(60):
            while cut is None:
                metered = {
                    r[0]
                    for r in _journal_rows(jpath, "SELECT tile_id FROM log WHERE kind = 'metered'")
                }
                done = {
                    r[0]
                    for r in _journal_rows(jpath, "SELECT tile_id FROM tiles WHERE state = 'done'")
                }
                cut = next(iter(sorted(metered - done)), None)
                await asyncio.sleep(0.01)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    with Journal(jpath) as j:
        first: dict[str, dict[str, object]] = {}
        for _, tile_id, data in j.entries(METERED):
            assert tile_id is not None
            first.setdefault(tile_id, data)
        assert j.tile(cut).state == "capturing"
    # (A kill in the instant between the tile's commit and its journal entry leaves it
    # complete on disk: resume then reconciles it instead of taking it again.)
    committed = (folder / "tiles" / cut).exists()
    result = await run_scan(plan, resume=True, install_signals=False)
    assert result.outcome == "finished", result.reason
    assert_complete(folder, plan)
    with Journal(jpath) as j:
        assert j.tile(cut).attempts == (1 if committed else 2)
        entries = j.entries(METERED)
    for tile_id, data in first.items():
        fe = _tile(folder, tile_id)["capture"]["fringe_exposure"]
        assert (fe["base_s"], fe["brackets"]) == (data["base_s"], data["brackets"]), tile_id
    assert _metas(_tile(folder, cut))["left_color"]["exposure_s"] == first[cut]["color_s"]
    if not committed:
        # The retaken tile reused the first attempt's metering rather than metering anew.
        again = [d for _, t, d in entries if t == cut]
        assert len(again) == 2 and again[1]["reused"] and again[1]["metered_attempt"] == 1


def test_the_simulated_cameras_honour_the_exposure_and_saturate(
    make_config: MakeConfig,
) -> None:
    _, cfg, plan = make_config("/dev/null", width=180, height=100)
    world = SimulatedWorld.from_config(cfg, plan.preset)
    tile = plan.grid.tiles[0]
    spec = next(s for s in plan.routine if s.name == "left_fringe_h_p16_s0")
    s = plan.rig.sensor
    frames = {t: world.render(spec, (tile.x_mm, tile.y_mm), t, 1) for t in (0.04, 0.32, 5.0)}
    net = {t: f.astype(np.float64) - s.black_level_dn for t, f in frames.items()}
    lit = net[0.04] > 0.01 * (s.max_dn - s.black_level_dn)  # on the painting, lit
    ratio = net[0.32][lit].mean() / net[0.04][lit].mean()
    assert ratio == pytest.approx(8.0, rel=0.03)
    clipped = {t: np.mean(f[lit] == s.max_dn) for t, f in frames.items()}
    assert clipped[0.04] == 0 and clipped[0.32] < 0.05 and clipped[5.0] > 0.3


async def test_a_colour_frame_that_never_arrives_fails_the_attempt_before_the_fringes(
    twin: TwinDevice, make_config: MakeConfig
) -> None:
    # The first download of the left camera is the first tile's colour frame: it hangs.
    _, cfg, plan = make_config(
        twin.port,
        width=180,
        height=100,
        camera_timeout_s=2.0,
        cameras='[cameras.faults]\nhang_on_download = 1\ncamera = "left"',
    )
    result = await run_scan(plan, resume=False, install_signals=False)
    assert result.outcome == "finished", result.reason
    folder = cfg.output.folder
    assert_complete(folder, plan)
    events = log_events(folder)
    failed = [e for e in events if e["event"] == "attempt_failed"]
    assert len(failed) == 1 and "CameraTimeout" in failed[0]["reason"]
    # The failed attempt metered nothing: the second one metered the tile afresh.
    (metered,) = [e for e in events if e["event"] == "tile_metered"]
    assert metered["attempt"] == 2 and not metered["reused"]
    rec = _tile(folder, "r00_c00")
    assert rec["capture"]["attempt"] == 2
    assert rec["capture"]["fringe_exposure"]["base_s"] == metered["base_s"]


def test_a_margin_that_leaves_no_painting_to_meter_is_refused_in_one_line(
    tmp_path: Path,
) -> None:
    # 60 mm in from each edge of a 110 x 70 mm painting leaves nothing to meter.
    cfg = tmp_path / "c.toml"
    text = config_text(tmp_path / "out", "/dev/null", width=110, height=70)
    cfg.write_text(text + "[capture]\nmeter_margin_mm = 60\n")
    for command in ("plan", "scan"):
        r = CliRunner().invoke(app, [command, str(cfg)])
        assert r.exit_code == 2, r.output
        out = " ".join(r.output.split())
        assert "capture.meter_margin_mm: tile r00_c00: camera left" in out, out
        assert "sees no pixel of the painting x 100..210 mm, y 100..170 mm" in out
        assert "less a 60 mm margin" in out and "Traceback" not in r.output
    assert not (tmp_path / "out").exists()
