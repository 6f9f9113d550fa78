"""Edge overhead per tile: tile wall time minus the device and camera time it waited on.

Runs against the Python twin (SIMULATED controller) in accelerated time with
SIMULATED cameras at the ``tiny`` preset:

1. baseline, same run: a bare ``DeviceClient`` sends exactly the requests of
   each tile back to back (no cameras, journal, archive or verification);
2. the scan runner on the same tile grid; per tile cycle it logs the wall time,
   the time spent waiting on the device and on the cameras/projector, and the
   rest: the edge's own overhead (planning, journal commits, event handling,
   verification and TIFF writing that did not overlap a wait);
3. the paper's routine with 1 s exposures: the tile cycle measured on the twin
   (device seconds = wall x speed) and the model's estimate at full resolution,
   against the paper's 7 min 50 s per tile.

Usage: ``.venv/bin/python bench/edge_overhead.py [--speed 20] [--cols 3 --rows 2]``
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from edge.config import load_scan_config
from edge.device import ClientSettings, DeviceClient
from edge.emulator.twin import TwinDevice
from edge.plan.scan_plan import ScanPlan, make_plan
from edge.plan.tile_program import (
    Expose,
    GlossSequence,
    Move,
    ProjectorPower,
    gloss_sequence_lines,
)
from edge.scan.session import run_scan

PAPER_TILE_S = 7 * 60 + 50


def config(folder: Path, port: str, speed: float, *, cols: int, rows: int, expo: float) -> str:
    """A SIMULATED scan config sized to ``cols`` x ``rows`` tiles."""
    width = 180 + (cols - 1) * 180 * 0.69
    height = 100 + (rows - 1) * 100 * 0.69
    return f"""
[rig]
preset = "tiny"
[device]
port = "{port}"
time_scale = {speed}
[painting]
name = "bench"
width_mm = {width:.1f}
height_mm = {height:.1f}
origin_x_mm = 100
origin_y_mm = 100
[capture]
fringe_s = {expo}
color_s = {expo}
gloss_s = {expo}
[output]
folder = "{folder}"
"""


def plan_for(tmp: Path, name: str, port: str, speed: float, **kw: float) -> ScanPlan:
    """Write and load a config."""
    path = tmp / f"{name}.toml"
    path.write_text(config(tmp / name, port, speed, **kw))  # type: ignore[arg-type]
    return make_plan(load_scan_config(path))


async def bare_device_cycles(plan: ScanPlan, port: str, speed: float) -> list[float]:
    """Wall time per tile of the tile's requests alone, on a bare client."""
    hb = int(min(60_000, max(2000, 4 * 0.5 * 1000 * speed)))
    cycles = []
    async with DeviceClient.open(port, ClientSettings()) as dev:
        await dev.connect()
        await dev.request("HB", f"T={hb}")
        st = await dev.request("STATUS")
        if st.fields.get("state") == "ALARM":
            await dev.request("CLEAR")
        await dev.request("HOME")
        for tile in plan.grid.tiles:
            t0 = time.perf_counter()
            for step in plan.steps(tile):
                if isinstance(step, Move):
                    await dev.request("MOVE", f"X={step.x_um}", f"Y={step.y_um}")
                elif isinstance(step, ProjectorPower):
                    await dev.request("PROJ", f"ON={int(step.on)}")
                elif isinstance(step, Expose):
                    await dev.request("SHUT", f"C={step.mask}", f"D={step.duration_ms}")
                elif isinstance(step, GlossSequence):
                    await dev.request("SEQ", "CLR")
                    for args in gloss_sequence_lines(step):
                        await dev.request("SEQ", *args)
                    await dev.request("SEQ", "RUN")
            cycles.append(time.perf_counter() - t0)
        await dev.request("HB", "T=0")
    return cycles


def main() -> None:
    """Run the three measurements and print them."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=20.0)
    ap.add_argument("--cols", type=int, default=3)
    ap.add_argument("--rows", type=int, default=2)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="edge-bench-") as tmp_name:
        tmp = Path(tmp_name)
        with TwinDevice(speed=a.speed, workdir=tmp) as twin:
            plan = plan_for(tmp, "scan", twin.port, a.speed, cols=a.cols, rows=a.rows, expo=0.04)
            bare = asyncio.run(bare_device_cycles(plan, twin.port, a.speed))
            result = asyncio.run(run_scan(plan, resume=False, install_signals=False))
        assert result.outcome == "finished", result.reason
        timings = result.timings[1:]  # the first cycle includes the start-up
        print(
            f"SIMULATED: twin at {a.speed:g}x, {len(plan.grid.tiles)} tiles, preset tiny, "
            f"{len(plan.routine)} frames per tile (paper routine, 40 ms exposures)"
        )
        print(
            f"{'tile':8} {'wall s':>8} {'device s':>9} {'camera s':>9} {'overhead s':>11} {'%':>6}"
        )
        for t in timings:
            pct = 100 * t.overhead_s / t.wall_s
            print(
                f"{t.tile_id:8} {t.wall_s:8.4f} {t.device_s:9.4f} {t.camera_s:9.4f} "
                f"{t.overhead_s:11.4f} {pct:6.2f}"
            )
        wall = statistics.median(t.wall_s for t in timings)
        over = statistics.median(t.overhead_s for t in timings)
        base = statistics.median(bare[1:])
        print(f"median tile cycle (wall): {wall:.4f} s; median edge overhead: {over * 1000:.1f} ms")
        print(
            f"overhead / cycle at {a.speed:g}x: {100 * over / wall:.2f} %  (host time is not "
            "accelerated, so this is the pessimistic figure)"
        )
        print(
            f"overhead / real-time cycle ({wall * a.speed:.1f} s of device time): "
            f"{100 * over / (wall * a.speed):.3f} %  (target <= 1 %)"
        )
        print(
            f"baseline, bare device requests per tile (same run): {base:.4f} s wall; "
            f"runner cycle / baseline = {wall / base:.3f}"
        )

        speed1 = min(a.speed, 50.0)
        (tmp / "p").mkdir()
        with TwinDevice(speed=speed1, workdir=tmp / "p") as twin:
            paper = plan_for(tmp, "paper", twin.port, speed1, cols=2, rows=1, expo=1.0)
            r = asyncio.run(run_scan(paper, resume=False, install_signals=False))
        assert r.outcome == "finished", r.reason
        cycle = r.timings[-1].wall_s * speed1
        full = load_scan_config(tmp / "paper.toml")
        full = full.model_copy(update={"rig": full.rig.model_copy(update={"preset": "full"})})
        est = make_plan(full).estimate
        print(
            f"paper routine, 1 s exposures, measured on the twin: {cycle:.1f} s per tile "
            f"(device time; {PAPER_TILE_S / cycle:.1f}x faster than the paper's 470 s)"
        )
        print(
            f"model at full resolution (D800E, 20 MB/s USB, downloads overlapped): "
            f"{est.tile_s:.1f} s per tile, {est.tile_bytes / 1e9:.2f} GB per tile; "
            f"paper / model = {PAPER_TILE_S / est.tile_s:.1f}"
        )


if __name__ == "__main__":
    main()
