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
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from edge.config import CaptureSection, load_scan_config
from edge.device import ClientSettings, DeviceClient
from edge.emulator.twin import TwinDevice
from edge.hardware.interfaces import CapturedFrame
from edge.hardware.sim_camera import SimulatedCamera
from edge.hardware.sim_world import SimulatedWorld
from edge.plan.scan_plan import ScanPlan, exposure_policy, make_plan
from edge.plan.tile_program import (
    Expose,
    GlossSequence,
    Move,
    ProjectorPower,
    exposed_at,
    gloss_sequence_lines,
)
from edge.scan.session import run_scan
from processing.archive.tiling import PlannedTile
from processing.exposure import FringeExposure, meter_fringe_exposure
from processing.virtual_rig.rig import Preset, nominal_rig

PAPER_TILE_S = 7 * 60 + 50
#: The full-resolution tile cycle of the fixed-exposure model (docs/edge.md), s.
FULL_TILE_CYCLE_S = 54.8
#: glibc's mmap threshold in the memory children, bytes (below the smallest frame at eighth).
MMAP_THRESHOLD = 1 << 20


def config(
    folder: Path,
    port: str,
    speed: float,
    *,
    cols: int,
    rows: int,
    expo: float,
    preset: str = "tiny",
    fringe_exposure: str = "metered",
) -> str:
    """A SIMULATED scan config sized to ``cols`` x ``rows`` tiles."""
    width = 180 + (cols - 1) * 180 * 0.69
    height = 100 + (rows - 1) * 100 * 0.69
    return f"""
[rig]
preset = "{preset}"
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
fringe_exposure = "{fringe_exposure}"
fringe_s = {expo}
color_s = {expo}
gloss_s = {expo}
[output]
folder = "{folder}"
"""


def plan_for(tmp: Path, name: str, port: str, speed: float, **kw: Any) -> ScanPlan:
    """Write and load a config."""
    path = tmp / f"{name}.toml"
    path.write_text(config(tmp / name, port, speed, **kw))
    return make_plan(load_scan_config(path))


async def bare_device_cycles(
    plan: ScanPlan, port: str, speed: float, metered: dict[str, FringeExposure] | None = None
) -> list[float]:
    """Wall time per tile of the tile's requests alone, on a bare client.

    ``metered`` gives each tile's fringe exposure as the scan metered it (its tile.json),
    so the baseline exposes the same fringe sets for the same times (colour retakes,
    if any, are not repeated).
    """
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
            fe = (metered or {}).get(tile.tile_id)
            t0 = time.perf_counter()
            for step in plan.steps(tile):
                if isinstance(step, Move):
                    await dev.request("MOVE", f"X={step.x_um}", f"Y={step.y_um}")
                elif isinstance(step, ProjectorPower):
                    await dev.request("PROJ", f"ON={int(step.on)}")
                elif isinstance(step, Expose):
                    ms = step.duration_ms
                    if step.exposure == "metered" and fe is not None:
                        if step.bracket is not None and step.bracket not in fe.brackets:
                            continue
                        ms = exposed_at(step, fe.base_s).duration_ms
                    await dev.request("SHUT", f"C={step.mask}", f"D={ms}")
                elif isinstance(step, GlossSequence):
                    await dev.request("SEQ", "CLR")
                    for args in gloss_sequence_lines(step):
                        await dev.request("SEQ", *args)
                    await dev.request("SEQ", "RUN")
            cycles.append(time.perf_counter() - t0)
        await dev.request("HB", "T=0")
    return cycles


def tile_meterings(plan: ScanPlan) -> dict[str, FringeExposure]:
    """Each tile's metered fringe exposure, from its tile.json."""
    out = {}
    for tile in plan.grid.tiles:
        path = plan.config.output.folder / "tiles" / tile.tile_id / "tile.json"
        fe = json.loads(path.read_text())["capture"]["fringe_exposure"]
        if fe is not None:
            out[tile.tile_id] = FringeExposure.from_record(fe)
    return out


