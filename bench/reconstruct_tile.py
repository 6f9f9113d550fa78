"""Benchmark: reconstruct one tile (height, gloss, masks, infill) and measure it against the truth.

Renders one SIMULATED tile with the virtual rig (the as-built rig, with sensor
noise) into a frame cache (``.npy``, memory-mapped when read back, as archive
frames are). ``--exposure metered`` (default) meters the fringe exposure from
the colour frames and adds an exposure bracket where the tile is dark
(``processing.exposure``, as ``paintscan simulate`` and the edge do: 28 frames,
or 52 with the bracket); ``--exposure fixed`` renders the paper's 28 frames at
0.04 s. ``--with-45`` adds the 45° gloss frame (polariser angles 0/45/90, as
``paintscan simulate`` can): gloss by Stokes and the photometric x-slope from the
diffuse part. Each mode has its own cache folder. Then in fresh processes:

1. reconstructs it with 1 worker process (``--threads`` threads, default 2), timing
   wall and CPU seconds and sampling the peak RSS of the worker and of the process tree;
2. reconstructs two copies at once on 2 single-threaded worker processes (throughput);
3. compares the maps with the truth: height RMSE, holes, gloss Pearson r, masks.

Height RMSE is reported against two truths: the **point truth** (the rendered
surface at each grid point) and the **seen truth** (that surface through the left
camera's pixel lattice and the pipeline's resampling: what a perfect measurement
gives); their difference is the measurand's floor. Also the error where the
painting is darker than 1 % green albedo (the noise there is ∝ 1/√albedo) and on
steep relief (true slope ≥ 0.2, the edge-preservation figure). The pipeline's
height denoise is on by default (``ProcessOptions.height_denoise_above_um``);
with ``--height-denoise off`` the figures it would give (above 0 and 10 µm) are
printed too, from the same run's height map through ``tile_pipeline.denoised_height``.

The reconstruction uses the as-built geometry and sensor constants (no calibration
solve at full resolution here); colour is left out (it needs the calibration's flat
field). The load average is printed: other work on the machine inflates the wall times.
Baselines measured in this run: the 1-worker time (for the 2-worker ratio);
also printed, the paper's 12 min per tile.

    .venv/bin/python bench/reconstruct_tile.py [--preset full|eighth|sixteenth] [--noise-free]
        [--painting sunflowers|astronaut|flat] [--cache DIR] [--threads N]
        [--height-denoise default|off|X] [--exposure metered|fixed] [--no-throughput]
        [--with-45]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import os
import pickle
import threading
import time
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt
import psutil

from processing.exposure import ExposurePolicy

if TYPE_CHECKING:
    from processing.reconstruct.height import FringeSet, HeightResult
    from processing.reconstruct.tile_pipeline import ProcessOptions, TileCalibration, TileProducts

F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]

PAPER_SECONDS_PER_TILE = 12 * 60.0


def _render(
    cache: Path,
    preset: str,
    painting_kind: str,
    noise: bool,
    metered: bool,
    angles: tuple[float, ...] = (0.0, 90.0),
) -> None:
    from processing.synthetic.metering import MeteredTileRender
    from processing.synthetic.paintings import PaintingKind, make_painting
    from processing.synthetic.simulate_scan import MOVE_TIME_MS, READOUT_MS
    from processing.virtual_rig import PatternSet, perturbed_rig, render_tile, tile_routine
    from processing.virtual_rig.rig import nominal_rig

    if (cache / "done").is_file():
        return
    cache.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    cpu = time.process_time()
    px = {"full": 0.025, "eighth": 0.1, "sixteenth": 0.2}[preset]
    truth = make_painting(
        cast(PaintingKind, painting_kind), size_mm=(250.0, 150.0), pixel_mm=px, seed=5
    ).moved_to(-125.0, -75.0)
    rig = perturbed_rig(preset, seed=1)
    routine = tile_routine(PatternSet.paper(), polarizer_angles=angles)
    # The edge meters with the nominal rig's sensor constants.
    metering = MeteredTileRender(
        PatternSet.paper(), angles, ExposurePolicy(), nominal_rig(preset).sensor
    )
    frames = render_tile(
        truth,
        rig,
        (0.0, 0.0),
        metering.first_frames() if metered else routine,
        seed=3,
        workers=2,
        noise=noise,
        then=metering.rest_of_routine if metered else None,
    )
    exposures = {}
    for spec, frame in frames:
        np.save(cache / f"{spec.name}.npy", frame)
        exposures[spec.name] = spec.exposure_s
    done = metering.routine if metered else routine
    capture_s = (MOVE_TIME_MS + sum(s.exposure_s * 1000.0 + READOUT_MS for s in done)) / 1000.0
    record = {
        "exposure": "metered" if metered else "fixed",
        "metering": None if metering.result is None else metering.result.record(),
        "exposures_s": exposures,
        "capture_s": capture_s,
    }
    (cache / "metering.json").write_text(json.dumps(record, indent=2) + "\n")
    with open(cache / "scene.pkl", "wb") as f:
        pickle.dump({"truth": truth, "rig": rig}, f)
    (cache / "done").write_text("ok\n")
    print(
        f"rendered {len(done)} frames ({preset}) in {time.perf_counter() - t:.0f} s wall, "
        f"{time.process_time() - cpu:.0f} CPU s (this process)"
    )


def _metering(cache: Path) -> dict[str, Any] | None:
    """The cache's metering record (None for caches rendered before metering existed)."""
    path = cache / "metering.json"
    return cast("dict[str, Any]", json.loads(path.read_text())) if path.is_file() else None


