"""The tile routine: colour frames first, then the fringe set, then its exposure brackets."""

from __future__ import annotations

import pytest

from processing.virtual_rig.errors import RenderError
from processing.virtual_rig.routine import Exposures, PatternSet, bracket_tag, tile_routine


def test_colour_first_then_fringes_then_gloss() -> None:
    r = tile_routine(PatternSet.paper())
    assert [f.name for f in r[:2]] == ["left_color", "right_color"]
    assert all(f.kind == "fringe" for f in r[2:26])
    assert [f.kind for f in r[26:]] == ["gloss", "gloss"]
    assert r[2].name == "left_fringe_h_p16_s0" and r[3].name == "right_fringe_h_p16_s0"


def test_brackets_repeat_the_whole_fringe_set_longer() -> None:
    ex = Exposures(fringe_s=0.05, fringe_brackets=(8.0, 2.5))
    r = tile_routine(PatternSet.paper(), exposures=ex)
    assert len(r) == 28 + 2 * 24
    fringes = [f for f in r if f.kind == "fringe"]
    base, x8, x2p5 = fringes[:24], fringes[24:48], fringes[48:]
    assert [f.name + "_x8" for f in base] == [f.name for f in x8]
    assert [f.name + "_x2.5" for f in base] == [f.name for f in x2p5]
    assert {f.exposure_s for f in base} == {0.05}
    assert [f.exposure_s for f in x8] == pytest.approx([0.4] * 24)
    assert [f.exposure_s for f in x2p5] == pytest.approx([0.125] * 24)
    assert [(f.direction, f.step, f.camera) for f in base] == [
        (f.direction, f.step, f.camera) for f in x8
    ]
    assert bracket_tag(8.0) == "_x8"
    # Gloss still last, colour still first and at its own exposure.
    assert r[0].exposure_s == ex.color_s and r[-1].kind == "gloss"


def test_no_brackets_is_the_papers_28_frames() -> None:
    assert len(tile_routine(PatternSet.paper(), exposures=Exposures(fringe_brackets=()))) == 28


@pytest.mark.parametrize("bad", [(1.0,), (0.5,), (8.0, 8.0)])
def test_bad_brackets_refused(bad: tuple[float, ...]) -> None:
    with pytest.raises(RenderError, match="fringe brackets"):
        Exposures(fringe_brackets=bad)


def test_bad_exposure_refused() -> None:
    with pytest.raises(RenderError, match="exposure times"):
        Exposures(fringe_s=0.0)