def metering_cost(repeats: int = 5) -> None:
    """CPU and wall time of metering one tile at full resolution (two 7424 x 4924 x 3
    colour frames), with the edge's policy (every 4th row and column) against metering
    every pixel (the baseline, same run), and against the full-resolution tile cycle."""
    rig = nominal_rig(Preset("full", 1.0))
    cam, sensor = rig.camera("left"), rig.sensor
    rng = np.random.default_rng(0)
    # A plausible colour frame: a smooth shading times a random albedo, 45 % at p99.9.
    rows, cols = cam.height, cam.width
    shade = np.linspace(0.6, 1.0, cols, dtype=np.float32)[None, :, None]
    albedo = rng.random((rows, cols, 3), dtype=np.float32)
    full = sensor.max_dn - sensor.black_level_dn
    frames = [
        (sensor.black_level_dn + 0.45 * full * shade * albedo).astype(np.uint16) for _ in range(2)
    ]
    del albedo
    policy = exposure_policy(CaptureSection(), (rows, cols, 3))
    assert policy is not None
    figures = {}
    runs = (
        ("edge", policy),
        ("every 4th", replace(policy, sample_step=4)),
        ("every pixel", replace(policy, sample_step=1)),
    )
    for name, pol in runs:
        walls, cpus = [], []
        for _ in range(repeats):
            c0, t0 = time.process_time(), time.perf_counter()
            fe = meter_fringe_exposure(
                frames,
                exposure_s=0.04,
                nominal_fringe_s=0.04,
                black_level_dn=sensor.black_level_dn,
                max_dn=sensor.max_dn,
                policy=pol,
            )
            cpus.append(time.process_time() - c0)
            walls.append(time.perf_counter() - t0)
        figures[name] = (statistics.median(walls), statistics.median(cpus), fe)
    wall, cpu, fe = figures["edge"]
    base_wall, base_cpu, fe_all = figures["every pixel"]
    print(
        f"metering a full-resolution tile (2 colour frames {cols} x {rows} x 3, every "
        f"{policy.sample_step}th row/col), median of {repeats}: {wall:.3f} s wall, "
        f"{cpu:.3f} s CPU; base {fe.base_s:.5f} s (every pixel: {fe_all.base_s:.5f} s)"
    )
    print(
        f"baseline, same run: metering every pixel {base_wall:.3f} s wall, {base_cpu:.3f} s "
        f"CPU; edge / baseline = {wall / base_wall:.3f} (CPU {cpu / base_cpu:.3f}); every 4th "
        f"row/col: {figures['every 4th'][0]:.3f} s wall, {figures['every 4th'][1]:.3f} s CPU"
    )
    full_plan_cycle = FULL_TILE_CYCLE_S
    print(
        f"metering / full-resolution tile cycle ({full_plan_cycle:.1f} s, the plan's fixed-"
        f"exposure model): {100 * wall / full_plan_cycle:.2f} % wall, "
        f"{100 * cpu / full_plan_cycle:.2f} % CPU (target <= 1 %)"
    )


