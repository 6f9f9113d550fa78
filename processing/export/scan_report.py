"""The HTML report of a scan: maps, masks and their coverage, consistency, light dose.

The report is one ``report.html`` with its figures as PNG files beside it in
``report_files/``, so it opens from disk in any browser and nothing is fetched
from the network.
"""

from __future__ import annotations

import html
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray
from PIL import Image

from processing.export.color_transform import linear_to_srgb8
from processing.export.errors import ExportError
from processing.stitched_maps import StitchedMaps, open_stitched_maps, read_decimated


@dataclass(frozen=True)
class RotationRow:
    """Mean and standard deviation of one pair of rotated scans' gloss difference, % of range."""

    pair: str
    mean_pct: float
    std_pct: float


@dataclass(frozen=True)
class LightDose:
    """Light the painting received during the scan.

    Attributes
    ----------
    lux_hours
        Illuminance dose per area, lux·h (maximum over the painting).
    led_on_s, projector_on_s
        Total on-times from the firmware's events, seconds.
    """

    lux_hours: float
    led_on_s: float
    projector_on_s: float


def read_light_dose(archive: Path) -> LightDose:
    """The light dose the edge recorded in ``archive/logs/dose.json``.

    Raises
    ------
    ExportError
        When the file is missing or lacks the dose fields; the message names it.
    """
    path = archive / "logs" / "dose.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return LightDose(
            lux_hours=float(data["max_lux_h"]),
            led_on_s=float(data["on_s"]["LED"]),
            projector_on_s=float(data["on_s"]["PROJ"]),
        )
    except FileNotFoundError as exc:
        raise ExportError(f"{path}: missing (the archive has no recorded light dose)") from exc
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ExportError(f"{path}: unreadable light dose ({exc})") from exc


@dataclass(frozen=True)
class ReportExtras:
    """Sections that come from other stages; absent ones are left out of the report."""

    title: str = ""
    rotation: list[RotationRow] = field(default_factory=list)
    dose: LightDose | None = None
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class MaskCoverage:
    """Fractions of the covered painting area under each mask."""

    normal: float
    shadow: float
    both: float
    holes: float


def _reduced(arr: Any, shape: tuple[int, int], max_side: int) -> NDArray[Any]:
    return read_decimated(arr, max(1, int(np.ceil(max(shape) / max_side))))


def mask_coverage(maps: StitchedMaps) -> MaskCoverage:
    """Mask coverage over the area covered by tiles, read strip by strip."""
    counts = np.zeros(4, dtype=np.int64)
    total = 0
    for r0 in range(0, maps.shape[0], 1024):
        cov = np.asarray(maps.coverage[r0 : r0 + 1024]) > 0
        nm = (np.asarray(maps.mask_normal[r0 : r0 + 1024]) > 0) & cov
        sm = (np.asarray(maps.mask_shadow[r0 : r0 + 1024]) > 0) & cov
        counts += [nm.sum(), sm.sum(), (nm & sm).sum(), (~cov).sum()]
        total += cov.size
    covered = max(total - int(counts[3]), 1)
    return MaskCoverage(
        normal=counts[0] / covered,
        shadow=counts[1] / covered,
        both=counts[2] / covered,
        holes=counts[3] / max(total, 1),
    )


