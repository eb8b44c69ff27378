"""Every logger key and figure of PILCO (``docs/modules/pilco.md``, *Logging*), in one place.

Keys follow SB3's groups (``rollout/``, ``train/``, ``time/``) so that PILCO's TensorBoard runs line up with
SAC's and PPO's; they are at most 36 characters. Figures go to TensorBoard only.
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING

import numpy as np
from stable_baselines3.common.logger import Figure, Logger, TensorBoardOutputFormat
from stable_baselines3.common.utils import safe_mean

from sb3_pilco.pilco.data_selection import optimal_nlpd
from sb3_pilco.pilco.diagnostics import predictive_var
from sb3_pilco.pilco.figures import cost_figure, nlpd_figure
from sb3_pilco.pilco.planning import PolicyOptimisation, cost_over_horizon

if TYPE_CHECKING:
    from sb3_pilco.models.data import TransitionDataset
    from sb3_pilco.models.fitting import FitResult
    from sb3_pilco.models.training import GPTrainingReport
    from sb3_pilco.pilco.experience import Flight
    from sb3_pilco.pilco.pilco import PILCO

__all__ = [
    "record_gp_report",
    "record_model_fit",
    "record_policy_optimisation",
    "record_random",
    "record_reward_report",
    "record_sb3_defaults",
    "record_trial",
]

_FIGURE_EXCLUDE = ("stdout", "log", "json", "csv")


def record_random(logger: Logger, n_trials: int, dataset_size: int) -> None:
    """Keys after the random data: trials so far (0) and the data-set size."""
    logger.record("rollout/trials", float(n_trials))
    logger.record("train/dataset_size", float(dataset_size))


def record_model_fit(logger: Logger, fit: FitResult, dataset_size: int) -> None:
    """``train/gp_*``, ``train/reward_gp_*``, ``train/dataset_size`` and ``time/model_fit_s`` of one fit."""
    record_gp_report(logger, fit.report)
    if fit.sparse:
        logger.record("train/n_inducing", float(fit.dynamics.num_inducing))  # type: ignore[attr-defined]
    if fit.reward_report is not None:
        record_reward_report(logger, fit.reward_report)
    logger.record("train/dataset_size", float(dataset_size))
    logger.record("time/model_fit_s", float(fit.seconds))


def record_gp_report(logger: Logger, report: GPTrainingReport) -> None:
    """``train/gp_*`` keys: NLML and SNR per output (report §4.3.1), summaries, training effort."""
    for key, value in report.log_dict().items():
        if key != "time/model_fit_s":
            logger.record(key, float(value))
    logger.record("train/gp_nlml", float(np.sum(report.nlml)))
    for i, value in enumerate(np.asarray(report.snr, dtype=np.float64)):
        logger.record(f"train/gp_snr_d{i}", float(value))
    logger.record("time/gp_fit_s", float(report.total_seconds))


def record_reward_report(logger: Logger, report: GPTrainingReport) -> None:
    """``train/reward_gp_*`` keys of the reward model (one output)."""
    logger.record("train/reward_gp_nlml", float(np.sum(report.nlml)))
    logger.record("train/reward_gp_snr", float(np.max(report.snr)))
    logger.record("train/reward_gp_noise_added", float(np.sum(report.noise_added)))
    logger.record("train/reward_gp_fallback", float(np.sum(report.fallback)))


def record_policy_optimisation(logger: Logger, optimisation: PolicyOptimisation, horizon: int) -> None:
    """``train/policy_*`` keys of one policy optimisation over ``horizon`` steps."""
    result = optimisation.result
    logger.record("train/horizon", float(horizon))
    logger.record("train/predicted_cost", float(optimisation.cost_mean.sum()))
    logger.record("train/predicted_cost_std", float(np.sqrt(optimisation.cost_var.sum())))
    logger.record("train/policy_initial_cost", float(result.initial_value))
    logger.record("train/policy_opt_iters", float(result.iterations))
    logger.record("train/policy_opt_evals", float(result.evaluations))
    logger.record("train/policy_grad_norm", float(result.grad_norm))
    logger.record("train/policy_restarts", float(result.restarts))
    logger.record("train/policy_failed_evals", float(result.failed_evaluations))
    logger.record("train/policy_opt_stalled", float(result.stalled))
    logger.record("train/learning_rate", optimisation.lr)
    logger.record("time/policy_opt_s", float(result.seconds))


def _tensorboard_active(logger: Logger) -> bool:
    return any(isinstance(fmt, TensorBoardOutputFormat) for fmt in logger.output_formats)


def record_trial(
    algo: PILCO,
    flight: Flight,
    real_cost: np.ndarray,
    nlpd: np.ndarray | None,
    *,
    n_flights: int,
    added: int,
    rss_mb: float,
) -> None:
    """``rollout/*`` keys of the accepted flight of an iteration, and the two diagnostic figures.

    :param real_cost: ``(T,)`` cost of each observed state of the flight, with the cost planning predicts.
    :param nlpd: ``(T,)`` NLPD of each transition under the dynamics GP, or None.
    :param rss_mb: the process's resident set size (MiB) after the flight, as its ``flight_log`` entry has it.
    """
    logger = algo.logger
    padded = cost_over_horizon(real_cost, algo.last_horizon)
    logger.record("rollout/trials", float(algo.n_trials))
    logger.record("rollout/flights_this_iter", float(n_flights))
    logger.record("rollout/last_ep_len", float(flight.length))
    logger.record("rollout/last_ep_rew", flight.episode_return)
    logger.record("rollout/real_cost", float(padded.sum()))
    dt = algo.control_period
    if dt is not None:
        logger.record("rollout/flight_time_s", float(flight.length * dt))
        logger.record("rollout/experience_s", float(algo.num_timesteps * dt))
    logger.record("train/added_transitions", float(added))
    logger.record("time/flight_s", float(flight.wall_s))
    logger.record("time/rss_mb", float(rss_mb))
    if nlpd is not None and nlpd.size:
        logger.record("train/nlpd_mean", float(np.mean(nlpd)))
    if algo.log_figures and _tensorboard_active(logger) and flight.length:
        _record_figures(algo, flight.data, real_cost, nlpd)


def _record_figures(
    algo: PILCO, data: TransitionDataset, real_cost: np.ndarray, nlpd: np.ndarray | None
) -> None:
    if algo.last_prediction is not None:
        pred = algo.last_prediction
        fig = cost_figure(pred["cost_mean"], np.sqrt(pred["cost_var"]), real_cost)
        algo.logger.record("pilco/cost_along_traj", Figure(fig, close=True), exclude=_FIGURE_EXCLUDE)
    if nlpd is not None and algo.dynamics is not None:
        mean, std = optimal_nlpd(predictive_var(algo, data))
        fig = nlpd_figure(nlpd, mean, std)
        algo.logger.record("pilco/nlpd_along_traj", Figure(fig, close=True), exclude=_FIGURE_EXCLUDE)


def record_sb3_defaults(algo: PILCO) -> None:
    """SB3's standard ``rollout/ep_*`` and ``time/*`` keys (as ``OffPolicyAlgorithm.dump_logs``)."""
    assert algo.ep_info_buffer is not None
    logger = algo.logger
    time_elapsed = max((time.time_ns() - algo.start_time) / 1e9, sys.float_info.epsilon)
    fps = (algo.num_timesteps - algo._num_timesteps_at_start) / time_elapsed
    if len(algo.ep_info_buffer) > 0 and len(algo.ep_info_buffer[0]) > 0:
        logger.record("rollout/ep_rew_mean", float(safe_mean([info["r"] for info in algo.ep_info_buffer])))
        logger.record("rollout/ep_len_mean", float(safe_mean([info["l"] for info in algo.ep_info_buffer])))
    logger.record("time/fps", float(fps))
    logger.record("time/time_elapsed", float(time_elapsed), exclude="tensorboard")
    logger.record("time/total_timesteps", float(algo.num_timesteps), exclude="tensorboard")
    logger.record("train/n_updates", float(algo._n_updates), exclude="tensorboard")
