"""Make a print package from stitched whole-painting maps.

The package folder holds::

    manifest.json            units, resolutions, checksums, what was used
    color.tif                printer color space (ICC embedded), print resolution
    height.tif               uint16 height, scale in the description and manifest
    gloss_print_value.tif    uint8 gloss print values 0-100
    gloss_layers.tif         1 full-coverage high-gloss page + N dithered 1-bit pages
    slices/voxels.tif        optional voxel slice stack (BigTIFF, one page per layer)
    slices/png/              optional GCVF-style palette PNG slices

Every map is made strip by strip from region reads of the stitched maps, and
the per-pixel data the multi-page files need is kept in memory maps inside the
package's work folder, so memory stays bounded whatever the painting's size.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tifffile
from numpy.typing import NDArray

from processing.export.color_transform import (
    ColorConversion,
    color_conversion,
    linear_to_srgb8,
    naive_cmyk,
)
from processing.export.errors import ExportError
from processing.export.gloss_mapping import ClippingReport, GlossRange, gloss_to_print_value
from processing.export.halftone import (
    blue_noise_mask,
    dither_coverage,
    gloss_layer_offsets,
    matte_coverage,
)
from processing.export.printer_profile import PrinterProfile, fit_glossmeter
from processing.export.resample import ResampleGrid, resample_strips
from processing.export.tiled_writer import TILE, write_tiled_page, write_tiled_tiff
from processing.export.voxel_slices import (
    SliceSource,
    color_materials,
    top_layer_index,
    write_slice_pngs,
    write_slice_stack_tiff,
)
from processing.stitched_maps import StitchedMaps, open_stitched_maps

HEIGHT_LEVELS = 65535


@dataclass(frozen=True)
class ExportOptions:
    """Choices of one export run.

    Attributes
    ----------
    gloss_low_percentile, gloss_high_percentile
        Percentiles of the measured gloss mapped to the printable extremes; 0 and
        100 are the paper's min-max scaling.
    voxel_slices
        Write the voxel slice stack as BigTIFF.
    png_slices
        Write GCVF-style PNG slices as well.
    icc_override
        Printer ICC profile to use instead of the profile's ``color_icc``.
    """

    gloss_low_percentile: float = 0.0
    gloss_high_percentile: float = 100.0
    voxel_slices: bool = False
    png_slices: bool = False
    icc_override: Path | None = None


@dataclass(frozen=True)
class ExportResult:
    """What export wrote and what it found."""

    folder: Path
    files: dict[str, Path]
    out_shape: tuple[int, int]
    n_layers: int
    clipping: ClippingReport
    height_clipped_fraction: float
    manifest: dict[str, Any]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _row_reader(arr: Any) -> Callable[[int, int], NDArray[Any]]:
    def read(r0: int, r1: int) -> NDArray[Any]:
        return np.asarray(arr[r0:r1])

    return read


def streamed_gloss_range(
    maps: StitchedMaps, *, low_percentile: float, high_percentile: float, bins: int = 65536
) -> GlossRange:
    """Percentile range of the whole gloss map, read strip by strip.

    Two passes: the finite min and max, then a histogram of ``bins`` bins over
    that range; percentiles are exact to one bin width.
    """
    rows = maps.shape[0]
    lo, hi = np.inf, -np.inf
    for r0 in range(0, rows, 1024):
        g = np.asarray(maps.gloss[r0 : r0 + 1024], dtype=np.float64)
        g = g[np.isfinite(g)]
        if g.size:
            lo, hi = min(lo, float(g.min())), max(hi, float(g.max()))
    if not np.isfinite(lo):
        raise ExportError(f"{maps.path}: the gloss map has no finite values")
    if hi <= lo:
        return GlossRange(low=lo, high=lo + 1.0)
    if low_percentile == 0.0 and high_percentile == 100.0:
        return GlossRange(low=lo, high=hi)
    counts = np.zeros(bins, dtype=np.int64)
    for r0 in range(0, rows, 1024):
        g = np.asarray(maps.gloss[r0 : r0 + 1024], dtype=np.float64)
        g = g[np.isfinite(g)]
        counts += np.histogram(g, bins=bins, range=(lo, hi))[0]
    cdf = np.cumsum(counts) / counts.sum()
    edges = np.linspace(lo, hi, bins + 1)
    low = float(edges[int(np.searchsorted(cdf, low_percentile / 100.0))])
    high_index = min(bins, int(np.searchsorted(cdf, high_percentile / 100.0)) + 1)
    high = float(edges[high_index])
    return GlossRange(low=low, high=max(high, low + 1e-12))


def _strips_to_memmap(
    strips: Iterator[tuple[int, NDArray[Any]]], memmap: NDArray[Any], transform: Callable[..., Any]
) -> Iterator[NDArray[Any]]:
    for r0, strip in strips:
        out = transform(strip)
        memmap[r0 : r0 + out.shape[0]] = out
        yield out


def make_print_package(
    stitched: Path, profile: PrinterProfile, out: Path, *, options: ExportOptions | None = None
) -> ExportResult:
    """Turn stitched maps into a print package for ``profile``.

    Parameters
    ----------
    stitched
        Folder of whole-painting maps (see :mod:`processing.stitched_maps`).
    profile
        The printer profile.
    out
        Package folder to create; it must not exist or be empty.
    options
        Export choices; defaults follow the paper.
    """
    opts = options or ExportOptions()
    maps = open_stitched_maps(stitched)
    if out.exists() and any(out.iterdir()):
        raise ExportError(f"{out}: output folder exists and is not empty")
    out.mkdir(parents=True, exist_ok=True)
    work = out / ".work"
    work.mkdir()
    grid = ResampleGrid(maps.shape, maps.pixel_mm, profile.pixel_mm)
    rows, cols = grid.out_shape
    conversion = color_conversion(
        opts.icc_override or (Path(profile.color_icc) if profile.color_icc else None)
    )
    files: dict[str, Path] = {}

    # Color: print space for the printer, sRGB kept on disk for the voxel inks.
    srgb_mm = np.lib.format.open_memmap(
        work / "srgb.npy", mode="w+", dtype=np.uint8, shape=(rows, cols, 3)
    )
    color_strips = resample_strips(
        lambda r0, r1: np.asarray(maps.color_linear[r0:r1], dtype=np.float32) / 65535.0,
        grid,
        strip_rows=TILE,
    )
    files["color"] = out / "color.tif"
    write_tiled_tiff(
        files["color"],
        (conversion.apply(s) for s in _strips_to_memmap(color_strips, srgb_mm, linear_to_srgb8)),
        shape=(rows, cols, conversion.channels),
        dtype=np.uint8,
        pixel_mm=profile.pixel_mm,
        description=f"paintscan color; {conversion.description}",
        photometric={"CMYK": "separated", "RGB": "rgb", "LAB": "cielab"}[conversion.mode],
        iccprofile=conversion.icc_bytes,
    )

    # Height: uint16 with a fixed scale; the top-layer index is kept for the slices.
    scale_um = profile.max_height_mm * 1000.0 / HEIGHT_LEVELS
    top_mm = np.lib.format.open_memmap(
        work / "top.npy", mode="w+", dtype=np.uint16, shape=(rows, cols)
    )
    clipped = 0

    def height_counts(strip: NDArray[np.float32]) -> NDArray[np.uint16]:
        nonlocal clipped
        h = np.nan_to_num(strip, nan=0.0)
        clipped += int(np.count_nonzero(h > profile.max_height_mm * 1000.0))
        return np.asarray(
            np.round(np.clip(h, 0.0, profile.max_height_mm * 1000.0) / scale_um), dtype=np.uint16
        )

    def height_pages() -> Iterator[NDArray[np.uint16]]:
        for r0, strip in resample_strips(_row_reader(maps.height_um), grid, strip_rows=TILE):
            counts = height_counts(strip)
            top_mm[r0 : r0 + counts.shape[0]] = top_layer_index(
                counts.astype(np.float64) * scale_um, layer_um=profile.layer_thickness_um
            )
            yield counts

    files["height"] = out / "height.tif"
    write_tiled_tiff(
        files["height"],
        height_pages(),
        shape=(rows, cols),
        dtype=np.uint16,
        pixel_mm=profile.pixel_mm,
        description=f"paintscan height; height_um = value * {scale_um!r}",
        photometric="minisblack",
    )

    # Gloss: print values, then the gloss layers as 1-bit pages.
    reference = streamed_gloss_range(
        maps, low_percentile=opts.gloss_low_percentile, high_percentile=opts.gloss_high_percentile
    )
    fit = fit_glossmeter(profile.glossmeter)
    pv_mm = np.lib.format.open_memmap(
        work / "pv.npy", mode="w+", dtype=np.uint8, shape=(rows, cols)
    )
    stats = {"below": 0, "above": 0, "n": 0, "min": np.inf, "max": -np.inf}

    def gloss_pages() -> Iterator[NDArray[np.uint8]]:
        def read(r0: int, r1: int) -> NDArray[np.float32]:
            g = np.asarray(maps.gloss[r0:r1], dtype=np.float32)
            return np.where(np.isfinite(g), g, np.float32(reference.low))

        for r0, strip in resample_strips(read, grid, strip_rows=TILE):
            pv, rep = gloss_to_print_value(
                strip, reference=reference, fit=fit, printable=profile.printable_gloss
            )
            n = strip.size
            stats["below"] += rep.fraction_below * n
            stats["above"] += rep.fraction_above * n
            stats["n"] += n
            stats["min"] = min(stats["min"], rep.measured_min)
            stats["max"] = max(stats["max"], rep.measured_max)
            q = np.asarray(np.round(pv), dtype=np.uint8)
            pv_mm[r0 : r0 + q.shape[0]] = q
            yield q

    files["gloss_print_value"] = out / "gloss_print_value.tif"
    write_tiled_tiff(
        files["gloss_print_value"],
        gloss_pages(),
        shape=(rows, cols),
        dtype=np.uint8,
        pixel_mm=profile.pixel_mm,
        description="paintscan gloss print value 0-100 (100 = highest gloss)",
        photometric="minisblack",
    )
    clipping = ClippingReport(
        measured_min=float(stats["min"]),
        measured_max=float(stats["max"]),
        mapped_low=reference.low,
        mapped_high=reference.high,
        fraction_below=float(stats["below"]) / max(int(stats["n"]), 1),
        fraction_above=float(stats["above"]) / max(int(stats["n"]), 1),
        printable_min_gu=profile.printable_gloss.min_gu,
        printable_max_gu=profile.printable_gloss.max_gu,
    )

    mask = blue_noise_mask(64)
    offsets = gloss_layer_offsets(profile.gloss_layers, mask.shape[0])
    files["gloss_layers"] = out / "gloss_layers.tif"
    with tifffile.TiffWriter(files["gloss_layers"], bigtiff=True) as tif:
        write_tiled_page(
            tif,
            (np.ones((min(TILE, rows - r0), cols), dtype=bool) for r0 in range(0, rows, TILE)),
            shape=(rows, cols),
            dtype=bool,
            pixel_mm=profile.pixel_mm,
            description="paintscan gloss layer 0: full-coverage high-gloss clear layer",
            photometric="minisblack",
        )
        for k, offset in enumerate(offsets, start=1):
            strips = (
                dither_coverage(
                    matte_coverage(pv_mm[r0 : r0 + TILE]), mask=mask, row0=r0, offset=offset
                )
                for r0 in range(0, rows, TILE)
            )
            write_tiled_page(
                tif,
                strips,
                shape=(rows, cols),
                dtype=bool,
                pixel_mm=profile.pixel_mm,
                description=f"paintscan gloss layer {k}: dithered clear ink, dots where matte",
                photometric="minisblack",
            )

    n_layers = int(top_mm.max()) + 1 if rows and cols else 0
    if opts.voxel_slices or opts.png_slices:
        color_mm = np.lib.format.open_memmap(
            work / "color_mat.npy", mode="w+", dtype=np.uint8, shape=(rows, cols)
        )
        for r0 in range(0, rows, TILE):
            srgb = np.asarray(srgb_mm[r0 : r0 + TILE])
            cmyk = (
                conversion.apply(srgb).astype(np.float32) / 255.0
                if conversion.mode == "CMYK"
                else naive_cmyk(srgb)
            )
            color_mm[r0 : r0 + TILE] = color_materials(cmyk, mask=mask, row0=r0, col0=0)
        source = SliceSource(top=top_mm, color=color_mm, n_layers=n_layers)
        (out / "slices").mkdir()
        if opts.voxel_slices:
            files["voxels"] = out / "slices" / "voxels.tif"
            write_slice_stack_tiff(
                files["voxels"],
                source,
                pixel_mm=profile.pixel_mm,
                layer_um=profile.layer_thickness_um,
            )
        if opts.png_slices:
            for i, p in enumerate(
                write_slice_pngs(out / "slices" / "png", source, pixel_mm=profile.pixel_mm)
            ):
                files[f"png_slice_{i:05d}"] = p
    shutil.rmtree(work)

    manifest = _manifest(
        maps=maps,
        profile=profile,
        files=files,
        out=out,
        shape=(rows, cols),
        n_layers=n_layers,
        clipping=clipping,
        conversion=conversion,
        fit=asdict(fit),
        height_scale_um=scale_um,
        height_clipped=clipped / max(rows * cols, 1),
        options=opts,
    )
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return ExportResult(
        folder=out,
        files=files,
        out_shape=(rows, cols),
        n_layers=n_layers,
        clipping=clipping,
        height_clipped_fraction=clipped / max(rows * cols, 1),
        manifest=manifest,
    )


def _manifest(
    *,
    maps: StitchedMaps,
    profile: PrinterProfile,
    files: dict[str, Path],
    out: Path,
    shape: tuple[int, int],
    n_layers: int,
    clipping: ClippingReport,
    conversion: ColorConversion,
    fit: dict[str, float],
    height_scale_um: float,
    height_clipped: float,
    options: ExportOptions,
) -> dict[str, Any]:
    from importlib.metadata import version

    return {
        "format": "paintscan-print-package",
        "version": 1,
        "software": {"paintscan": version("paintscan")},
        "painting": maps.painting,
        "source": {
            "stitched": str(maps.path),
            "pixel_mm": maps.pixel_mm,
            "shape": list(maps.shape),
        },
        "printer_profile": profile.model_dump(),
        "resolution": {
            "dpi": profile.resolution_dpi,
            "pixel_mm": profile.pixel_mm,
            "shape": list(shape),
        },
        "size_mm": [shape[0] * profile.pixel_mm, shape[1] * profile.pixel_mm],
        "color": {"space": conversion.mode, "conversion": conversion.description},
        "height": {
            "unit": "um",
            "scale_um_per_count": height_scale_um,
            "max_height_mm": profile.max_height_mm,
            "fraction_clipped_at_max": height_clipped,
        },
        "gloss": {
            "glossmeter_fit": fit,
            "clipping": asdict(clipping),
            "summary": clipping.describe(),
            "layers": 1 + profile.gloss_layers,
        },
        "slices": {
            "layer_thickness_um": profile.layer_thickness_um,
            "layers": n_layers,
            "voxel_stack": options.voxel_slices,
            "png": options.png_slices,
        },
        "files": {
            key: {"path": str(p.relative_to(out)), "sha256": _sha256(p), "bytes": p.stat().st_size}
            for key, p in files.items()
        },
    }
