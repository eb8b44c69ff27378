"""Value iteration (report §2.1.5, eq. 10) on the tabular gridworld model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from examples.gridworld.env import GridWorldEnv, GridWorldModel


@dataclass(frozen=True)
class ValueIterationResult:
    """Outcome of :func:`value_iteration`.

    :param values: ``[S]`` optimal state values ``V*``; zero on terminal sites.
    :param q_values: ``[S x A]`` optimal action values ``Q*(s, a) = R(s, a) + gamma V*(s')``.
    :param n_iterations: sweeps until the largest change fell below the tolerance.
    """

    values: np.ndarray
    q_values: np.ndarray
    n_iterations: int


def bellman_backup(model: GridWorldModel, values: np.ndarray, gamma: float) -> np.ndarray:
    """One synchronous Bellman optimality backup of every action value.

    .. math:: Q(s, a) = R(s, a) + \\gamma V(s'(s, a)), \\quad Q(s, a) = 0 \\text{ for terminal } s

    :param model: the gridworld.
    :param values: ``[S]`` current state values.
    :param gamma: discount factor.
    :return: ``[S x A]`` action values.
    """
    q_values = model.reward + gamma * values[model.next_state]
    q_values[model.terminal] = 0.0
    return q_values


def value_iteration(
    model: GridWorldModel, gamma: float = 1.0, tol: float = 1e-10, max_iterations: int = 10_000
) -> ValueIterationResult:
    """Solve the Bellman optimality equation by value iteration, ``V_{k+1}(s) = max_a Q_k(s, a)``.

    With ``gamma = 1`` this is a shortest-path problem; it converges because every step that does not end the
    episode costs at least 1, and on a deterministic grid it reaches the exact values in at most ``S`` sweeps.

    :param model: the gridworld.
    :param gamma: discount factor in ``(0, 1]``; the report's task is undiscounted.
    :param tol: stop when the largest value change is below this.
    :param max_iterations: upper bound on the number of sweeps.
    :return: values, action values and the sweep count.
    :raises ValueError: for ``gamma`` outside ``(0, 1]``, a non-positive ``tol`` or ``max_iterations``.
    :raises RuntimeError: if it has not converged after ``max_iterations`` sweeps.
    """
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    if tol <= 0.0:
        raise ValueError(f"tol must be positive, got {tol}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be positive, got {max_iterations}")
    values = np.zeros(model.n_states)
    for iteration in range(1, max_iterations + 1):
        q_values = bellman_backup(model, values, gamma)
        new_values = q_values.max(axis=1)
        change = float(np.max(np.abs(new_values - values)))
        values = new_values
        if change < tol:
            return ValueIterationResult(values, bellman_backup(model, values, gamma), iteration)
    raise RuntimeError(f"value iteration did not converge in {max_iterations} sweeps; raise max_iterations")


def greedy_policy(q_values: np.ndarray) -> np.ndarray:
    """Greedy action per state (lowest action index on ties).

    :param q_values: ``[S x A]`` action values.
    :return: ``[S]`` action indices.
    """
    return np.argmax(q_values, axis=1)


def rollout_return(env: GridWorldEnv, policy: np.ndarray, seed: int | None = None) -> float:
    """Undiscounted return of one episode of a deterministic tabular policy in the env.

    :param env: the gridworld env.
    :param policy: ``[S]`` action per state.
    :param seed: reset seed.
    :return: the sum of rewards until termination or truncation.
    """
    observation, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        observation, reward, terminated, truncated, _ = env.step(int(policy[observation]))
        total += reward
        done = terminated or truncated
    return total
