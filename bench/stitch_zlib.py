"""Benchmark: zlib level of the stitched pyramid's TIFF tiles (size and CPU per level).

SIMULATED maps: one tile of the ``stitch_sunflowers.py`` set at 0.05 mm (built
on first use by that bench, in the temp folder), cut into the writer's
256-px tiles and compressed with zlib at levels 1, 3 (the writer's level
before this bench) and 6. Printed per map: compressed size as a fraction of
raw, CPU ms per MiB, and both as ratios against level 3 measured in this run.

    .venv/bin/python bench/stitch_zlib.py [--tile DIR]
"""

from __future__ import annotations

import argparse
import time
import zlib
from pathlib import Path

import numpy as np
import tifffile
from stitch_common import CACHE

from processing.stitched_maps import TIFF_TILE, zlib_level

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


if __name__ == "__main__":
    main()
