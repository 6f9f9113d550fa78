"""Benchmark: the stitched-map writer's memory and time with tifffile's buffer bounded or not.

SIMULATED maps: noise of the stitched maps' dtypes (noise compresses like the
measured maps, which are noise-dominated) in zarr arrays on disk, ROWS × COLS
pixels each. ``write_stitched_maps_streamed`` (pyramids, 2 map threads, TIFF
tiles compressed on 2 threads, no EXR) writes them once with tifffile's default
batch of uncompressed tiles (512 MiB per map being written: the baseline) and
once with ``TIFF_WRITE_BUFFER_BYTES``, alternately, each run in a fresh
process. Printed: peak RSS growth during the write, wall and CPU seconds, and
the bounded writer's figures as ratios against the baseline of this run. The
two runs' files are compared byte for byte.

    .venv/bin/python bench/stitch_writer_buffer.py [--rows 8000 --cols 6000 --repeats 2]
"""

from __future__ import annotations

import argparse
import filecmp
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zarr

from processing import stitched_maps
from processing.stitched_maps import MAP_DTYPES, MAP_FILES, write_stitched_maps_streamed


def make_maps(folder: Path, rows: int, cols: int) -> None:
    """Noise maps in zarr arrays under ``folder`` (one per key of ``MAP_FILES``)."""
    for name in MAP_FILES:
        dtype = MAP_DTYPES[name]
        shape = (rows, cols, 3) if name == "color_linear" else (rows, cols)
        arr = zarr.create_array(
            str(folder / name), shape=shape, chunks=(1024, 1024, 3)[: len(shape)], dtype=dtype
        )
        for r in range(0, rows, 1024):
            rng = np.random.default_rng(r)
            part = (min(1024, rows - r), *shape[1:])
            if dtype.kind == "f":
                arr[r : r + 1024] = rng.normal(0.0, 50.0, part).astype(dtype)
            else:
                top = 2 if dtype == np.uint8 else 65536
                arr[r : r + 1024] = rng.integers(0, top, part).astype(dtype)


def write_once(maps: Path, out: Path, bounded: bool) -> dict[str, float]:
    """One write in this process; returns RSS growth (MiB), wall and CPU seconds."""
    if not bounded:
        stitched_maps.TIFF_WRITE_BUFFER_BYTES = None
    arrays = {name: zarr.open_array(str(maps / name), mode="r") for name in MAP_FILES}
    before = _rss_mib()
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    write_stitched_maps_streamed(
        out, painting="bench", pixel_mm=0.025, arrays=arrays, exr_height=False
    )
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return {"rss_mib": r1.ru_maxrss / 1024 - before, "wall_s": wall, "cpu_s": cpu}


def _rss_mib() -> float:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=8000)
    ap.add_argument("--cols", type=int, default=6000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--child", nargs=3, metavar=("MAPS", "OUT", "BOUNDED"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        maps, out, bounded = args.child
        print(json.dumps(write_once(Path(maps), Path(out), bounded == "1")))
        return
    work = Path(tempfile.mkdtemp(prefix="paintscan-bench-writer-"))
    try:
        make_maps(work / "maps", args.rows, args.cols)
        mpx = args.rows * args.cols / 1e6
        print(f"SIMULATED noise maps {args.rows} x {args.cols} ({mpx:.1f} Mpx per map)")
        runs: dict[bool, list[dict[str, float]]] = {False: [], True: []}
        for k in range(args.repeats):
            for bounded in (False, True):
                out = work / f"out_{int(bounded)}"
                shutil.rmtree(out, ignore_errors=True)
                cmd = [
                    sys.executable,
                    __file__,
                    "--child",
                    str(work / "maps"),
                    str(out),
                    str(int(bounded)),
                ]
                res = json.loads(
                    subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
                )
                runs[bounded].append(res)
                label = "bounded " if bounded else "baseline"
                print(
                    f"  run {k + 1} {label}: peak RSS growth {res['rss_mib']:7.1f} MiB, "
                    f"wall {res['wall_s']:6.2f} s, CPU {res['cpu_s']:6.2f} s"
                )
        same = all(
            filecmp.cmp(work / "out_0" / f, work / "out_1" / f, shallow=False)
            for f in MAP_FILES.values()
        )
        base = {k: float(np.median([r[k] for r in runs[False]])) for k in runs[False][0]}
        new = {k: float(np.median([r[k] for r in runs[True]])) for k in runs[True][0]}
        print(
            f"bounded buffer ({stitched_maps.TIFF_WRITE_BUFFER_BYTES / 2**20:.0f} MiB) vs "
            f"tifffile's default, medians: peak RSS growth {new['rss_mib']:.0f} vs "
            f"{base['rss_mib']:.0f} MiB (ratio {new['rss_mib'] / base['rss_mib']:.2f}), wall "
            f"{new['wall_s']:.2f} vs {base['wall_s']:.2f} s (ratio "
            f"{new['wall_s'] / base['wall_s']:.2f}), CPU {new['cpu_s']:.2f} vs "
            f"{base['cpu_s']:.2f} s (ratio {new['cpu_s'] / base['cpu_s']:.2f}); "
            f"files identical: {same}"
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
