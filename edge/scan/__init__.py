"""The scan runner: unattended tile capture that survives faults (docs/edge.md)."""
