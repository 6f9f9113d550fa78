"""One ``paintscan scan``: build the hardware from the config and run the runner.

Resources are entered in one ``AsyncExitStack`` (emulator, MQTT, projector),
the signals are routed to the ``ScanControl``, and the result comes back as a
``ScanResult``; only setup problems raise (``ScanSetupError``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from rich.console import Console

from edge.config import ScanConfig
from edge.hardware.interfaces import Camera, Projector
from edge.plan.scan_plan import ScanPlan
from edge.scan.archive_setup import LOG_NAME, open_archive_for
from edge.scan.control import ScanControl
from edge.scan.emulated import running_twin
from edge.scan.jsonlog import ScanLog
from edge.scan.reporting import Reporter
from edge.scan.runner import Hardware, ScanResult, ScanRunner


def _software_version() -> str:
    try:
        return version("paintscan")
    except PackageNotFoundError:
        return "unknown"


def build_cameras(
    plan: ScanPlan, speed: float
) -> tuple[dict[str, Camera], Callable[[tuple[float, float]], None] | None]:
    """The three cameras of the config, and the stage setter of a simulated world (or None)."""
    cfg = plan.config
    if cfg.cameras.kind == "gphoto2":
        from edge.hardware.gphoto2_camera import Gphoto2Camera

        ports = {"left": cfg.cameras.left, "right": cfg.cameras.right, "gloss": cfg.cameras.gloss}
        cams: dict[str, Camera] = {
            n: Gphoto2Camera(n, str(p), timeout_s=cfg.cameras.timeout_s) for n, p in ports.items()
        }
        return cams, None
    from edge.hardware.sim_camera import SimulatedCamera
    from edge.hardware.sim_world import SimulatedWorld

    world = SimulatedWorld.from_config(cfg, plan.preset)

    def set_stage(xy: tuple[float, float]) -> None:
        world.stage_mm = xy

    sims = {
        n: SimulatedCamera(n, world, cfg.cameras, speed=speed) for n in ("left", "right", "gloss")
    }
    return dict(sims), set_stage


def build_projector(cfg: ScanConfig, speed: float) -> Projector:
    """The projector of the config."""
    if cfg.projector.kind == "kmsdrm":
        from edge.hardware.kmsdrm_projector import KmsdrmProjector

        return KmsdrmProjector(display=cfg.projector.display)
    from edge.hardware.sim_projector import SimulatedProjector

    return SimulatedProjector(latency_ms=cfg.projector.latency_ms, speed=speed)


async def run_scan(
    plan: ScanPlan, *, resume: bool, console: Console | None = None, install_signals: bool = True
) -> ScanResult:
    """Run (or resume) the scan of ``plan`` to its end, a pause or an abort."""
    cfg = plan.config
    log = ScanLog(cfg.output.folder / LOG_NAME)
    for name in ("edge.device", "edge.mqtt"):
        log.attach(logging.getLogger(name))
    journal, writer = open_archive_for(plan, resume=resume, log=log)
    control = ScanControl()
    loop = asyncio.get_running_loop()
    try:
        async with contextlib.AsyncExitStack() as stack:
            emu = cfg.device.emulator
            speed = emu.speed if emu is not None else cfg.device.time_scale
            if emu is not None:
                port = stack.enter_context(running_twin(emu, cfg.output.folder / ".twin"))
            else:
                assert cfg.device.port is not None
                port = cfg.device.port
            fleet = None
            if cfg.mqtt is not None:
                from edge.mqtt.publisher import FleetPublisher

                fleet = await stack.enter_async_context(
                    FleetPublisher(cfg.mqtt, software_version=_software_version())
                )
            cameras, set_stage = build_cameras(plan, speed)
            for cam in cameras.values():  # a real camera's session ends with the scan
                stack.push_async_callback(cam.reset)
            projector = build_projector(cfg, speed)
            stack.push_async_callback(projector.close)
            if install_signals:
                stack.callback(control.install_signals(loop))
            reporter = Reporter(log, console=console, fleet=fleet, painting=cfg.painting.name)
            stack.callback(reporter.close)
            hw = Hardware(port, cameras, projector, speed=speed, set_stage=set_stage)
            runner = ScanRunner(plan, hw, journal, writer, control=control, reporter=reporter)
            async with asyncio.TaskGroup() as tg:
                ticker = tg.create_task(reporter.tick(runner.ctx))
                if fleet is not None:
                    commands = tg.create_task(_commands(fleet, control))
                result = await runner.run()
                ticker.cancel()
                if fleet is not None:
                    commands.cancel()
            reporter.finished(result.outcome, result.reason)
            return result
    finally:
        journal.close()
        log.close()


async def _commands(fleet: Any, control: ScanControl) -> None:
    async for cmd in fleet.commands():
        what = str(cmd.command.value)
        if what in ("pause", "resume", "abort"):
            control.request(what, f"mqtt {cmd.issued_by or ''}".strip())  # type: ignore[arg-type]
            fleet.reply(cmd, True, f"{what} accepted")
