"""The policy optimisation's change of variables: input spreads and the per-parameter scales."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

from sb3_pilco.pilco.policies import LinearPolicy, RBFPolicy

F64 = torch.float64


def policy(cls, dim=3, angle_indices=()):
    obs = spaces.Box(-np.inf, np.inf, (dim,), np.float64)
    act = spaces.Box(-1.0, 1.0, (2,), np.float64)
    return cls(obs, act, angle_indices=angle_indices)


def states(n=50, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(n, 3, dtype=F64, generator=gen) * torch.tensor([0.1, 1.0, 30.0], dtype=F64)


def test_input_spread_is_the_std_of_the_policy_input():
    x = states()
    torch.testing.assert_close(policy(LinearPolicy).input_spread(x), x.std(0))


def test_input_spread_of_angles_is_that_of_their_sin_and_cos():
    x = states()
    pol = policy(LinearPolicy, angle_indices=(1,))
    expected = torch.stack((x[:, 0], x[:, 2], x[:, 1].sin(), x[:, 1].cos()), 1).std(0)
    torch.testing.assert_close(pol.input_spread(x), expected)


def test_input_spread_is_floored_and_positive():
    x = states()
    x[:, 0] = 5.0  # does not vary
    spread = policy(LinearPolicy).input_spread(x)
    assert float(spread[0]) == pytest.approx(1e-3 * float(spread.max()))
    assert torch.equal(policy(LinearPolicy).input_spread(x[:1]), torch.ones(3, dtype=F64))


def test_input_spread_refuses_bad_states():
    x = states()
    x[3, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        policy(LinearPolicy).input_spread(x)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        policy(LinearPolicy).input_spread(x[:, :2])


def test_linear_gains_are_scaled_by_the_spread_and_the_bias_not():
    pol, x = policy(LinearPolicy), states()
    names = [name for name, p in pol.named_parameters() if p.requires_grad]
    scales = dict(zip(names, pol.optimisation_scales(x), strict=True))
    spread = pol.input_spread(x)
    weight = pol.controller.controller.weight
    assert torch.equal(
        torch.broadcast_to(scales["controller.controller.weight"], weight.shape), spread.expand(2, 3)
    )
    assert torch.equal(scales["controller.controller.bias"], torch.ones((), dtype=F64))


def test_rbf_centres_are_measured_in_spreads_and_the_rest_not():
    pol, x = policy(RBFPolicy), states()
    names = [name for name, p in pol.named_parameters() if p.requires_grad]
    scales = dict(zip(names, pol.optimisation_scales(x), strict=True))
    spread = pol.input_spread(x)
    torch.testing.assert_close(scales["controller.controller.pseudo_inputs"], (1 / spread).reshape(1, 3))
    for name in ("controller.controller.pseudo_targets", "controller.controller.log_lengthscales"):
        assert torch.equal(scales[name], torch.ones((), dtype=F64))


def test_frozen_parameters_get_no_scale():
    pol, x = policy(LinearPolicy), states()
    pol.controller.controller.bias.requires_grad_(False)
    assert len(pol.optimisation_scales(x)) == 1
