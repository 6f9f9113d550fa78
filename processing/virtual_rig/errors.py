"""Exceptions of the virtual rig: one base class, so the CLI can catch them all."""

from __future__ import annotations


class VirtualRigError(Exception):
    """Base class of every error the virtual rig raises on bad input."""


class RigFileError(VirtualRigError):
    """A rig file that cannot be read, or a key in it that is missing or wrong."""


class RenderError(VirtualRigError):
    """A render request the renderer cannot honour (bad preset, routine or painting)."""