class _PeakRss:
    """Samples the RSS of this process (with ``tree``: plus its children) every 50 ms."""

    def __init__(self, *, tree: bool = False) -> None:
        self.peak = 0
        self._tree = tree
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        p = psutil.Process()
        while not self._stop.is_set():
            procs = [p, *p.children(recursive=True)] if self._tree else [p]
            total = 0
            for q in procs:
                with contextlib.suppress(psutil.Error):  # a child just ended
                    total += q.memory_info().rss
            self.peak = max(self.peak, total)
            self._stop.wait(0.05)

    def stop(self) -> int:
        self._stop.set()
        self._t.join()
        return self.peak


def _height_figures(
    h: HeightResult, point: F32, seen: F32, dark: BoolArray, steep: BoolArray, tag: str
) -> dict[str, float]:
    """RMSE (µm) of one height map: every valid pixel, quality ≥ 0.5, dark, steep; both truths."""
    from processing.reconstruct.evaluation import height_errors

    g = h.grid
    q50 = h.valid & (h.quality >= 0.5)
    out = {f"{tag}q50_fraction": float(q50.mean())}
    for truth_tag, truth in (("", point), ("seen_", seen)):
        for use_tag, use in (("", h.valid), ("q50_", q50), ("dark_", h.valid & dark)):
            out[f"{tag}{truth_tag}rmse_{use_tag}um"] = height_errors(h.z_um, truth, use, g).rmse_um
        out[f"{tag}{truth_tag}rmse_steep_um"] = height_errors(
            h.z_um, truth, h.valid & steep, g
        ).rmse_um
    return out


def _print_height(one: dict[str, float], tag: str, label: str) -> None:
    p = tag
    print(
        f"height RMSE ({label}) vs point truth: {one[p + 'rmse_um']:.1f} um on every valid pixel; "
        f"{one[p + 'rmse_q50_um']:.1f} um where quality >= 0.5 ({one[p + 'q50_fraction']:.0%} "
        f"of the tile); dark (green albedo < 1 %, {one['dark_fraction']:.0%}) "
        f"{one[p + 'rmse_dark_um']:.1f} um; steep relief (slope >= 0.2, "
        f"{one['steep_fraction']:.1%}) {one[p + 'rmse_steep_um']:.1f} um; target <= 10 um"
    )
    print(
        f"height RMSE ({label}) vs seen truth: {one[p + 'seen_rmse_um']:.1f} / "
        f"{one[p + 'seen_rmse_q50_um']:.1f} / dark {one[p + 'seen_rmse_dark_um']:.1f} / "
        f"steep {one[p + 'seen_rmse_steep_um']:.1f} um"
    )


#: Green-albedo bins of the height figures (the noise there is ∝ 1/√albedo).
ALBEDO_BINS = (0.0, 0.003, 0.01, 0.03, 0.1, 1.01)
ALBEDO_LABELS = ("<0.3 %", "0.3-1 %", "1-3 %", "3-10 %", ">10 %")


def _albedo_bins(h: HeightResult, point: F32, green: F32, tag: str) -> dict[str, float]:
    """Per green-albedo bin: share of the tile, holes, RMSE and median σ (µm) of the valid."""
    from processing.reconstruct.evaluation import height_errors

    out = {}
    for k, (lo, hi) in enumerate(pairwise(ALBEDO_BINS)):
        inside = (green >= lo) & (green < hi)
        use = inside & h.valid
        out[f"{tag}bin{k}_share"] = float(inside.mean())
        out[f"{tag}bin{k}_holes"] = float(1.0 - use.sum() / max(1, inside.sum()))
        out[f"{tag}bin{k}_rmse_um"] = height_errors(h.z_um, point, use, h.grid).rmse_um
        out[f"{tag}bin{k}_sigma_um"] = float(np.nanmedian(h.sigma_um[use])) if use.any() else np.nan
    return out


