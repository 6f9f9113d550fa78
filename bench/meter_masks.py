"""Metering on the painting only (``processing.meter_mask``) against the whole frame.

One SIMULATED scan per mode, same run: the edge against the Python twin, the
example config's 430 x 240 mm painting (3 x 3 tiles, so eight tiles see past
its edge) with a uniform albedo (``[simulation] uniform_albedo``: no dark
passages of its own), at the ``sixteenth`` preset. Per mode it prints the tiles
bracketed, the fringe exposure time (the projector's light during exposures),
the projector's on-time (the twin's own record) and the tile time on the
simulator's clock (``paintscan simulate``'s: 4 s move, each exposure, 0.6 s
readout per frame), then the ratios painting / whole frame. It also times the
masks of one full-resolution tile the painting's edge crosses, against the
metering itself (both cameras, same run).

Usage: ``.venv/bin/python bench/meter_masks.py [--albedo 0.5] [--speed 50]``
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from edge.config import load_scan_config
from edge.emulator.twin import TwinDevice
from edge.plan.scan_plan import make_plan
from edge.scan.session import run_scan
from processing.exposure import ExposurePolicy, meter_fringe_exposure
from processing.meter_mask import PaintingRect, meter_masks
from processing.synthetic.simulate_scan import MOVE_TIME_MS, READOUT_MS
from processing.virtual_rig.rig import nominal_rig

CONFIG = """
[rig]
preset = "sixteenth"
[device]
port = "{port}"
time_scale = {speed}
[painting]
name = "bench: uniform SIMULATED painting"
width_mm = 430
height_mm = 240
origin_x_mm = 100
origin_y_mm = 100
[simulation]
painting = "flat"
uniform_albedo = {albedo}
[capture]
{extra}
[output]
folder = "{folder}"
"""


def scan(root: Path, name: str, extra: str, albedo: float, speed: float) -> dict[str, float]:
    """One scan; its tiles' brackets, light and SIMULATED clock time."""
    (root / f"twin_{name}").mkdir()
    with TwinDevice(speed=speed, workdir=root / f"twin_{name}") as twin:
        path = root / f"{name}.toml"
        path.write_text(
            CONFIG.format(
                port=twin.port, speed=speed, albedo=albedo, extra=extra, folder=root / name
            )
        )
        plan = make_plan(load_scan_config(path))
        result = asyncio.run(run_scan(plan, resume=False, install_signals=False))
        lights = twin.lights()
        projector_s = sum(i.duration_us(lights.now_us) for i in lights.of("PROJ")) / 1e6
    if result.outcome != "finished":
        raise SystemExit(f"{name}: scan {result.outcome}: {result.reason}")
    out = {"tiles": 0.0, "bracketed": 0.0, "fringe_s": 0.0, "clock_s": 0.0, "share_min": 1.0}
    for tile in plan.grid.tiles:
        rec = json.loads((root / name / "tiles" / tile.tile_id / "tile.json").read_text())
        fe, frames = rec["capture"]["fringe_exposure"], [f["meta"] for f in rec["frames"]]
        out["tiles"] += 1
        out["bracketed"] += bool(fe["brackets"])
        out["share_min"] = min(out["share_min"], fe["metered_share"])
        out["fringe_s"] += sum(m["exposure_s"] for m in frames if m["kind"] == "fringe")
        exposures = sum(m["exposure_s"] for m in frames)
        out["clock_s"] += (MOVE_TIME_MS + READOUT_MS * len(frames)) / 1000 + exposures
    out["projector_s"] = projector_s
    return out


def mask_cost() -> tuple[float, float]:
    """CPU s of both cameras' masks for a full-resolution tile on a painting's corner, and
    of metering its two colour frames (every 8th row and column, as the edge does)."""
    rig = nominal_rig("full")
    rect = PaintingRect(0.0, 0.0, 400.0, 300.0)
    c = time.process_time()
    masks = meter_masks(rig, (40.0, 20.0), rect)
    mask_s = time.process_time() - c
    cam, s = rig.cam_left, rig.sensor
    rng = np.random.default_rng(0)
    frames = [
        rng.integers(int(s.black_level_dn), s.max_dn // 2, (cam.height, cam.width, 3), np.uint16)
        for _ in range(2)
    ]
    c = time.process_time()
    meter_fringe_exposure(
        frames,
        exposure_s=0.04,
        nominal_fringe_s=0.04,
        black_level_dn=s.black_level_dn,
        max_dn=s.max_dn,
        policy=ExposurePolicy(sample_step=8),
        masks=masks,
    )
    return mask_s, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--albedo", type=float, default=0.5, help="uniform SIMULATED albedo")
    ap.add_argument("--speed", type=float, default=50.0, help="twin speed")
    args = ap.parse_args()
    t, c = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory(prefix="meter_masks_") as tmp:
        root = Path(tmp)
        whole = scan(root, "whole", "meter_painting_only = false", args.albedo, args.speed)
        paint = scan(root, "painting", "", args.albedo, args.speed)
    for name, r in (("whole frame (baseline)", whole), ("painting only", paint)):
        print(
            f"{name}: {r['bracketed']:.0f} of {r['tiles']:.0f} tiles bracketed, fringe "
            f"exposures {r['fringe_s']:.2f} s, projector on {r['projector_s']:.1f} s (twin), "
            f"{r['clock_s'] / r['tiles']:.1f} s per tile (SIMULATED clock), smallest "
            f"metered share {r['share_min']:.3f}"
        )
    print(
        f"painting / whole frame: fringe light x{paint['fringe_s'] / whole['fringe_s']:.3f}, "
        f"projector on-time x{paint['projector_s'] / whole['projector_s']:.3f}, "
        f"tile time x{paint['clock_s'] / whole['clock_s']:.3f}"
    )
    mask_s, meter_s = mask_cost()
    print(
        f"full-resolution tile on a painting's corner: masks {mask_s:.3f} CPU s (both cameras), "
        f"metering {meter_s:.3f} CPU s; masks / metering x{mask_s / meter_s:.1f}"
    )
    print(f"bench: {time.perf_counter() - t:.0f} s wall, {time.process_time() - c:.0f} CPU s")


if __name__ == "__main__":
    main()
