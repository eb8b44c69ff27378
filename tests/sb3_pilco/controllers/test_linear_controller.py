"""LinearController (conlin) against the controller contract."""

from __future__ import annotations

import pytest
import torch

from sb3_pilco.controllers import LinearController
from tests.support.contracts import ControllerContract


class TestLinearController(ControllerContract):
    state_dim = 4
    action_dim = 2

    def make_controller(self, generator):
        ctrl = LinearController(self.state_dim, self.action_dim, init_std=0.5, generator=generator)
        with torch.no_grad():
            ctrl.bias.normal_(generator=generator)
        return ctrl


def test_default_init_is_the_helicopter_agents():
    ctrl = LinearController(12, 4, generator=torch.Generator().manual_seed(0))
    assert bool((ctrl.bias == 0).all())
    assert 0.005 < ctrl.weight.std().item() < 0.015


def test_rejects_bad_arguments():
    with pytest.raises(ValueError, match="init_std"):
        LinearController(2, 1, init_std=-1.0)
    with pytest.raises(ValueError, match="state_dim and action_dim"):
        LinearController(0, 1)
