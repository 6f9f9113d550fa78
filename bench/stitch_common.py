"""Helpers shared by the stitch_*.py benchmarks (nothing to run here).

- ``PeakRss``: samples the resident memory of this process and all its
  children (the Dask workers) and keeps the peak of their sum, and counts the
  CPU seconds the tree used;
- ``synthetic_set``: a SIMULATED tile-maps set cut from a synthetic painting
  (the painting is cached in the system temp folder so reruns skip the slow
  truth generation); tiles are written as they are cut, never all in memory;
- ``cached_set``: the same set kept in the temp folder, for the large benchmarks.
"""

from __future__ import annotations

import contextlib
import json
import pickle
import tempfile
import threading
import time
from pathlib import Path
from types import TracebackType

import psutil

from processing.synthetic.paintings import make_painting
from processing.synthetic_tiles import (
    SyntheticScan,
    TileDegradation,
    cut_tiles,
    painting_shape_for,
)
from processing.tile_maps import write_tile_maps, write_tile_maps_set_info
from processing.virtual_rig.painting import PaintingTruth

CACHE = Path(tempfile.gettempdir()) / "paintscan-stitch-bench"
MARGIN = 11


class PeakRss:
    """Peak of the summed RSS of this process tree, sampled every ``period_s``."""

    def __init__(self, period_s: float = 0.05) -> None:
        self.period_s = period_s
        self.peak_bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _sample(self) -> int:
        me = psutil.Process()
        total = me.memory_info().rss
        for child in me.children(recursive=True):
            with contextlib.suppress(psutil.Error):  # a worker may exit meanwhile
                total += child.memory_info().rss
        return int(total)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak_bytes = max(self.peak_bytes, self._sample())
            time.sleep(self.period_s)

    def _cpu(self) -> dict[int, float]:
        me = psutil.Process()
        out = {}
        for p in [me, *me.children(recursive=True)]:
            with contextlib.suppress(psutil.Error):
                t = p.cpu_times()
                out[p.pid] = t.user + t.system
        return out

    def __enter__(self) -> PeakRss:
        self.baseline_bytes = self._sample()
        self._cpu0 = self._cpu()
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stop.set()
        self._thread.join()
        self.peak_bytes = max(self.peak_bytes, self._sample())
        cpu1 = self._cpu()
        # CPU seconds of the tree: a fair figure on a machine shared with other jobs
        self.cpu_s = sum(t - self._cpu0.get(pid, 0.0) for pid, t in cpu1.items())

    def cpu_now(self) -> float:
        """CPU seconds the tree has used since ``__enter__`` (live processes), for phases."""
        return sum(t - self._cpu0.get(pid, 0.0) for pid, t in self._cpu().items())

    @property
    def peak_gib(self) -> float:
        """Peak summed RSS, GiB."""
        return self.peak_bytes / 2**30


def truth_for(
    rows: int,
    cols: int,
    tile_px: tuple[int, int],
    overlap: float | tuple[float, float],
    *,
    pixel_mm: float,
    seed: int = 1,
) -> PaintingTruth:
    """A Sunflowers-like synthetic painting just big enough for the grid (cached on disk)."""
    h, w = painting_shape_for(rows, cols, tile_px, overlap, MARGIN)
    key = CACHE / f"truth_{h}x{w}_{pixel_mm}_{seed}.pkl"
    if key.is_file():
        with key.open("rb") as f:
            truth: PaintingTruth = pickle.load(f)
        return truth
    truth = make_painting(
        "sunflowers", size_mm=(w * pixel_mm, h * pixel_mm), pixel_mm=pixel_mm, seed=seed
    )
    CACHE.mkdir(parents=True, exist_ok=True)
    with key.open("wb") as f:
        pickle.dump(truth, f)
    return truth


def synthetic_set(
    root: Path,
    truth: PaintingTruth,
    *,
    rows: int,
    cols: int,
    tile_px: tuple[int, int],
    overlap: float | tuple[float, float],
    seed: int = 1,
) -> SyntheticScan:
    """Cut a grid of degraded tiles (3 px stage error) and write it as a tile-maps set.

    Each tile is written as soon as it is cut, so the returned scan has no tiles
    (its ``true_px`` and the rest are kept).
    """
    scan = cut_tiles(
        truth,
        rows=rows,
        cols=cols,
        tile_px=tile_px,
        overlap=overlap,
        degradation=TileDegradation(),
        seed=seed,
        on_tile=lambda t: write_tile_maps(root / t.info.tile_id, t, exr=False),
    )
    write_tile_maps_set_info(root, scan.set_info)
    return scan


def cached_set(
    rows: int,
    cols: int,
    tile_px: tuple[int, int],
    overlap: float | tuple[float, float],
    *,
    pixel_mm: float,
    seed: int = 1,
) -> tuple[Path, dict[str, tuple[float, float]]]:
    """A tile-maps set kept in the temp folder (built on first use) and its true positions."""
    root = CACHE / f"set_{rows}x{cols}_{tile_px[0]}x{tile_px[1]}_{pixel_mm}_{seed}"
    done = root / "true_px.json"
    if not done.is_file():
        truth = truth_for(rows, cols, tile_px, overlap, pixel_mm=pixel_mm, seed=seed)
        scan = synthetic_set(
            root, truth, rows=rows, cols=cols, tile_px=tile_px, overlap=overlap, seed=seed
        )
        done.write_text(json.dumps(scan.true_px), encoding="utf-8")
    true_px = {k: (float(v[0]), float(v[1])) for k, v in json.loads(done.read_text()).items()}
    return root, true_px


if __name__ == "__main__":
    print("stitch_common: helpers of the stitch_*.py benchmarks; nothing to measure here")
