"""Fitting PILCO's models to the data set: the exact-to-sparse switch, the warm start, the reward GP.

* :func:`fit_dynamics`: an exact :class:`~sb3_pilco.models.DynamicsGP` up to ``sparse_threshold``
  transitions, the FITC :class:`~sb3_pilco.models.SparseDynamicsGP` above; a refit keeps the previous
  hyperparameters as the start point (``base/trainDynModel.m`` keeps ``dynmodel.hyp``), also across the
  switch.
* :func:`fit_reward_model`: the reward GP of report §4.1 on ``(x_{t+1}, C(r_{t+1}))``.
* :func:`fit_models`: both, as PILCO fits them before each policy optimisation; :func:`restore_models`
  rebuilds them after ``PILCO.load`` on the data (and SNR-noised targets) they were trained on.

Both train with :func:`~sb3_pilco.models.train_gp` (per-output ML-II with SNR control, report §4.3.1).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch

from sb3_pilco.common.numerics import DTYPE
from sb3_pilco.models.gp import DynamicsGP
from sb3_pilco.models.reward import RewardModel
from sb3_pilco.models.sparse import SparseDynamicsGP
from sb3_pilco.models.training import GPTrainingReport, train_gp

__all__ = [
    "FitResult",
    "FitSettings",
    "build_dynamics",
    "fit_dynamics",
    "fit_models",
    "fit_reward_model",
    "restore_models",
    "use_sparse",
]


def use_sparse(n_data: int, sparse_threshold: int | None) -> bool:
    """Whether a data set of ``n_data`` transitions gets the sparse GP (``None``: never)."""
    return sparse_threshold is not None and n_data > int(sparse_threshold)


def build_dynamics(
    inputs: torch.Tensor,
    targets: torch.Tensor,
    *,
    sparse: bool,
    n_inducing: int,
    gp_kwargs: Mapping[str, Any] | None = None,
) -> DynamicsGP:
    """A new dynamics GP on ``inputs (N, F)`` and ``targets (N, E)``.

    :param gp_kwargs: constructor arguments, e.g. ``noise_floor``; ``learn_inducing`` is for the sparse GP
        only and dropped for the exact one.
    """
    kwargs = dict(gp_kwargs or {})
    if sparse:
        return SparseDynamicsGP(inputs, targets, num_inducing=n_inducing, **kwargs)
    kwargs.pop("learn_inducing", None)
    return DynamicsGP(inputs, targets, **kwargs)


def fit_dynamics(
    model: DynamicsGP | None,
    inputs: torch.Tensor,
    targets: torch.Tensor,
    *,
    sparse_threshold: int | None,
    n_inducing: int,
    gp_kwargs: Mapping[str, Any] | None = None,
    **train_kwargs: Any,
) -> tuple[DynamicsGP, GPTrainingReport]:
    """(Re)fit the dynamics GP to all data; build a new one at the start and at the exact/sparse switch.

    :param model: the GP of the last fit (its hyperparameters are the start point), or None.
    :param train_kwargs: passed to :func:`~sb3_pilco.models.train_gp` (``max_iter``, ``snr_threshold``, …).
    :return: ``(model, report)``; the model is ``model`` itself unless a new one was needed.
    """
    sparse = use_sparse(int(inputs.shape[0]), sparse_threshold)
    if model is None or sparse != isinstance(model, SparseDynamicsGP):
        previous = model
        model = build_dynamics(inputs, targets, sparse=sparse, n_inducing=n_inducing, gp_kwargs=gp_kwargs)
        if previous is not None:
            model.set_hyperparameters(
                lengthscales=previous.lengthscales,
                signal_var=previous.signal_var,
                noise_var=previous.noise_var,
            )
    else:
        model.set_data(inputs, targets)
    report = train_gp(model, **train_kwargs)
    return model, report


def fit_reward_model(
    model: RewardModel | None,
    states: torch.Tensor,
    rewards: torch.Tensor,
    *,
    r0: float,
    transform: str,
    **train_kwargs: Any,
) -> tuple[RewardModel, GPTrainingReport]:
    """(Re)fit the reward GP on ``states (N, D)`` and the real ``rewards (N,)`` (transformed inside).

    :return: ``(model, report)``.
    """
    if model is None:
        model = RewardModel(states, rewards, r0=r0, transform=transform)
    else:
        model.set_rewards(states, rewards)
    report = train_gp(model, **train_kwargs)
    return model, report


@dataclass
class FitSettings:
    """How :func:`fit_models` fits: sparse switch, GP arguments, training budget, reward GP."""

    sparse_threshold: int | None
    n_inducing: int
    gp_kwargs: Mapping[str, Any]
    train_kwargs: Mapping[str, Any]  # for train_gp: max_iter, snr_threshold, warn
    reward_model: bool  # fit the reward GP too
    r0: float  # reward scale of the transform
    transform: str  # "pessimistic" or "optimistic"


@dataclass
class FitResult:
    """The fitted models, their training reports, and what :func:`restore_models` needs to rebuild them."""

    dynamics: DynamicsGP
    reward_model: RewardModel | None
    report: GPTrainingReport
    reward_report: GPTrainingReport | None
    seconds: float

    @property
    def sparse(self) -> bool:
        """Whether the dynamics GP is the sparse (FITC) one."""
        return isinstance(self.dynamics, SparseDynamicsGP)

    def state(self) -> dict[str, Any]:
        """What the models were fitted to, for :func:`restore_models`.

        Keys: ``n_train`` (both models use the same first rows), ``sparse``, ``targets`` ``(n_train, E)`` and
        ``reward_targets`` ``(n_train, 1)``, SNR noise included.
        """
        out: dict[str, Any] = {
            "n_train": int(self.dynamics.num_data),
            "sparse": self.sparse,
            "targets": self.dynamics.targets.detach().numpy().copy(),
        }
        if self.reward_model is not None:
            out["reward_targets"] = self.reward_model.targets.detach().numpy().copy()
        return out


def fit_models(
    dynamics: DynamicsGP | None,
    reward_model: RewardModel | None,
    dynamics_data: tuple[torch.Tensor, torch.Tensor],
    reward_data: tuple[torch.Tensor, torch.Tensor],
    settings: FitSettings,
) -> FitResult:
    """Fit the dynamics GP and, if ``settings.reward_model``, the reward GP, each warm-started.

    :param dynamics_data: ``(inputs (N, F), targets (N, E))`` of the dynamics GP (PILCO's trig-augmented
        inputs: ``PILCO.gp_training_data``).
    :param reward_data: ``(states (N, D), rewards (N,))`` of the reward GP.
    """
    start = time.perf_counter()
    dynamics, report = fit_dynamics(
        dynamics,
        *dynamics_data,
        sparse_threshold=settings.sparse_threshold,
        n_inducing=settings.n_inducing,
        gp_kwargs=settings.gp_kwargs,
        **settings.train_kwargs,
    )
    reward_report = None
    if settings.reward_model:
        reward_model, reward_report = fit_reward_model(
            reward_model, *reward_data, r0=settings.r0, transform=settings.transform, **settings.train_kwargs
        )
    return FitResult(dynamics, reward_model, report, reward_report, time.perf_counter() - start)


def restore_models(
    state: Mapping[str, Any],
    gp_inputs: torch.Tensor,
    reward_data: tuple[torch.Tensor, torch.Tensor],
    settings: FitSettings,
) -> tuple[DynamicsGP, RewardModel | None]:
    """Rebuild the models of :meth:`FitResult.state` on the first ``n_train`` rows of the data set.

    The hyperparameters are restored afterwards, from the saved state dicts.

    :param gp_inputs: ``(N', F)`` GP inputs of the whole data set (N' ≥ n_train).
    :param reward_data: ``(states (N', D), rewards (N',))`` of the whole data set.
    """
    n = int(state["n_train"])
    targets = torch.as_tensor(state["targets"], dtype=DTYPE)
    dynamics = build_dynamics(
        gp_inputs[:n],
        targets,
        sparse=bool(state["sparse"]),
        n_inducing=settings.n_inducing,
        gp_kwargs=settings.gp_kwargs,
    )
    reward_model = None
    if settings.reward_model and "reward_targets" in state:
        states, rewards = reward_data[0][:n], reward_data[1][:n]
        reward_model = RewardModel(states, rewards, r0=settings.r0, transform=settings.transform)
        reward_model.set_data(states, torch.as_tensor(state["reward_targets"], dtype=DTYPE))
    return dynamics, reward_model
