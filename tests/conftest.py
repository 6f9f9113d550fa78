"""Options shared by every test area (keep this file small and generic)."""

from __future__ import annotations

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--device PORT``: also run the device-level tests against a real board on PORT."""
    parser.addoption(
        "--device",
        action="store",
        default=None,
        metavar="PORT",
        help="serial port of a real controller board for the conformance suite",
    )
