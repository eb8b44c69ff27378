"""What PILCO measures along a real flight: NLPD under its models, and one :attr:`PILCO.flight_log` entry.

* :func:`flight_nlpd`: NLPD of each observed transition under the dynamics GP (report eq. 31, §4.4); it also
  drives ``data_selection="nlpd"``.
* :func:`reward_nlpd`: NLPD of each transformed reward under the reward GP (report §4.1 model).
* :func:`predictive_var`: the dynamics GP's predictive variances along the flight (report Fig. 19, 24).
* :func:`flight_record`: the per-trial record kept in ``PILCO.flight_log`` (saved with the model).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch

from sb3_pilco.common.memory import resident_mb
from sb3_pilco.pilco import planning

if TYPE_CHECKING:
    from sb3_pilco.models.data import TransitionDataset
    from sb3_pilco.pilco.experience import Flight
    from sb3_pilco.pilco.pilco import PILCO

__all__ = ["FLIGHT_LOG_KEYS", "PhaseTimes", "flight_nlpd", "flight_record", "predictive_var", "reward_nlpd"]

_CHUNK = 500  # rows per batched GP prediction along a flight

#: Keys of one ``PILCO.flight_log`` entry (all floats; times in seconds, counts as floats for JSON).
FLIGHT_LOG_KEYS = (
    "trial",  # 1-based index of this flight among all flights of a learned policy
    "optimisation",  # number of policy optimisations so far (this flight flies the latest policy)
    "rerun",  # 0 for the first flight of a policy, k for its k-th ΔN_l re-flight
    "accepted",  # 1 if the flight ended the iteration (long enough, last re-flight, or stopped)
    "horizon",  # planning horizon H of the policy flown
    "length",  # env steps flown
    "return",  # sum of the env's rewards
    "terminated",  # 1 if the episode terminated (a crash) rather than being truncated
    "predicted_cost",  # J = sum of the predicted E[c(x_t)] over H (before the flight)
    "real_cost",  # the same cost along the first H observed states (a crash keeps its last cost)
    "nlpd_mean",  # mean NLPD of its transitions under the dynamics GP (NaN: not computed, see below)
    "reward_nlpd_mean",  # mean NLPD of its transformed rewards under the reward GP (NaN without one)
    "dataset_size",  # transitions in the data set after this flight (its selected data added, if any)
    "timesteps",  # real env steps so far (random data included)
    "model_fit_s",  # wall time of the model fit(s) before this policy (0 on re-flights)
    "policy_opt_s",  # wall time of its optimisation (0 on re-flights)
    "policy_opt_evals",  # evaluations of J + ∇J in its optimisation (0 on re-flights)
    "flight_s",  # wall time of the flight itself
    "rss_mb",  # the process's resident set size (MiB) right after the flight (common.memory.resident_mb)
)


class PhaseTimes(NamedTuple):
    """What an iteration spent before its flights: model fit and policy optimisation (``flight_log``)."""

    model_fit_s: float = 0.0  # wall time of the model fit(s)
    policy_opt_s: float = 0.0  # wall time of the policy optimisation
    policy_opt_evals: float = 0.0  # evaluations of J + ∇J in it


def _along(algo: PILCO, data: TransitionDataset, fn: Callable[..., torch.Tensor]) -> np.ndarray:
    """``fn(inputs, targets)`` over a flight's GP data in chunks, concatenated (float64 numpy)."""
    x, y = algo.gp_training_data(data)
    with torch.no_grad():
        out = [fn(x[i : i + _CHUNK], y[i : i + _CHUNK]) for i in range(0, len(x), _CHUNK)]
    return torch.cat(out).cpu().numpy().astype(np.float64)


def flight_nlpd(algo: PILCO, data: TransitionDataset) -> np.ndarray | None:
    """``(T,)`` NLPD of each transition under the current dynamics GP; None before the first fit."""
    if algo.dynamics is None or len(data) == 0:
        return None
    return _along(algo, data, algo.dynamics.nlpd)


def predictive_var(algo: PILCO, data: TransitionDataset) -> np.ndarray:
    """``(T, E)`` predictive variances (latent + noise) of the dynamics GP along a flight."""
    dynamics = algo.dynamics
    assert dynamics is not None
    return _along(algo, data, lambda x, _: dynamics.predict(x)[1] + dynamics.noise_var.detach())


def reward_nlpd(algo: PILCO, data: TransitionDataset) -> np.ndarray | None:
    """``(T,)`` NLPD of the flight's transformed rewards under the reward GP; None without one."""
    model = algo.reward_model
    if model is None or len(data) == 0:
        return None
    states, rewards = data.reward_data()
    targets = model.transform(rewards).reshape(-1, 1)
    with torch.no_grad():
        out = [
            model.nlpd(states[i : i + _CHUNK], targets[i : i + _CHUNK]) for i in range(0, len(data), _CHUNK)
        ]
    return torch.cat(out).cpu().numpy().astype(np.float64)


def _mean(values: np.ndarray | None) -> float:
    return float(np.mean(values)) if values is not None and values.size else float("nan")


def flight_record(
    algo: PILCO,
    flight: Flight,
    *,
    nlpd: np.ndarray | None,
    real_cost: np.ndarray,
    accepted: bool,
    rerun: int,
    phase: PhaseTimes,
) -> dict[str, float]:
    """One ``flight_log`` entry (:data:`FLIGHT_LOG_KEYS`) for a flight that has just been flown and counted.

    :param nlpd: ``(T,)`` NLPD of its transitions, or None (``nlpd_mean`` NaN) for a rejected re-flight with
        ``data_selection="first"``, where PILCO does not compute it.
    :param real_cost: ``(T,)`` planning cost of each observed state
        (:func:`~sb3_pilco.pilco.planning.real_cost`).
    :param phase: the iteration's model fit and optimisation; recorded on its first flight, 0 on re-flights.
    """
    pred = algo.last_prediction
    real = planning.cost_over_horizon(real_cost, algo.last_horizon)
    if rerun:
        phase = PhaseTimes()
    record = {
        "trial": float(algo.n_trials),
        "optimisation": float(algo.n_policy_optimisations),
        "rerun": float(rerun),
        "accepted": float(accepted),
        "horizon": float(algo.last_horizon),
        "length": float(flight.length),
        "return": flight.episode_return,
        "terminated": float(flight.terminated),
        "predicted_cost": float(pred["cost_mean"].sum()) if pred is not None else float("nan"),
        "real_cost": float(real.sum()),
        "nlpd_mean": _mean(nlpd),
        "reward_nlpd_mean": _mean(reward_nlpd(algo, flight.data)),
        "dataset_size": float(algo.dataset_size),
        "timesteps": float(algo.num_timesteps),
        "model_fit_s": float(phase.model_fit_s),
        "policy_opt_s": float(phase.policy_opt_s),
        "policy_opt_evals": float(phase.policy_opt_evals),
        "flight_s": float(flight.wall_s),
        "rss_mb": resident_mb(),  # last: after everything the record itself computed
    }
    assert tuple(record) == FLIGHT_LOG_KEYS
    return record
