"""The SIMULATED projector: remembers what it shows and takes its display latency."""

from __future__ import annotations

import asyncio

from processing.virtual_rig.routine import FrameSpec


class SimulatedProjector:
    """Shows patterns after ``latency_ms`` (one video frame plus the panel's response)."""

    def __init__(self, *, latency_ms: float, speed: float) -> None:
        self._latency_s = latency_ms / 1000.0 / speed
        self.showing: str | None = None
        self.shown = 0

    async def show(self, spec: FrameSpec | None) -> None:
        """Display ``spec``'s pattern (white for a colour frame), black for None."""
        if spec is None:
            name = None
        elif spec.kind == "fringe":
            name = spec.name.split("_", 1)[1]  # the pattern, shared by both cameras
        else:
            name = "white"
        if name != self.showing:
            self.showing = name
            self.shown += 1
            await asyncio.sleep(self._latency_s)

    async def close(self) -> None:
        """Blank."""
        self.showing = None
