"""``paintscan stitch`` end to end on a tile-maps set, and its one-line user errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from stitch_fixtures import OVERLAP, TILE_PX, truth_for
from typer.testing import CliRunner

from processing.cli_stitch import register
from processing.stitched_maps import open_stitched_maps
from processing.synthetic_tiles import cut_tiles, write_synthetic_set


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def root() -> None:
        """test root"""

    register(app)
    return app


@pytest.fixture(scope="module")
def tile_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    truth = truth_for(1, 2, kind="astronaut", seed=4)
    scan = cut_tiles(truth, rows=1, cols=2, tile_px=TILE_PX, overlap=OVERLAP, seed=5)
    root = tmp_path_factory.mktemp("cli") / "set"
    write_synthetic_set(root, scan)
    return root


def test_stitch_command_writes_readable_maps(tile_set: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = CliRunner().invoke(
        _app(), ["stitch", str(tile_set), "--out", str(out), "--workers", "0", "--no-exr"]
    )
    assert res.exit_code == 0, res.output
    assert "stitched 2 tiles" in res.output
    maps = open_stitched_maps(out)
    assert maps.shape[1] > TILE_PX[1]


def test_not_a_tile_set_is_a_one_line_error(tmp_path: Path) -> None:
    res = CliRunner().invoke(_app(), ["stitch", str(tmp_path), "--workers", "0"])
    assert res.exit_code == 2
    assert "neither a tile-maps set" in res.output and str(tmp_path) in res.output
    assert "Traceback" not in res.output


def test_archive_without_tile_maps_says_what_to_run(tmp_path: Path) -> None:
    (tmp_path / "manifest.json").write_text("{}")
    res = CliRunner().invoke(_app(), ["stitch", str(tmp_path), "--workers", "0"])
    assert res.exit_code == 2
    assert "paintscan process" in res.output


def test_bad_tile_json_names_the_file_and_key(tile_set: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "set"
    shutil.copytree(tile_set, copy)
    p = copy / "r00_c01" / "tile.json"
    data = json.loads(p.read_text())
    del data["pixel_mm"]
    p.write_text(json.dumps(data))
    res = CliRunner().invoke(_app(), ["stitch", str(copy), "--workers", "0"])
    assert res.exit_code == 2
    assert "r00_c01/tile.json" in res.output and "pixel_mm" in res.output
    assert "Traceback" not in res.output
