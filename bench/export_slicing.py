"""Benchmark: voxel slicing of a 1 m² painting at 450 dpi stays within bounded memory.

Each case runs in its own process, which builds the per-pixel slicing inputs
(top layer index and color material, as memory maps on disk, strip by strip
from a procedural relief of impasto-like bumps up to 1.1 mm) and streams the
slice stack into a BigTIFF. The figure is the peak resident memory of each
process; the baseline is the same pipeline on a painting 1/16 of the area,
so a ratio near 1 means memory does not grow with the painting's size.

    .venv/bin/python bench/export_slicing.py [--side-mm 1000] [--layer-um 10]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from processing.export.halftone import blue_noise_mask
from processing.export.voxel_slices import SliceSource, color_materials, write_slice_stack_tiff

DPI = 450.0


def relief_um(rows: slice, cols: int, *, seed: int) -> np.ndarray:
    """Procedural relief: a ground layer plus smooth bumps, 0-1100 µm, deterministic per row."""
    r = np.arange(rows.start, rows.stop, dtype=np.float64)[:, None]
    c = np.arange(cols, dtype=np.float64)[None, :]
    phase = seed * 0.37
    bumps = np.sin(r / 41.0 + phase) * np.cos(c / 57.0) + 0.5 * np.sin((r + c) / 23.0)
    return np.clip(300.0 + 400.0 * bumps, 0.0, 1100.0)


def rss_anon_mib() -> float:
    """Anonymous resident memory of this process (heap, arrays), MiB; excludes file-backed maps."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class PeakSampler:
    """Samples anonymous RSS every 20 ms on a thread and keeps the peak."""

    def __init__(self) -> None:
        self.peak = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, rss_anon_mib())
            time.sleep(0.02)

    def __enter__(self) -> PeakSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def run_case(side_mm: float, layer_um: float, folder: str, queue: mp.Queue) -> None:  # type: ignore[type-arg]
    pixel_mm = 25.4 / DPI
    n = round(side_mm / pixel_mm)
    work = Path(folder)
    sampler = PeakSampler().__enter__()
    start = time.perf_counter()
    top = np.lib.format.open_memmap(work / "top.npy", mode="w+", dtype=np.uint16, shape=(n, n))
    color = np.lib.format.open_memmap(work / "color.npy", mode="w+", dtype=np.uint8, shape=(n, n))
    mask = blue_noise_mask(64)
    for r0 in range(0, n, 256):
        rows = slice(r0, min(n, r0 + 256))
        top[rows] = np.floor(relief_um(rows, n, seed=1) / layer_um).astype(np.uint16)
        cmyk = np.zeros((rows.stop - r0, n, 4), dtype=np.float32)
        cmyk[..., 0] = 0.3
        cmyk[..., 2] = 0.5
        color[rows] = color_materials(cmyk, mask=mask, row0=r0, col0=0)
    prepared = time.perf_counter()
    prepare_peak = sampler.peak
    sampler.peak = rss_anon_mib()
    source = SliceSource(top=top, color=color, n_layers=int(top.max()) + 1)
    pages = write_slice_stack_tiff(
        work / "voxels.tif", source, pixel_mm=pixel_mm, layer_um=layer_um
    )
    done = time.perf_counter()
    sampler.__exit__()
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    queue.put(
        {
            "side_mm": side_mm,
            "pixels": n * n,
            "pages": pages,
            "prepare_s": prepared - start,
            "slice_s": done - prepared,
            "peak_mib": peak_mib,
            "peak_anon_mib": sampler.peak,
            "prepare_peak_anon_mib": prepare_peak,
            "stack_gib": (work / "voxels.tif").stat().st_size / 2**30,
            "page_mib": n * n / 2**20,
        }
    )


def measure(side_mm: float, layer_um: float) -> dict[str, float]:
    ctx = mp.get_context("spawn")
    queue: mp.Queue = ctx.Queue()  # type: ignore[type-arg]
    with tempfile.TemporaryDirectory(prefix="paintscan-slicing-") as folder:
        proc = ctx.Process(target=run_case, args=(side_mm, layer_um, folder, queue))
        proc.start()
        result: dict[str, float] = queue.get()
        proc.join()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--side-mm", type=float, default=1000.0)
    parser.add_argument("--layer-um", type=float, default=10.0)
    args = parser.parse_args()
    baseline = measure(args.side_mm / 4.0, args.layer_um)
    full = measure(args.side_mm, args.layer_um)
    for name, r in (("baseline", baseline), ("painting", full)):
        print(
            f"{name:9s} {r['side_mm']:.0f} x {r['side_mm']:.0f} mm at {DPI:g} dpi: "
            f"{r['pixels'] / 1e6:.0f} Mpx/page, {r['pages']} pages, "
            f"prepare {r['prepare_s']:.1f} s, "
            f"slice {r['slice_s']:.1f} s, stack {r['stack_gib']:.2f} GiB, "
            f"slicing peak anonymous memory {r['peak_anon_mib']:.0f} MiB (preparing the "
            f"inputs: {r['prepare_peak_anon_mib']:.0f} MiB), peak RSS with the on-disk maps "
            f"{r['peak_mib']:.0f} MiB (one page in memory: {r['page_mib']:.0f} MiB)"
        )
    print(
        "slicing peak anonymous memory ratio painting/baseline = "
        f"{full['peak_anon_mib'] / baseline['peak_anon_mib']:.2f} "
        f"for {full['pixels'] / baseline['pixels']:.0f}x the area; "
        f"peak anonymous vs one in-memory page = {full['peak_anon_mib'] / full['page_mib']:.2f}"
    )


if __name__ == "__main__":
    main()
