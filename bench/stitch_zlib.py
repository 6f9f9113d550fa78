"""Benchmark: zlib level of the stitched pyramid's TIFF tiles (size and CPU per level).

SIMULATED maps: one tile of the ``stitch_sunflowers.py`` set at 0.05 mm (built
on first use by that bench, in the temp folder), cut into the writer's
256-px tiles and compressed with zlib at levels 1, 3 (the writer's level
before this bench) and 6. Printed per map: compressed size as a fraction of
raw, CPU ms per MiB, and both as ratios against level 3 measured in this run.
Then the tile's maps are written end to end (``write_stitched_maps_streamed``:
pyramid, TIFF tiles on 2 threads, no EXR) three times with level 3 for every map
and with the writer's levels, alternately: CPU seconds, wall and bytes.

    .venv/bin/python bench/stitch_zlib.py [--tile DIR]
"""

from __future__ import annotations

import argparse
import resource
import shutil
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np
import tifffile
import zarr
from stitch_common import CACHE

from processing.stitched_maps import (
    MAP_DTYPES,
    MAP_FILES,
    TIFF_TILE,
    write_stitched_maps_streamed,
    zlib_level,
)

DEFAULT = CACHE / "set_6x7_3600x1800_0.05_1" / "r02_c03"
MAPS = ("color_linear", "height_um", "gloss", "mask_normal", "mask_shadow")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tile", type=Path, default=DEFAULT)
    args = ap.parse_args()
    if not args.tile.is_dir():
        raise SystemExit(
            f"{args.tile}: no such tile; run bench/stitch_sunflowers.py --pixel-mm 0.05"
        )
    for name in MAPS:
        a = np.ascontiguousarray(tifffile.imread(args.tile / f"{name}.tif"))
        t = TIFF_TILE
        blocks = [
            a[r : r + t, c : c + t].tobytes()
            for r in range(0, a.shape[0] - t + 1, t)
            for c in range(0, a.shape[1] - t + 1, t)
        ]
        raw = sum(map(len, blocks)) / 2**20
        res = {}
        for lvl in (1, 3, 6):
            c0 = time.process_time()
            n = sum(len(zlib.compress(b, lvl)) for b in blocks) / 2**20
            res[lvl] = (n / raw, (time.process_time() - c0) * 1000 / raw)
        base = res[3]
        line = ", ".join(
            f"level {k}: {f:.3f} of raw ({f / base[0]:.2f}x), "
            f"{ms:.1f} ms CPU/MiB ({ms / base[1]:.2f}x)"
            for k, (f, ms) in res.items()
        )
        print(f"{name} ({raw:.1f} MiB, writer level {zlib_level(a.dtype)}): {line}")
    _end_to_end(args.tile)


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _end_to_end(tile: Path) -> None:
    tmp = Path(tempfile.mkdtemp())
    try:
        arrays = {}
        for name in MAP_FILES:
            a = tifffile.imread(tile / f"{'valid' if name == 'coverage' else name}.tif")
            a = a.astype(np.dtype(str(MAP_DTYPES[name])))
            z = zarr.create_array(
                str(tmp / "c" / name),
                shape=a.shape,
                chunks=(1024, 1024, 3)[: a.ndim],
                dtype=a.dtype,
            )
            z[:] = a
            arrays[name] = z
        res: dict[str, list[tuple[float, float, float]]] = {"level 3": [], "writer": []}
        for rep in range(3):
            for label, level in (("level 3", 3), ("writer", None)):
                out = tmp / f"out{rep}{label[0]}"
                c, t = _cpu(), time.perf_counter()
                write_stitched_maps_streamed(
                    out, painting="p", pixel_mm=0.05, arrays=arrays, exr_height=False, zlib=level
                )
                size = sum(f.stat().st_size for f in out.glob("*.tif")) / 2**20
                res[label].append((_cpu() - c, time.perf_counter() - t, size))
        base = np.median(np.array(res["level 3"]), axis=0)
        for label, rows in res.items():
            m = np.median(np.array(rows), axis=0)
            print(
                f"write, {label}: median CPU {m[0]:.2f} s ({m[0] / base[0]:.2f}x), "
                f"wall {m[1]:.2f} s, {m[2]:.1f} MiB ({m[2] / base[2]:.3f}x)"
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
