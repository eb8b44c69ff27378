"""Shared test helpers: Monte-Carlo moment checks and contract-test mixins (STYLE.md guideline 14)."""

from tests.support.moments import (
    MCStatistics,
    assert_moments_close,
    assert_moments_equal,
    assert_symmetric_psd,
    mc_statistics,
    random_gaussian,
    sample_gaussian,
)

__all__ = [
    "MCStatistics",
    "assert_moments_close",
    "assert_moments_equal",
    "assert_symmetric_psd",
    "mc_statistics",
    "random_gaussian",
    "sample_gaussian",
]
