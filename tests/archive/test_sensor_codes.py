"""The archive takes the sensor's code width and clip from the rig, never assumes the D800E's."""

from __future__ import annotations

from pathlib import Path

import pytest
from archive_fixtures import FRAME_SHAPES, frame_metas, make_manifest, sensor
from pydantic import ValidationError

from processing.archive.manifest_builder import planned_frames
from processing.archive.models import Capture, PatternSetRef, RigRef


def test_the_saturation_code_is_the_manifests_rig_sensor(tmp_path: Path) -> None:
    m = make_manifest(tmp_path / "scan")
    assert m.capture.sensor_bits == sensor().bits == 16
    assert m.rig.sensor_max_dn(16) == sensor().max_dn == 65532
    # Rig keys written before the sensor had max_dn: the clip was 2**bits - 1.
    assert RigRef(geometry={"sensor": {"bits": 14}}).sensor_max_dn(14) == 16383
    assert RigRef(geometry={}).sensor_max_dn(16) == 65535


def test_planned_frames_must_all_have_the_capture_sensor_bits() -> None:
    metas = frame_metas()
    mixed = [metas[0].model_copy(update={"bits": 14}), *metas[1:]]
    with pytest.raises(ValidationError, match=r"left_fringe_h_p16_s0: meta.bits differs"):
        Capture(
            patterns=PatternSetRef(name="paper", periods_px=(16.0,), steps=(6,), directions=("h",)),
            polarizer_deg=(0.0,),
            led_level=1.0,
            exposures_s={"fringe": 0.04},
            sensor_bits=16,
            frames=planned_frames([(m, FRAME_SHAPES[m.name]) for m in mixed]),
        )
