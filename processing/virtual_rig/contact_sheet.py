"""A contact sheet: one tile's frames and the painting's truth maps in one PNG, for people."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from processing.virtual_rig.painting import PaintingTruth
from processing.virtual_rig.routine import FrameSpec

#: Frames shown when the routine has more than fit: first steps, colour, gloss.
MAX_FRAMES = 16


def _pick(
    frames: Sequence[tuple[FrameSpec, npt.NDArray[np.uint16]]],
) -> list[tuple[FrameSpec, npt.NDArray[np.uint16]]]:
    if len(frames) <= MAX_FRAMES:
        return list(frames)
    keep = [
        (s, f) for s, f in frames if s.kind != "fringe" or (s.step in (0, 1) and s.camera == "left")
    ]
    return keep[:MAX_FRAMES]


def _display(frame: npt.NDArray[np.uint16], black_dn: float) -> npt.NDArray[np.float64]:
    """Raw DN → display: black level removed, 99.5th percentile to white, gamma 1/2.2."""
    x = np.clip(frame.astype(np.float64) - black_dn, 0.0, None)
    top = float(np.percentile(x, 99.5)) or 1.0
    return np.asarray(np.clip(x / top, 0.0, 1.0) ** (1 / 2.2))


def contact_sheet(
    frames: Sequence[tuple[FrameSpec, npt.NDArray[np.uint16]]],
    truth_maps: PaintingTruth | Mapping[str, npt.NDArray[np.floating]],
    path: str | Path,
    *,
    black_level_dn: float,
    title: str = "paintscan virtual rig (SIMULATED)",
) -> Path:
    """Write a PNG with thumbnails of ``frames`` and of the truth maps.

    Each frame is shown with its black level removed, scaled so its 99.5th
    percentile is white, gamma 1/2.2, and labelled with its name, exposure and
    polariser angle; fringe frames are grey. The gloss frames share one scale
    (that of the brightest) so that the 90° frame shows as darker.
    ``truth_maps`` is a PaintingTruth or a mapping name → (H, W) or (H, W, 3) array.
    ``black_level_dn`` is the rendering sensor's (``rig.sensor.black_level_dn``).

    Returns the path written.
    """
    picked = _pick(frames)
    if isinstance(truth_maps, PaintingTruth):
        maps: dict[str, npt.NDArray[np.floating]] = {
            "truth albedo (sRGB view)": truth_maps.albedo,
            "truth height (µm)": truth_maps.height_um,
            "truth specular ρs": truth_maps.specular,
            "truth roughness α": truth_maps.roughness,
        }
    else:
        maps = dict(truth_maps)
    n = len(picked) + len(maps)
    cols = 4
    rows = max(1, -(-n // cols))
    # A bare Figure on the Agg canvas: no pyplot state, no global backend switch.
    fig = Figure(figsize=(4.2 * cols, 3.2 * rows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    gloss = [f for s, f in picked if s.kind == "gloss"]
    gloss_top = max(
        (float(np.percentile(f.astype(np.float64) - black_level_dn, 99.5)) for f in gloss),
        default=1.0,
    )
    for ax, (spec, frame) in zip(axes.flat, picked, strict=False):
        if spec.kind == "gloss":
            img = np.clip(
                (frame.astype(np.float64) - black_level_dn) / max(gloss_top, 1.0), 0, 1
            ) ** (1 / 2.2)
        else:
            img = _display(frame, black_level_dn)
        ax.imshow(img, cmap="gray" if img.ndim == 2 else None, vmin=0, vmax=1)
        label = f"{spec.name}\n{spec.exposure_s:g} s"
        if spec.polarizer_deg is not None:
            label += f", polariser {spec.polarizer_deg:g}°"
        ax.set_title(label, fontsize=8)
    for ax, (name, arr) in zip(axes.flat[len(picked) :], maps.items(), strict=False):
        a = np.asarray(arr, dtype=np.float64)
        if a.ndim == 3:
            srgb = np.where(
                a <= 0.0031308, 12.92 * a, 1.055 * np.clip(a, 0, None) ** (1 / 2.4) - 0.055
            )
            ax.imshow(np.clip(srgb, 0, 1))
        else:
            im = ax.imshow(a, cmap="viridis")
            fig.colorbar(im, ax=ax, fraction=0.046)
        ax.set_title(name, fontsize=8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    return out
