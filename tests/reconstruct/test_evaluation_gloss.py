"""The gloss figures of evaluation.py."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from processing.reconstruct.evaluation import pearson


def test_pearson_is_nan_where_a_map_is_constant_and_exact_otherwise() -> None:
    """A uniform truth (the flat tile) has no correlation to report: NaN, no warning."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(20, 30)).astype(np.float32)
    b = (2.0 * a + 0.5).astype(np.float32)
    use = np.ones(a.shape, bool)
    assert pearson(a, b, use) == pytest.approx(1.0, abs=1e-6)
    assert pearson(a, -b, use) == pytest.approx(-1.0, abs=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isnan(pearson(a, np.full_like(a, 0.7), use))
        assert np.isnan(pearson(a, b, np.zeros(a.shape, bool)))
