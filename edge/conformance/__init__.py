"""The conformance suite: one set of checks for the twin, the firmware in simavr, a real board."""