def _rss_bytes() -> int:
    """This process's resident set now (Linux /proc)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


class FrameCounter:
    """Bytes of rendered frames still alive (a weakref finalizer per frame), and their peak."""

    def __init__(self) -> None:
        self.live = 0
        self.peak = 0
        self._lock = threading.Lock()

    def track(self, image: npt.NDArray[np.uint16]) -> None:
        """Count ``image`` until it is freed."""
        with self._lock:
            self.live += image.nbytes
            self.peak = max(self.peak, self.live)
        weakref.finalize(image, self._freed, image.nbytes)

    def _freed(self, nbytes: int) -> None:
        with self._lock:
            self.live -= nbytes


def memory_child(mode: str, preset: str, cols: int, rows: int, speed: float) -> None:
    """In a fresh process: one scan (``mode="scan"``) at ``preset``, or only the rendering
    of its frames (``mode="render"``: the simulator's own memory); print figures as JSON."""
    counter = FrameCounter()
    render = SimulatedWorld.render

    def counted(self: SimulatedWorld, *args: Any) -> npt.NDArray[np.uint16]:
        image = render(self, *args)
        counter.track(image)
        return image

    delivered = FrameCounter()  # from the camera's delivery: what the edge holds
    download = SimulatedCamera.download

    async def counted_download(self: SimulatedCamera, *args: Any) -> CapturedFrame:
        frame = await download(self, *args)
        delivered.track(frame.image)
        return frame

    # Measurement only: the same functions, counting the frames they return.
    SimulatedWorld.render = counted  # type: ignore[method-assign,assignment]
    SimulatedCamera.download = counted_download  # type: ignore[method-assign,assignment]
    with tempfile.TemporaryDirectory(prefix="edge-mem-") as tmp_name:
        tmp = Path(tmp_name)
        with TwinDevice(speed=speed, workdir=tmp) as twin:
            plan = plan_for(
                tmp, "mem", twin.port, speed, cols=cols, rows=rows, expo=0.04, preset=preset
            )
            before = _rss_bytes()
            cpu0, t0 = time.process_time(), time.perf_counter()
            if mode == "scan":
                result = asyncio.run(run_scan(plan, resume=False, install_signals=False))
                assert result.outcome == "finished", result.reason
            else:
                render_only(plan)
            cpu, wall = time.process_time() - cpu0, time.perf_counter() - t0
        frames = [math.prod(plan.shapes[f.name]) * 2 for f in plan.routine]
        figures = {
            "before": before,
            "peak": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
            "frames_peak": counter.peak,
            "delivered_peak": delivered.peak,
            "tile_frames": sum(frames),
            "largest_frame": max(frames),
            "frames": len(frames),
            "tiles": len(plan.grid.tiles),
            "shape": list(plan.shapes[plan.routine[0].name]),
            "wall_s": wall,
            "cpu_s": cpu,
        }
    print(json.dumps(figures))


def render_only(plan: ScanPlan) -> None:
    """Render every frame of the scan as the SIMULATED cameras do (one thread per camera,
    two tiles' scenes cached), dropping each frame at once."""
    world = SimulatedWorld.from_config(plan.config, plan.preset)
    expo = plan.config.capture.fringe_s

    def camera(name: str, tile: PlannedTile) -> None:
        for spec in plan.routine:
            if spec.camera == name:
                world.render(spec, (tile.x_mm, tile.y_mm), expo, 1)

    with ThreadPoolExecutor(3) as pool:
        for tile in plan.grid.tiles:
            list(pool.map(camera, ("left", "right", "gloss"), [tile] * 3))


def _child(mode: str, preset: str, cols: int, rows: int, speed: float) -> dict[str, Any]:
    cmd = [sys.executable, __file__, "--memory-child", mode, "--memory-preset", preset]
    cmd += ["--cols", str(cols), "--rows", str(rows), "--speed", str(speed)]
    # A full-resolution frame (>= 73 MB) is always mmapped by glibc and returned when freed;
    # the same fixed threshold at small presets keeps freed frames out of RSS likewise
    # (otherwise glibc's adaptive threshold parks them in per-thread arenas).
    env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": str(MMAP_THRESHOLD)}
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    figures: dict[str, Any] = json.loads(out.strip().splitlines()[-1])
    return figures


def memory_figures(preset: str, cols: int, rows: int, speed: float) -> None:
    """Peak RSS of a scan at ``preset`` (own process) against the frames the old path held."""
    m = _child("scan", preset, cols, rows, speed)
    r = _child("render", preset, cols, rows, speed)
    held_before = 2 * m["tile_frames"]  # frames of the tile being written + the next one
    edge = m["peak"] - r["peak"]
    frame = m["largest_frame"]
    print(
        f"SIMULATED memory: preset {preset} ({m['shape'][1]} x {m['shape'][0]} px), "
        f"{m['tiles']} tiles of {m['frames']} frames ({m['tile_frames'] / 1e6:.1f} MB per "
        f"tile, largest frame {frame / 1e6:.2f} MB), twin at {speed:g}x"
    )
    print(
        f"scan: peak RSS {m['peak'] / 1e6:.0f} MB (before the scan {m['before'] / 1e6:.0f} MB;"
        f" {m['wall_s']:.1f} s wall, {m['cpu_s']:.1f} s CPU)"
    )
    print(
        f"frames alive at once, peak: {m['frames_peak'] / 1e6:.1f} MB = "
        f"{m['frames_peak'] / frame:.1f} largest frames from rendering (incl. the SIMULATED "
        f"USB transfer); {m['delivered_peak'] / 1e6:.1f} MB = "
        f"{m['delivered_peak'] / frame:.1f} largest frames once delivered to the edge"
    )
    print(
        f"baseline, same run: rendering the same frames without the edge: peak RSS "
        f"{r['peak'] / 1e6:.0f} MB, frames alive {r['frames_peak'] / 1e6:.1f} MB; "
        f"scan - render = {edge / 1e6:.0f} MB"
    )
    print(
        f"reference: two tiles of frames (what a writer fed whole tiles holds) "
        f"{held_before / 1e6:.0f} MB; frames alive in the scan / that = "
        f"{m['frames_peak'] / held_before:.3f} (delivered: {m['delivered_peak'] / held_before:.3f})"
    )


def main() -> None:
    """Run the measurements and print them."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=20.0)
    ap.add_argument("--cols", type=int, default=3)
    ap.add_argument("--rows", type=int, default=2)
    ap.add_argument("--memory-preset", default="eighth", help="preset of the memory scan")
    ap.add_argument("--memory-only", action="store_true", help="only the memory figures")
    ap.add_argument("--metering-only", action="store_true", help="only the metering cost")
    ap.add_argument("--skip-memory", action="store_true", help="without the memory figures")
    ap.add_argument("--memory-child", choices=("scan", "render"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.memory_child:
        memory_child(a.memory_child, a.memory_preset, a.cols, a.rows, a.speed)
        return
    if a.memory_only:
        memory_figures(a.memory_preset, 3, 1, a.speed)
        return
    if a.metering_only:
        metering_cost()
        return
    with tempfile.TemporaryDirectory(prefix="edge-bench-") as tmp_name:
        tmp = Path(tmp_name)
        with TwinDevice(speed=a.speed, workdir=tmp) as twin:
            plan = plan_for(tmp, "scan", twin.port, a.speed, cols=a.cols, rows=a.rows, expo=0.04)
            result = asyncio.run(run_scan(plan, resume=False, install_signals=False))
            assert result.outcome == "finished", result.reason
            metered = tile_meterings(plan)
            bare = asyncio.run(bare_device_cycles(plan, twin.port, a.speed, metered))
        timings = result.timings[1:]  # the first cycle includes the start-up
        print(
            f"SIMULATED: twin at {a.speed:g}x, {len(plan.grid.tiles)} tiles, preset tiny, "
            f"up to {len(plan.routine)} frames per tile (paper routine, nominal 40 ms "
            "exposures, metered per tile)"
        )
        log = plan.config.output.folder / "logs" / "scan.jsonl"
        meter_s = {}
        for line in log.read_text().splitlines():
            e = json.loads(line)
            if e["event"] == "tile_metered":
                meter_s[e["tile"]] = e["meter_s"]
        for tile_id, fe in metered.items():
            print(
                f"  {tile_id}: metered base {fe.base_s:.3f} s, brackets {list(fe.brackets)}, "
                f"level {fe.metered_fraction:.2f}, dark {fe.dark_fraction:.2f}, metering "
                f"{1000 * meter_s.get(tile_id, float('nan')):.2f} ms"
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
            paper = plan_for(
                tmp, "paper", twin.port, speed1, cols=2, rows=1, expo=1.0, fringe_exposure="fixed"
            )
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
    metering_cost()
    if not a.skip_memory:
        memory_figures(a.memory_preset, 3, 1, a.speed)


if __name__ == "__main__":
    main()