def _print_bins(one: dict[str, float], tag: str, label: str) -> None:
    cells = []
    for k, name in enumerate(ALBEDO_LABELS):
        cells.append(
            f"{name} ({one[f'bin{k}_share']:.1%} of tile): RMSE "
            f"{one[f'{tag}bin{k}_rmse_um']:.1f} um, median sigma {one[f'{tag}bin{k}_sigma_um']:.1f}"
            f", holes {one[f'bin{k}_holes']:.2%}"
        )
    print(f"by green albedo ({label}): " + "; ".join(cells))


def _options(threads: int, denoise: str) -> ProcessOptions:
    """The pipeline's options with ``--height-denoise`` (default, off, or µm)."""
    from processing.reconstruct.tile_pipeline import ProcessOptions

    if denoise == "default":
        return ProcessOptions(threads=threads)
    if denoise == "off":
        return ProcessOptions(threads=threads, height_denoise_above_um=None)
    try:
        return ProcessOptions(threads=threads, height_denoise_above_um=float(denoise))
    except ValueError:
        raise SystemExit(
            f"--height-denoise: expected default, off or a number >= 0, not {denoise!r}"
        ) from None


@dataclass(frozen=True)
class CachedTile:
    """A frame cache's scene (truth, rig) and what ``reconstruct_tile`` needs to read it:
    the as-built geometry and sensor constants (no colour calibration)."""

    folder: Path
    scene: dict[str, Any]
    fringes: FringeSet
    polarizer_angles: tuple[float, ...]
    calibration: TileCalibration

    def frame(self, name: str) -> npt.NDArray[np.uint16]:
        """One cached frame, memory-mapped (as archive frames are read)."""
        return cast("npt.NDArray[np.uint16]", np.load(self.folder / f"{name}.npy", mmap_mode="r"))

    def reconstruct(self, options: ProcessOptions) -> TileProducts:
        """``reconstruct_tile`` of the cached tile (its ``TileProducts``)."""
        from processing.reconstruct.tile_pipeline import reconstruct_tile

        return reconstruct_tile(
            self.frame,
            tile_id="r00_c00",
            fringes=self.fringes,
            polarizer_angles=self.polarizer_angles,
            stage_mm=(0.0, 0.0),
            calibration=self.calibration,
            options=options,
        )


def cached_tile(folder: Path) -> CachedTile:
    """The cache written by ``_render`` in ``folder``, ready to reconstruct."""
    from processing.reconstruct.geometry import TileGeometry
    from processing.reconstruct.height import FringeSet, SensorParams, fringe_set_from_names
    from processing.reconstruct.tile_pipeline import TileCalibration

    with open(folder / "scene.pkl", "rb") as f:
        scene = pickle.load(f)
    rig = scene["rig"]
    sensor = SensorParams(
        black_level_dn=rig.sensor.black_level_dn,
        saturation_dn=rig.sensor.max_dn,
        gain_e_per_dn=rig.sensor.gain_e_per_dn,
        read_noise_e=rig.sensor.read_noise_e,
    )
    record = _metering(folder)
    fringes = (
        FringeSet((16.0,), (6,))
        if record is None
        else fringe_set_from_names(
            list(record["exposures_s"]), (16.0,), (6,), record["exposures_s"]
        )
    )
    return CachedTile(
        folder=folder,
        scene=scene,
        fringes=fringes,
        # A cache rendered with --with-45 has the 45° gloss frame: it is used.
        polarizer_angles=(0.0, 45.0, 90.0)
        if (folder / "gloss_pol45.npy").is_file()
        else (0.0, 90.0),
        calibration=TileCalibration(TileGeometry.from_rig(rig), sensor, None, "as-built rig"),
    )


def gloss_figures(products: TileProducts, scene: dict[str, Any]) -> dict[str, float]:
    """Pearson r of the gloss before infill against the true specular peak and against
    ρ_s, on the unmasked, measured pixels, and their share of the tile. Where the true
    peak is uniform there (``--painting flat``) r is undefined, and the residual gradient
    after correction is given instead."""
    from processing.reconstruct.evaluation import (
        pearson,
        residual_gradient,
        specular_peak_truth,
        truth_on_grid,
    )

    truth, rig = scene["truth"], scene["rig"]
    g = products.height.grid
    rho = truth_on_grid(truth, g, "specular", footprint_mm=rig.cam_gloss.footprint_mm())
    peak = specular_peak_truth(truth, rig, g)
    # Unmasked = outside the normal and shadow masks, and measured (lobe on the panel).
    use = ~(products.mask_normal | products.mask_shadow) & products.height.valid
    use &= np.isfinite(products.gloss_uninfilled)
    uniform = not use.any() or bool(np.ptp(peak[use]) == 0.0)
    return {
        "pearson_r": pearson(products.gloss_uninfilled, peak, use),
        "pearson_r_ggx": pearson(products.gloss_uninfilled, rho, use),
        "gloss_used": float(use.mean()),
        "gloss_truth_uniform": float(uniform),
        "gloss_residual_gradient": (
            residual_gradient(products.gloss_uninfilled, use, g) if uniform else float("nan")
        ),
    }


