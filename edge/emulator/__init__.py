"""Emulated rig controllers: the Python twin and the control channel shared with simavr."""
