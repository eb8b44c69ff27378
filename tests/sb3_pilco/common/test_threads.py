"""``n_threads``: an int, ``"auto"`` (at most 2, capped by torch's own count) or None, restored after.

Inside ``learn()`` torch runs on one thread and the fused kernel on ``n_threads`` workers.
"""

from __future__ import annotations

import pytest
import torch

from sb3_pilco import PILCO
from sb3_pilco.common.numerics import get_kernel_workers, kernel_workers, learning_threads, resolve_threads
from tests.support.pilco_envs import pendulum, tiny_pilco


@pytest.fixture
def torch_count():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("available, expected", [(1, 1), (2, 2), (8, 2)])
def test_auto_is_two_capped_by_torch(torch_count, available, expected):
    torch.set_num_threads(available)
    assert resolve_threads("auto") == expected
    assert resolve_threads(3) == 3 and resolve_threads(None) is None


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "two", "AUTO"])
def test_bad_settings_are_named(bad):
    with pytest.raises(ValueError, match="n_threads"):
        resolve_threads(bad)
    with pytest.raises(ValueError, match="n_threads"):
        PILCO("LinearPolicy", pendulum(), n_threads=bad, **tiny_pilco())


def test_threads_are_set_inside_and_restored(torch_count):
    torch.set_num_threads(2)
    assert get_kernel_workers() == 2  # outside learn(): as many as torch has
    with learning_threads(3):
        assert torch.get_num_threads() == 1 and get_kernel_workers() == 3
        assert resolve_threads("auto") == 2  # nested: capped by the workers, not by torch's one thread
        with learning_threads("auto"):
            assert torch.get_num_threads() == 1 and get_kernel_workers() == 2
    assert torch.get_num_threads() == 2 and get_kernel_workers() == 2
    with learning_threads(None):
        assert torch.get_num_threads() == 2 and get_kernel_workers() == 2
    with kernel_workers(4):
        assert get_kernel_workers() == 4
    with pytest.raises(ValueError, match="kernel workers"):
        with kernel_workers(0):
            pass


def test_default_is_auto():
    assert PILCO("LinearPolicy", pendulum(), **tiny_pilco()).n_threads == "auto"