def _reconstruct(
    cache: str, evaluate: bool, threads: int, denoise: str = "default"
) -> dict[str, float]:
    from processing.reconstruct.evaluation import (
        height_truth_on_grid,
        seen_height_truth,
        truth_on_grid,
    )
    from processing.reconstruct.tile_pipeline import ProcessOptions, denoised_height

    tile = cached_tile(Path(cache))
    scene = tile.scene
    rig = scene["rig"]
    rss = _PeakRss()
    t = time.perf_counter()
    cpu = time.process_time()
    products = tile.reconstruct(_options(threads, denoise))
    out = {
        "seconds": time.perf_counter() - t,
        "cpu_s": time.process_time() - cpu,  # every thread of this process
        "peak_gib": rss.stop() / 2**30,
    }
    if evaluate:
        h = products.height
        g = h.grid
        truth = scene["truth"]
        point = height_truth_on_grid(truth, rig, g)
        seen = seen_height_truth(truth, rig, g)
        dark = truth_on_grid(truth, g, "albedo", footprint_mm=0.0)[..., 1] < 0.01
        gy, gx = np.gradient(point, g.pixel_mm * 1000.0)
        steep = np.hypot(gx, gy) >= 0.2
        out.update(_height_figures(h, point, seen, dark, steep, ""))
        green = truth_on_grid(truth, g, "albedo", footprint_mm=0.0)[..., 1]
        out.update(_albedo_bins(h, point, green, ""))
        out.update(
            dark_fraction=float((dark & h.valid).sum() / h.valid.sum()),
            steep_fraction=float((steep & h.valid).sum() / h.valid.sum()),
            floor_um=float(np.sqrt(np.nanmean((seen - point)[h.valid] ** 2))),
        )
        if denoise == "off":  # what the denoise would give, same height map
            for above in (0.0, 10.0):
                smoothing_px = ProcessOptions().phase_smoothing_full_px * rig.preset.scale
                hd = denoised_height(h, above, smoothing_px)
                out.update(_height_figures(hd, point, seen, dark, steep, f"denoise{above:g}_"))
                out.update(_albedo_bins(hd, point, green, f"denoise{above:g}_"))
        out.update(
            holes=float(1.0 - h.valid.mean()),
            mask_normal=float(products.mask_normal.mean()),
            mask_shadow=float(products.mask_shadow.mean()),
            mask_both=float((products.mask_normal & products.mask_shadow).mean()),
        )
        out.update(gloss_figures(products, scene))
        out["grid"] = float(g.rows * g.cols)
    return out


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> None:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="full", choices=["full", "eighth", "sixteenth"])
    ap.add_argument("--painting", default="sunflowers")
    ap.add_argument("--noise-free", action="store_true", help="render without sensor noise")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/paintscan-bench-reconstruct"))
    ap.add_argument("--threads", type=int, default=2, help="threads of the 1-worker run")
    ap.add_argument(
        "--height-denoise",
        default="default",
        help="ProcessOptions.height_denoise_above_um: default, off, or a threshold in um",
    )
    ap.add_argument(
        "--exposure",
        default="metered",
        choices=["metered", "fixed"],
        help="fringe exposure: metered + bracket (as paintscan simulate) or the fixed 0.04 s",
    )
    ap.add_argument("--no-throughput", action="store_true", help="skip the 2-worker run")
    ap.add_argument(
        "--with-45",
        action="store_true",
        help="render and use a 45 deg gloss frame too (polariser angles 0/45/90)",
    )
    args = ap.parse_args()
    den = args.height_denoise
    _options(1, den)  # a bad value stops here, before the render
    tag = ("_noise_free" if args.noise_free else "") + ("_pol45" if args.with_45 else "")
    # The fixed mode keeps the caches of before metering (same frames, same bytes).
    mode = "" if args.exposure == "fixed" else "_metered"
    cache = args.cache / f"{args.preset}_{args.painting}{tag}{mode}"
    angles = (0.0, 45.0, 90.0) if args.with_45 else (0.0, 90.0)
    _render(
        cache, args.preset, args.painting, not args.noise_free, args.exposure == "metered", angles
    )
    _print_metering(cache)
    ctx = mp.get_context("spawn")
    print(f"load average before: {_load()}")
    tree = _PeakRss(tree=True)
    with ctx.Pool(1) as pool:
        one = pool.apply(_reconstruct, (str(cache), True, args.threads, den))
    tree_one = tree.stop()
    print(
        f"1 worker ({args.threads} threads): {one['seconds']:.1f} s per tile, "
        f"{one['cpu_s']:.1f} CPU s, peak RSS {one['peak_gib']:.2f} GiB "
        f"(process tree {tree_one / 2**30:.2f} GiB); target <= 60 s, <= 8 GiB; the paper "
        f"{PAPER_SECONDS_PER_TILE:.0f} s, ratio {one['seconds'] / PAPER_SECONDS_PER_TILE:.3f}"
    )
    print(f"load average after the 1-worker run: {_load()}")
    if not args.no_throughput:
        _throughput(ctx, cache, one, den)
    _print_figures(one, den)


