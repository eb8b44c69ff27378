"""rollout (pred.m / value.m): J convention, checkpointing, gradcheck of a 5-step rollout, batch, errors."""

from __future__ import annotations

import pytest
import torch
from torch.func import functional_call

from sb3_pilco.common.warnings import PILCONumericalError
from sb3_pilco.controllers import LinearController, RBFController, SquashedController
from sb3_pilco.costs import SaturatingCost
from sb3_pilco.moment_matching import policy_input_indices, propagate, validation
from sb3_pilco.trajectory import Trajectory, rollout
from tests.support import random_gaussian
from tests.support.gp import RandomGP

F64 = torch.float64


def _problem(seed=0, *, n_state=2, angles=(), rbf=False, n_pts=8):
    gen = torch.Generator().manual_seed(seed)
    n_pol = len(policy_input_indices(n_state, angles))
    gp = RandomGP.draw(n_pts, n_pol + 1, n_state, gen, target_scale=0.3)
    inner = (
        RBFController(n_pol, 1, n_basis=4, generator=gen)
        if rbf
        else LinearController(n_pol, 1, init_std=0.5, generator=gen)
    )
    policy = SquashedController(inner, [-1.0], [1.0])
    cost = SaturatingCost(torch.full((n_state,), 0.5, dtype=F64), width=0.7)
    mean0, cov0 = random_gaussian(n_state, gen, scale=0.2)
    return gp.posterior(), policy, cost, mean0, cov0


