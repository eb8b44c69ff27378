"""``resident_mb``: the current resident set size in MiB, which follows memory the process touches."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from sb3_pilco.common import memory
from sb3_pilco.common.memory import resident_mb

SIZE_MB = 200


def test_resident_mb_is_a_positive_float():
    rss = resident_mb()
    assert isinstance(rss, float) and math.isfinite(rss) and rss > 0


def test_touching_an_array_raises_it_by_about_its_size():
    before = resident_mb()
    block = np.ones(SIZE_MB * 2**20 // 8)  # np.ones writes every page: all of them resident
    grown = resident_mb() - before
    assert block[-1] == 1.0
    # generous bounds: the allocator and the rest of the process move a few MiB either way
    assert 0.7 * SIZE_MB < grown < 1.5 * SIZE_MB


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="elsewhere it may be the peak")
def test_it_is_the_current_size_not_the_peak():
    block = np.ones(SIZE_MB * 2**20 // 8)
    with_block = resident_mb()
    del block  # a block this large is its own mapping: freeing it gives the pages back at once
    assert resident_mb() < with_block - 0.5 * SIZE_MB


def test_without_proc_it_falls_back_to_psutil_or_the_peak(monkeypatch):
    now = resident_mb()

    def unreadable(*args, **kwargs):
        raise OSError("no /proc here")

    monkeypatch.setattr(memory.Path, "read_text", unreadable)
    fallback = resident_mb()  # psutil's current size where it is installed, else ru_maxrss: the peak
    assert math.isfinite(fallback) and fallback > 0.9 * now