def _print_metering(cache: Path) -> None:
    rec = _metering(cache)
    if rec is None:
        print("fixed 0.04 s fringe exposure (cache rendered before metering: no record)")
        return
    exp = rec["exposures_s"]
    fringe = [v for k, v in exp.items() if "_fringe_" in k]
    print(
        f"{rec['exposure']} exposure: {rec['metering']}; {len(exp)} frames, "
        f"{len(fringe)} fringe frames, {sum(exp.values()):.2f} s of exposure per tile, "
        f"capture {rec['capture_s']:.1f} s per tile (SIMULATED clock: move + exposures + readouts)"
    )


def _throughput(ctx: Any, cache: Path, one: dict[str, float], den: str) -> None:
    tree = _PeakRss(tree=True)
    t = time.perf_counter()
    with ctx.Pool(2) as pool:
        runs = pool.starmap(_reconstruct, [(str(cache), False, 1, den)] * 2)
    wall = time.perf_counter() - t
    tree_two = tree.stop()
    thr1 = 60.0 / one["seconds"]
    thr2 = 2 * 60.0 / wall
    print(
        f"2 workers (1 thread each): 2 tiles in {wall:.1f} s wall (each {runs[0]['seconds']:.1f}, "
        f"{runs[1]['seconds']:.1f} s; CPU {runs[0]['cpu_s']:.1f}, {runs[1]['cpu_s']:.1f} s; "
        f"peaks {runs[0]['peak_gib']:.2f}, {runs[1]['peak_gib']:.2f} GiB, "
        f"process tree {tree_two / 2**30:.2f} GiB)"
    )
    print(
        f"throughput: {thr1:.2f} tiles/min (1 worker), {thr2:.2f} tiles/min (2 workers), "
        f"ratio {thr2 / thr1:.2f}; load average after: {_load()}"
    )


def _print_figures(one: dict[str, float], den: str) -> None:
    above = _options(1, den).height_denoise_above_um
    label = "denoise off" if above is None else f"denoise above {above:g} um"
    _print_height(one, "", label)
    _print_bins(one, "", label)
    print(
        f"holes {one['holes']:.2%}; measurand floor (seen vs point truth) {one['floor_um']:.1f} um"
    )
    if above is None:
        for a in (0.0, 10.0):
            _print_height(one, f"denoise{a:g}_", f"denoise above {a:g} um")
            _print_bins(one, f"denoise{a:g}_", f"denoise above {a:g} um")
    if one["gloss_truth_uniform"]:  # r is undefined: the ramp left by the correction is the figure
        print(
            f"gloss: the true specular peak is uniform here, so r is undefined; residual "
            f"gradient after correction {one['gloss_residual_gradient']:.3%} of the mean on the "
            f"{one['gloss_used']:.1%} of the tile unmasked and measured (target <= 1 %)"
        )
    print(
        f"gloss Pearson r {one['pearson_r']:.3f} against the true specular peak "
        f"(rho_s x panel lobe share), {one['pearson_r_ggx']:.3f} against the GGX weight rho_s; "
        f"on the {one['gloss_used']:.1%} of the tile unmasked and measured (target r >= 0.98)"
    )
    print(
        f"masks: normal "
        f"{one['mask_normal']:.1%}, shadow {one['mask_shadow']:.1%}, both {one['mask_both']:.2%} "
        f"(paper, Sunflowers: 13.3 %, 0.4 %, 0.35 %)"
    )


if __name__ == "__main__":
    main()
