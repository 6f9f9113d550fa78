"""With ``[mqtt]``, the scan reports its state, tiles, dose and events to a real mosquitto."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import aiomqtt
import pytest
from edge_test_helpers import MakeConfig, assert_complete

from edge.emulator.twin import TwinDevice
from edge.mqtt.local_broker import LocalMosquitto
from edge.mqtt.schema_check import SchemaName, schema_errors
from edge.scan.session import run_scan

REPO = Path(__file__).resolve().parents[2]
USERS = {"rig1": "rig1-secret", "dashboard": "dash-secret"}

pytestmark = pytest.mark.timeout(90)


async def test_scan_publishes_state_dose_and_events(
    twin: TwinDevice, make_config: MakeConfig, tmp_path: Path
) -> None:
    with LocalMosquitto(
        tmp_path / "mosq", users=USERS, acl_file=REPO / "docs" / "mosquitto" / "acl"
    ) as broker:
        mqtt = (
            f'[mqtt]\nhost = "{broker.host}"\nport = {broker.port}\nusername = "rig1"\n'
            f'password = "{USERS["rig1"]}"\nsite = "testsite"\nrig = "rig1"\n'
            "reconnect_min_s = 0.05\nreconnect_max_s = 0.5\n"
        )
        _, cfg, plan = make_config(twin.port, extra=mqtt)
        events: list[dict[str, object]] = []
        states: list[dict[str, object]] = []
        async with aiomqtt.Client(
            broker.host, broker.port, username="dashboard", password=USERS["dashboard"]
        ) as client:
            await client.subscribe("paintscan/testsite/rig1/#", qos=1)

            async def collect() -> None:
                async for msg in client.messages:
                    topic = str(msg.topic)
                    assert isinstance(msg.payload, bytes)
                    if topic.endswith("/event"):
                        events.append(json.loads(msg.payload))
                    elif topic.endswith("/state"):
                        states.append(json.loads(msg.payload))

            reader = asyncio.create_task(collect())
            result = await run_scan(plan, resume=False, install_signals=False)
            # The publisher's last message on closing is the offline state: wait for it
            # (not for a fixed time, which a loaded machine may overrun).
            async with asyncio.timeout(30):
                while not any(s["state"] == "offline" for s in states):
                    assert not reader.done(), "the subscriber stopped"
                    await asyncio.sleep(0.02)
            reader.cancel()
    assert result.outcome == "finished", result.reason
    assert_complete(cfg.output.folder, plan)
    kinds = [e["kind"] for e in events]
    assert kinds[0] == "scan_started" and kinds[-1] == "scan_finished"
    assert kinds.count("tile_done") == len(plan.grid.tiles)
    last_scanning = [s for s in states if s["tile_index"] == len(plan.grid.tiles)][-1]
    assert last_scanning["tiles_total"] == len(plan.grid.tiles)
    dose = last_scanning["light_dose"]
    assert isinstance(dose, dict) and dose["lux_hours"] > 0 and dose["projector_on_s"] > 0
    # The state shows each tile's metered fringe exposure as soon as it is metered.
    shown: dict[str, dict[str, Any]] = {}
    for s in states:
        fe = s.get("fringe_exposure")
        if isinstance(fe, dict):
            shown[fe["tile_id"]] = fe
    assert sorted(shown) == sorted(t.tile_id for t in plan.grid.tiles)
    for tile_id, fe in shown.items():
        rec = json.loads((cfg.output.folder / "tiles" / tile_id / "tile.json").read_text())
        assert fe["base_s"] == rec["capture"]["fringe_exposure"]["base_s"] > 0
        assert fe["brackets"] == rec["capture"]["fringe_exposure"]["brackets"]
        assert fe["metered_share"] == rec["capture"]["fringe_exposure"]["metered_share"]
        assert 0.0 < fe["metered_share"] <= 1.0
    for s in states:  # what the scan publishes is what the shipped schema allows
        assert schema_errors(SchemaName.STATE, s) == [], s