def test_shapes_and_cost_convention():
    post, policy, cost, mean0, cov0 = _problem()
    traj = rollout(mean0, cov0, policy=policy, dynamics=post, cost=cost, horizon=4)
    assert isinstance(traj, Trajectory)
    assert traj.means.shape == (5, 2) and traj.covs.shape == (5, 2, 2)
    assert traj.cost_mean.shape == (4,) and traj.cost_var.shape == (4,) and traj.total.shape == ()
    assert torch.equal(traj.means[0], mean0) and torch.equal(traj.covs[0], cov0)
    # x_{t+1} = propagate(x_t); J = Σ_{t=1..H} E[c(x_t)] (x_0 not counted, MATLAB value.m)
    m, s = mean0, cov0
    for t in range(1, 5):
        m, s = propagate(m, s, policy=policy, dynamics=post)
        torch.testing.assert_close(traj.means[t], m, rtol=1e-12, atol=1e-14)
        torch.testing.assert_close(traj.cost_mean[t - 1], cost.moments(m, s).mean[0], rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(traj.total, traj.cost_mean.sum(), rtol=0, atol=0)


@pytest.mark.parametrize("rbf", [False, True], ids=["linear", "rbf"])
def test_checkpoint_gives_identical_values_and_gradients(rbf):
    post, policy, cost, mean0, cov0 = _problem(1, rbf=rbf, angles=(0,))
    results = []
    for checkpoint in (False, True):
        policy.zero_grad()
        traj = rollout(
            mean0,
            cov0,
            policy=policy,
            dynamics=post,
            cost=cost,
            horizon=6,
            checkpoint=checkpoint,
            angle_indices=[0],
        )
        traj.total.backward()
        results.append((traj.total.detach(), [p.grad.clone() for p in policy.parameters()]))
    # the recomputed forward pass may round differently in the last bit (threaded reductions): 2 ulp
    torch.testing.assert_close(results[0][0], results[1][0], rtol=4.5e-16, atol=0)
    for a, b in zip(results[0][1], results[1][1], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


class _Total(torch.nn.Module):
    def __init__(self, policy, post, cost, checkpoint, angles):
        super().__init__()
        self.policy, self.post, self.cost, self.checkpoint, self.angles = (
            policy,
            post,
            cost,
            checkpoint,
            angles,
        )

    def forward(self, mean0, cov0):
        traj = rollout(
            mean0,
            0.5 * (cov0 + cov0.mT),
            policy=self.policy,
            dynamics=self.post,
            cost=self.cost,
            horizon=5,
            checkpoint=self.checkpoint,
            angle_indices=self.angles,
        )
        return traj.total, traj.means[-1], traj.covs[-1]


@pytest.mark.parametrize(
    "rbf,checkpoint,angles",
    [(False, True, ()), (False, False, (1,)), (True, True, (0,))],
    ids=["linear-ckpt", "linear-angle", "rbf-angle-ckpt"],
)
def test_gradcheck_five_step_rollout(rbf, checkpoint, angles):
    post, policy, cost, mean0, cov0 = _problem(2, rbf=rbf, angles=angles, n_pts=6)
    module = _Total(policy, post, cost, checkpoint, list(angles))
    names = [n for n, _ in module.named_parameters()]
    params = tuple(p.detach().clone().requires_grad_() for p in module.parameters())

    def fn(m0, s0, *ps):
        return functional_call(module, dict(zip(names, ps, strict=True)), (m0, s0))

    assert torch.autograd.gradcheck(fn, (mean0.requires_grad_(), cov0.requires_grad_(), *params))


def test_batch_of_start_distributions_equals_stack():
    post, policy, cost, _, _ = _problem(3)
    mean0, cov0 = random_gaussian(2, torch.Generator().manual_seed(9), batch=(3,), scale=0.2)
    batched = rollout(mean0, cov0, policy=policy, dynamics=post, cost=cost, horizon=3)
    assert batched.means.shape == (4, 3, 2) and batched.total.shape == (3,)
    for i in range(3):
        single = rollout(mean0[i], cov0[i], policy=policy, dynamics=post, cost=cost, horizon=3)
        torch.testing.assert_close(batched.means[:, i], single.means, rtol=1e-11, atol=1e-13)
        torch.testing.assert_close(batched.covs[:, i], single.covs, rtol=1e-11, atol=1e-13)
        torch.testing.assert_close(batched.total[i], single.total, rtol=1e-11, atol=1e-13)


def test_validates_once_not_per_step(monkeypatch):
    post, policy, cost, mean0, cov0 = _problem(4)
    calls = []
    original = validation.check_gaussian
    monkeypatch.setattr(validation, "check_gaussian", lambda *a, **k: calls.append(1) or original(*a, **k))
    rollout(mean0, cov0, policy=policy, dynamics=post, cost=cost, horizon=10, checkpoint=False)
    first = len(calls)
    calls.clear()
    rollout(mean0, cov0, policy=policy, dynamics=post, cost=cost, horizon=20, checkpoint=False)
    assert len(calls) == first  # independent of the horizon
    assert first <= 8


def test_bad_arguments():
    post, policy, cost, mean0, cov0 = _problem(5)
    with pytest.raises(ValueError, match="horizon"):
        rollout(mean0, cov0, policy=policy, dynamics=post, cost=cost, horizon=0)
    with pytest.raises(ValueError, match="mean contains NaN"):
        rollout(mean0 * float("nan"), cov0, policy=policy, dynamics=post, cost=cost, horizon=2)
    with pytest.raises(ValueError, match="cov must have shape"):
        rollout(mean0, cov0[:1], policy=policy, dynamics=post, cost=cost, horizon=2)


def test_divergence_raises_instead_of_nan():
    post, policy, cost, mean0, cov0 = _problem(6)

    def exploding_cost(mean, cov):  # a cost block that produces NaN after a few steps
        out = cost.moments(mean, cov)
        bad = out.mean * (float("nan") if cov.abs().max() > 0 else 1.0)
        return type(out)(bad, out.cov, out.cross)

    with pytest.raises(PILCONumericalError, match="rollout produced NaN"):
        rollout(mean0, cov0, policy=policy, dynamics=post, cost=exploding_cost, horizon=3)


def test_nan_from_a_block_in_the_first_step_is_numerical():
    """Finite start moments, a policy block that returns NaN: the dynamics GP's input check in step 1 sees
    NaN made by the rollout itself, a numerical failure (the optimiser backs off from it), not bad input."""
    post, policy, cost, mean0, cov0 = _problem(7)
    block = policy.moments_fn()

    def nan_policy(mean, cov):
        out = block(mean, cov)
        return type(out)(out.mean * float("nan"), out.cov, out.cross)

    with pytest.raises(PILCONumericalError, match=r"step 1 of 3 \(mean contains NaN or inf\)"):
        rollout(mean0, cov0, policy=nan_policy, dynamics=post, cost=cost, horizon=3)
    with pytest.raises(ValueError, match="mean contains NaN") as bad_input:  # the user's own NaN stays input
        rollout(mean0 * float("nan"), cov0, policy=nan_policy, dynamics=post, cost=cost, horizon=3)
    assert not isinstance(bad_input.value, PILCONumericalError)
