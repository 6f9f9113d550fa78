"""Benchmark: scan-archive write, read and check throughput for one tile of the paper's routine.

The tile holds the 28 frames of the paper's routine at the chosen preset's sensor
size (random codes up to the sensor's max_dn: the archive does not care what the pixels show).
Baselines measured in the same run on the same disk:

- write: the same bytes written with plain ``open().write``, without and with
  an fsync per file; the second ratio is the cost of TIFF + SHA-256 + atomic rename;
- read: ``np.fromfile`` of the raw bytes, against memory-mapped TIFF frames
  that are then summed (so every page is touched);
- check: hashing the tile's files alone, against the full ``check_archive``.

    .venv/bin/python bench/archive_io.py [--preset eighth|full|sixteenth] [--tiles 2]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from processing.archive.digest import path_digest
from processing.archive.manifest_builder import build_manifest
from processing.archive.models import (
    CalibrationRef,
    FrameMeta,
    Painting,
    PatternSetRef,
    TileCapture,
)
from processing.archive.reader import open_archive
from processing.archive.tiling import plan_tile_grid
from processing.archive.validate import check_archive
from processing.archive.writer import ArchiveWriter
from processing.synthetic.simulate_scan import TILE_FOOTPRINT_MM, planned_shape
from processing.virtual_rig.rig import nominal_rig
from processing.virtual_rig.rig_file import rig_to_dict
from processing.virtual_rig.routine import PatternSet, tile_routine


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="eighth")
    ap.add_argument("--tiles", type=int, default=2)
    ap.add_argument("--dir", type=Path, default=None, help="where to write (default: a temp dir)")
    args = ap.parse_args()

    rig = nominal_rig(args.preset)
    routine = tile_routine(PatternSet.paper())
    metas = [FrameMeta.from_spec(s, simulated=True, bits=rig.sensor.bits) for s in routine]
    shapes = [planned_shape(s, rig) for s in routine]
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, rig.sensor.max_dn + 1, sh, dtype=np.uint16) for sh in shapes]
    tile_bytes = sum(f.nbytes for f in frames)

    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        root = Path(tmp) / "scan"
        (root / "calibration").mkdir(parents=True)
        (root / "calibration" / "none.txt").write_text("benchmark\n")
        tw, th = TILE_FOOTPRINT_MM
        grid = plan_tile_grid(
            x0_mm=0.0,
            y0_mm=0.0,
            width_mm=tw + (args.tiles - 1) * tw * 0.7,
            height_mm=th,
            tile_width_mm=tw,
            tile_height_mm=th,
            overlap=0.3,
        )
        manifest = build_manifest(
            painting=Painting(
                name="bench", width_mm=300, height_mm=100, origin_x_mm=0, origin_y_mm=0
            ),
            rig_geometry=rig_to_dict(rig),
            rig_preset=args.preset,
            grid=grid,
            frames=list(zip(metas, shapes, strict=True)),
            patterns=PatternSetRef(
                name="paper", periods_px=(16.0,), steps=(6,), directions=("h", "v")
            ),
            polarizer_deg=(0.0, 90.0),
            led_level=1.0,
            exposures_s={"fringe": 0.04},
            simulated=True,
            calibration=CalibrationRef(
                kind="frames", path="calibration", sha256=path_digest(root / "calibration")
            ),
        )
        writer = ArchiveWriter.create(root, manifest)
        record = TileCapture(
            stage_commanded_mm=(0.0, 0.0),
            capture_start_utc="2026-01-01T00:00:00Z",
            capture_end_utc="2026-01-01T00:00:01Z",
        )

        raw = Path(tmp) / "raw"
        raw.mkdir()
        t = time.perf_counter()
        for k in range(len(grid.tiles)):
            for i, f in enumerate(frames):
                with (raw / f"{k}_{i}.bin").open("wb") as fh:
                    fh.write(f.tobytes())
        t_raw = (time.perf_counter() - t) / len(grid.tiles)

        t = time.perf_counter()
        for k in range(len(grid.tiles)):
            for i, f in enumerate(frames):
                with (raw / f"{k}_{i}.sync").open("wb") as fh:
                    fh.write(f.tobytes())
                    fh.flush()
                    os.fsync(fh.fileno())
        t_raw_sync = (time.perf_counter() - t) / len(grid.tiles)

        t = time.perf_counter()
        for tile in grid.tiles:
            writer.write_tile(tile.tile_id, zip(metas, frames, strict=True), record)
        t_write = (time.perf_counter() - t) / len(grid.tiles)

        t = time.perf_counter()
        total = 0
        for k in range(len(grid.tiles)):
            for i in range(len(frames)):
                total += int(np.fromfile(raw / f"{k}_{i}.bin", dtype=np.uint16).sum())
        t_raw_read = (time.perf_counter() - t) / len(grid.tiles)

        t = time.perf_counter()
        total2 = 0
        for view in open_archive(root).tiles():
            for _, arr in view.frames():
                total2 += int(arr.sum())
        t_read = (time.perf_counter() - t) / len(grid.tiles)
        assert total == total2

        t = time.perf_counter()
        for p in sorted((root / "tiles").rglob("*.tiff")):
            hashlib.sha256(p.read_bytes()).hexdigest()
        t_hash = (time.perf_counter() - t) / len(grid.tiles)

        t = time.perf_counter()
        problems = check_archive(root)
        t_check = (time.perf_counter() - t) / len(grid.tiles)
        assert problems == [], problems

    mb = tile_bytes / 1e6
    print(f"preset {args.preset}: one tile = 28 frames, {mb:.1f} MB; {len(grid.tiles)} tiles")
    print(f"write  archive {t_write:7.3f} s/tile ({mb / t_write:7.1f} MB/s)  "
          f"raw no-fsync {t_raw:7.3f} s  ratio {t_write / t_raw:5.2f}; "
          f"raw+fsync {t_raw_sync:7.3f} s  ratio {t_write / t_raw_sync:5.2f}")  # fmt: skip
    print(f"read   memmap  {t_read:7.3f} s/tile ({mb / t_read:7.1f} MB/s)  "
          f"np.fromfile  {t_raw_read:7.3f} s  ratio {t_read / t_raw_read:5.2f}")  # fmt: skip
    print(f"check  full    {t_check:7.3f} s/tile ({mb / t_check:7.1f} MB/s)  "
          f"sha256 only  {t_hash:7.3f} s  ratio {t_check / t_hash:5.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