def _save_map_figure(
    data: NDArray[Any], path: Path, *, title: str, cmap: str, label: str, pixel_mm: float
) -> None:
    h, w = data.shape[:2]
    fig, ax = plt.subplots(figsize=(6.4, 6.4 * h / max(w, 1) + 0.8), dpi=100)
    extent = (0.0, w * pixel_mm, h * pixel_mm, 0.0)
    shown = ax.imshow(data, cmap=cmap if data.ndim == 2 else None, extent=extent)
    ax.set_title(title)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    if data.ndim == 2:
        fig.colorbar(shown, ax=ax, label=label, shrink=0.8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_scan_report(
    stitched: Path,
    out: Path,
    *,
    package: Path | None = None,
    preview: Path | None = None,
    extras: ReportExtras | None = None,
    max_side: int = 900,
) -> Path:
    """Write ``out/report.html`` and its figures; return the HTML path.

    Parameters
    ----------
    stitched
        Stitched maps folder.
    out
        Folder for the report.
    package
        Print package folder, for the gloss mapping and file list.
    preview
        Animated preview image to show (copied next to the report).
    extras
        Rotation consistency, light dose and notes, when known.
    """
    info = extras or ReportExtras()
    maps = open_stitched_maps(stitched)
    files = out / "report_files"
    files.mkdir(parents=True, exist_ok=True)
    step_mm = maps.pixel_mm * max(1, int(np.ceil(max(maps.shape) / max_side)))
    figures: list[tuple[str, str]] = []

    color = linear_to_srgb8(_reduced(maps.color_linear, maps.shape, max_side) / 65535.0)
    Image.fromarray(color, mode="RGB").save(files / "color.png")
    figures.append(("color.png", "Color (sRGB rendering of the linear color map)"))
    height = _reduced(maps.height_um, maps.shape, max_side).astype(np.float32)
    _save_map_figure(
        height, files / "height.png", title="Height", cmap="viridis", label="µm", pixel_mm=step_mm
    )
    figures.append(("height.png", "Height map"))
    gloss = _reduced(maps.gloss, maps.shape, max_side).astype(np.float32)
    _save_map_figure(
        gloss,
        files / "gloss.png",
        title="Corrected gloss",
        cmap="magma",
        label="relative",
        pixel_mm=step_mm,
    )
    figures.append(("gloss.png", "Corrected gloss map"))
    masks = np.zeros((*height.shape, 3), dtype=np.uint8)
    masks[..., 1] = (_reduced(maps.mask_normal, maps.shape, max_side) > 0) * 200
    masks[..., 0] = (_reduced(maps.mask_shadow, maps.shape, max_side) > 0) * 230
    masks[..., 2] = (_reduced(maps.coverage, maps.shape, max_side) == 0) * 255
    Image.fromarray(masks, mode="RGB").save(files / "masks.png")
    figures.append(("masks.png", "Masks: normal (green), shadow (red), holes (blue)"))
    coverage = mask_coverage(maps)

    fig, ax = plt.subplots(figsize=(6.4, 3.2), dpi=100)
    finite = gloss[np.isfinite(gloss)]
    ax.hist(finite, bins=100, color="#884")
    ax.set_xlabel("corrected gloss")
    ax.set_ylabel("pixels")
    ax.set_title("Gloss histogram")
    fig.tight_layout()
    fig.savefig(files / "gloss_histogram.png")
    plt.close(fig)
    figures.append(("gloss_histogram.png", "Distribution of corrected gloss"))

    manifest: dict[str, Any] = {}
    if package is not None:
        manifest = json.loads((package / "manifest.json").read_text(encoding="utf-8"))
    preview_name = None
    if preview is not None:
        preview_name = "preview.png"
        (files / preview_name).write_bytes(preview.read_bytes())

    parts = [_html_head(info.title or f"paintscan report: {maps.painting}")]
    parts.append(f"<h1>{html.escape(info.title or maps.painting or 'Scan report')}</h1>")
    h_mm, w_mm = maps.shape[0] * maps.pixel_mm, maps.shape[1] * maps.pixel_mm
    name = html.escape(maps.painting)
    px_um = maps.pixel_mm * 1000
    parts.append(
        f"<table><tr><th>painting</th><td>{name}</td></tr>"
        f"<tr><th>size</th><td>{w_mm:.1f} × {h_mm:.1f} mm</td></tr>"
        f"<tr><th>map resolution</th><td>{px_um:g} µm ({maps.shape[1]} × {maps.shape[0]} px)"
        "</td></tr></table>"
    )
    parts.append("<h2>Maps</h2>")
    for name, caption in figures:
        parts.append(
            f'<figure><img src="report_files/{name}" alt="{html.escape(caption)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    parts.append("<h2>Masks</h2><table>")
    parts.append(f"<tr><th>normal mask</th><td>{100 * coverage.normal:.2f} %</td></tr>")
    parts.append(f"<tr><th>shadow mask</th><td>{100 * coverage.shadow:.2f} %</td></tr>")
    parts.append(f"<tr><th>both</th><td>{100 * coverage.both:.2f} %</td></tr>")
    parts.append(f"<tr><th>holes (no tile)</th><td>{100 * coverage.holes:.2f} %</td></tr></table>")
    if info.rotation:
        parts.append(
            "<h2>Rotation consistency</h2><table><tr><th>pair</th><th>μ</th><th>σ</th></tr>"
        )
        for row in info.rotation:
            parts.append(
                f"<tr><td>{html.escape(row.pair)}</td><td>{row.mean_pct:.2f} %</td>"
                f"<td>{row.std_pct:.2f} %</td></tr>"
            )
        parts.append("</table>")
    if info.dose is not None:
        parts.append(
            "<h2>Light dose</h2><table>"
            f"<tr><th>illuminance dose</th><td>{info.dose.lux_hours:.3g} lux·h</td></tr>"
            f"<tr><th>LED panel on</th><td>{info.dose.led_on_s:.1f} s</td></tr>"
            f"<tr><th>projector on</th><td>{info.dose.projector_on_s:.1f} s</td></tr></table>"
        )
    if manifest:
        parts.append("<h2>Print package</h2>")
        parts.append(f"<p>{html.escape(manifest['gloss']['summary'])}</p><table>")
        for key, entry in manifest["files"].items():
            if not key.startswith("png_slice_"):
                parts.append(
                    f"<tr><th>{html.escape(key)}</th><td>{html.escape(entry['path'])}</td>"
                    f"<td>{entry['bytes']:,} bytes</td></tr>"
                )
        parts.append("</table>")
    if preview_name:
        parts.append(
            f'<h2>Preview under a moving light</h2><figure><img src="report_files/{preview_name}" '
            'alt="reproduction under a moving light"><figcaption>Rendered from the print package'
            "</figcaption></figure>"
        )
    for note in info.notes:
        parts.append(f"<p class='note'>{html.escape(note)}</p>")
    parts.append("</body></html>")
    report = out / "report.html"
    report.write_text("\n".join(parts), encoding="utf-8")
    return report


def _html_head(title: str) -> str:
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>"
        "body{font-family:sans-serif;max-width:980px;margin:2em auto;color:#222}"
        "img{max-width:100%;border:1px solid #ccc}figure{margin:1em 0}"
        "th{text-align:left;padding-right:1em}td{padding-right:1em}.note{color:#555}"
        "</style></head><body>"
    )
