"""Frame verification: size, checksum, exposure metadata and range, before a tile counts."""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np
import pytest

from edge.hardware.interfaces import CapturedFrame, ShutterWindow
from edge.scan.errors import FrameInvalid
from edge.scan.frame_stream import verify_frame
from processing.virtual_rig.routine import FrameSpec

SPEC = FrameSpec(name="left_color", camera="left", kind="color", exposure_s=0.5)
WINDOW = ShutterWindow(boot=1, t0_us=1_000_000, t1_us=1_500_000)


def _frame(img: np.ndarray, *, exposure_s: float = 0.5, digest: str | None = None) -> CapturedFrame:
    sha = digest or hashlib.sha256(img.tobytes()).hexdigest()
    return CapturedFrame(spec=SPEC, image=img, sha256=sha, exposure_s=exposure_s, camera="left")


def test_a_good_frame_passes() -> None:
    img = np.full((4, 6, 3), 600, np.uint16)
    verify_frame(_frame(img), shape=(4, 6, 3), window=WINDOW, tolerance=0.02, bits=14)


def test_the_range_is_the_sensors_bits() -> None:
    """A binned preset's quarter-DN codes (16 bits) pass where a D800E's 14 bits would not."""
    img = np.full((4, 6, 3), 4 * 16383, np.uint16)
    verify_frame(_frame(img), shape=(4, 6, 3), window=WINDOW, tolerance=0.02, bits=16)
    with pytest.raises(FrameInvalid, match="exceeds 14 bits"):
        verify_frame(_frame(img), shape=(4, 6, 3), window=WINDOW, tolerance=0.02, bits=14)


@pytest.mark.parametrize(
    ("frame", "window", "message"),
    [
        (_frame(np.zeros((4, 5, 3), np.uint16)), WINDOW, "planned uint16"),
        (_frame(np.zeros((4, 6, 3), np.uint16), digest="0" * 64), WINDOW, "checksum"),
        (_frame(np.zeros((4, 6, 3), np.uint16), exposure_s=0.4), WINDOW, "camera exposure"),
        (
            _frame(np.zeros((4, 6, 3), np.uint16)),
            replace(WINDOW, t1_us=1_400_000),
            "shutter line exposure",
        ),
        (_frame(np.full((4, 6, 3), 16384, np.uint16)), WINDOW, "exceeds 14 bits"),
    ],
)
def test_a_bad_frame_is_refused_naming_what_is_wrong(
    frame: CapturedFrame, window: ShutterWindow, message: str
) -> None:
    with pytest.raises(FrameInvalid, match=message):
        verify_frame(frame, shape=(4, 6, 3), window=window, tolerance=0.02, bits=14)
