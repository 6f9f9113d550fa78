"""docs/mqtt.md stays in step with the code: topics, schemas and the config example."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from edge.mqtt.config import MqttConfig
from edge.mqtt.schema_check import SchemaName
from edge.mqtt.topics import Leaf

DOC = Path(__file__).resolve().parents[2] / "docs" / "mqtt.md"


def test_doc_lists_every_topic_leaf_and_schema() -> None:
    text = DOC.read_text()
    for leaf in Leaf:
        assert f"paintscan/<site>/<rig>/{leaf.value}`" in text, leaf
    for name in SchemaName:
        assert f"`{name.value}`" in text or f"{name.value}.schema.json" in text, name


def test_doc_config_example_is_a_valid_mqtt_config() -> None:
    block = re.search(r"```toml\n(\[mqtt\].*?)```", DOC.read_text(), re.S)
    assert block is not None
    config = MqttConfig.model_validate(tomllib.loads(block.group(1))["mqtt"])
    assert config.tls is not None and config.port == 8883
