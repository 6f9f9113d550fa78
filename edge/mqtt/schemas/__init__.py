"""JSON Schemas of the fleet's MQTT payloads (package data)."""
