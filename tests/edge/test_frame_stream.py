"""TileStream: an attempt given up at any moment leaves nothing in ``tiles/.partial``."""

from __future__ import annotations

import asyncio

from edge_test_helpers import MakeConfig

from edge.scan.archive_setup import frame_metas, open_archive_for
from edge.scan.frame_stream import TileSink, TileStream


async def test_an_attempt_abandoned_while_its_folder_is_made_leaves_no_folder(
    make_config: MakeConfig,
) -> None:
    _, cfg, plan = make_config("/dev/null", width=180, height=100)
    journal, writer = open_archive_for(plan, resume=False)
    try:
        sink = TileSink(writer, journal, frame_metas(plan), plan.shapes, tolerance=0.02)
        partial = cfg.output.folder / "tiles" / ".partial"
        for _ in range(5):
            stream = TileStream(sink, plan.grid.tiles[0].tile_id, 1)
            await asyncio.sleep(0)  # the stream's task has started begin_tile in a thread
            await stream.abandon()  # ... and is cancelled while that thread runs
            assert list(partial.iterdir()) == []
    finally:
        journal.close()
