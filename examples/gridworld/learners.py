"""The report's value-learning baselines (§2.1.5): ε-greedy SARSA (Algorithm 2) and softmax Monte Carlo
(Algorithm 1) with an annealed temperature.

Each learner runs ``R`` independent learning runs at once: every run has its own value table, and the runs
step in lock-step through the shared :class:`~examples.gridworld.env.GridWorldModel` tables, which are
the same dynamics as :class:`~examples.gridworld.env.GridWorldEnv` (the tests check that). Returns are
undiscounted totals per episode, the quantity of the report's Figure 3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from examples.gridworld.env import GridWorldModel


@dataclass(frozen=True)
class TemperatureSchedule:
    """Geometric annealing of the Boltzmann temperature, one value per episode.

    .. math:: T_e = \\max\\left(T_f,\\; T_0 (T_f / T_0)^{e / e_a}\\right)

    The report says only that the temperature "slowly decreased during learning" (§2.1.7); the defaults are
    our choice and are in return units (the reward per move is -1).

    :param initial: temperature ``T_0`` of the first episode (positive).
    :param final: temperature ``T_f`` reached after ``anneal_episodes`` episodes and kept (positive).
    :param anneal_episodes: number of episodes ``e_a`` over which the temperature falls (positive).
    """

    initial: float = 5.0
    final: float = 0.1
    anneal_episodes: int = 400

    def __post_init__(self) -> None:
        if not (self.initial > 0.0 and self.final > 0.0):
            raise ValueError(f"temperatures must be positive, got initial={self.initial}, final={self.final}")
        if self.anneal_episodes < 1:
            raise ValueError(f"anneal_episodes must be positive, got {self.anneal_episodes}")

    def __call__(self, episode: int) -> float:
        """Temperature of episode ``episode`` (counted from 0).

        :param episode: episode index.
        :return: the temperature.
        """
        fraction = min(episode / self.anneal_episodes, 1.0)
        return max(self.final, self.initial * (self.final / self.initial) ** fraction)


def _check_common(
    n_runs: int, n_episodes: int, alpha: float | None, gamma: float, max_episode_steps: int
) -> None:
    if n_runs < 1 or n_episodes < 1:
        raise ValueError(f"n_runs and n_episodes must be positive, got {n_runs} and {n_episodes}")
    if alpha is not None and not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    if max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be positive, got {max_episode_steps}")


def value_keys(model: GridWorldModel, afterstates: bool) -> np.ndarray:
    """Index of the table entry that holds ``Q(s, a)``, for every state and action.

    With ``afterstates`` the entry is the site ``s'`` the move leads to, so all (s, a) pairs that lead to the
    same site share one value (the report's footnote 4); otherwise each pair has its own entry ``s * A + a``.

    :param model: the gridworld.
    :param afterstates: share values between pairs with the same next site.
    :return: ``[S x A]`` table indices in ``[0, K)``, with ``K = S`` or ``K = S * A``.
    """
    if afterstates:
        return model.next_state.copy()
    return np.arange(model.n_states * model.n_actions).reshape(model.n_states, model.n_actions)


def epsilon_greedy_actions(q_rows: np.ndarray, epsilon: float, rng: np.random.Generator) -> np.ndarray:
    """Sample ε-greedy actions, breaking ties between greedy actions at random.

    :param q_rows: ``[R x A]`` action values of each run's current state.
    :param epsilon: probability of a uniformly random action.
    :param rng: random generator.
    :return: ``[R]`` action indices.
    """
    n_runs, n_actions = q_rows.shape
    is_best = q_rows == q_rows.max(axis=1, keepdims=True)
    greedy = np.argmax(is_best * rng.random((n_runs, n_actions)), axis=1)
    explore = rng.random(n_runs) < epsilon
    return np.where(explore, rng.integers(n_actions, size=n_runs), greedy)


def softmax_probabilities(q_values: np.ndarray, temperature: float) -> np.ndarray:
    """Boltzmann policy ``pi(s, a) = exp(Q(s, a) / T) / sum_a' exp(Q(s, a') / T)`` (Algorithm 1).

    :param q_values: ``[... x A]`` action values.
    :param temperature: Boltzmann temperature ``T`` (positive).
    :return: ``[... x A]`` probabilities, summing to one along the last axis.
    :raises ValueError: for a non-positive temperature.
    """
    if not temperature > 0.0:
        raise ValueError(f"temperature must be positive, got {temperature}")
    weights = np.exp((q_values - q_values.max(axis=-1, keepdims=True)) / temperature)
    return weights / weights.sum(axis=-1, keepdims=True)


def run_sarsa(
    model: GridWorldModel,
    n_runs: int,
    n_episodes: int,
    *,
    epsilon: float = 0.1,
    alpha: float = 0.1,
    gamma: float = 1.0,
    initial_q: float = 0.0,
    afterstates: bool = True,
    max_episode_steps: int = 100,
    seed: int | None = None,
) -> np.ndarray:
    """ε-greedy SARSA (report Algorithm 2), ``R`` independent runs in parallel.

    .. math:: Q(s, a) \\leftarrow Q(s, a) + \\alpha [r + \\gamma Q(s', a') - Q(s, a)]

    with ``Q(terminal, .) = 0``; a truncated episode bootstraps from ``Q(s', a')``.

    :param model: the gridworld.
    :param n_runs: number of independent runs ``R``.
    :param n_episodes: episodes per run ``E``.
    :param epsilon: exploration probability in ``[0, 1]`` (the report uses 0.1).
    :param alpha: step size in ``(0, 1]``.
    :param gamma: discount factor in ``(0, 1]``.
    :param initial_q: initial value of every ``Q(s, a)``.
    :param afterstates: share one value between the pairs that lead to the same site (see :func:`value_keys`).
    :param max_episode_steps: truncation length, as in the env.
    :param seed: seed of the generator.
    :return: ``[R x E]`` undiscounted return of each episode.
    :raises ValueError: for arguments out of range.
    """
    _check_common(n_runs, n_episodes, alpha, gamma, max_episode_steps)
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
    rng = np.random.default_rng(seed)
    keys = value_keys(model, afterstates)
    runs = np.arange(n_runs)
    table = np.full((n_runs, int(keys.max()) + 1), float(initial_q))
    returns = np.zeros((n_runs, n_episodes))
    for episode in range(n_episodes):
        state = np.full(n_runs, model.start_state)
        action = epsilon_greedy_actions(table[runs[:, None], keys[state]], epsilon, rng)
        active = np.ones(n_runs, dtype=bool)
        for _ in range(max_episode_steps):
            next_state = model.next_state[state, action]
            reward = model.reward[state, action]
            done = model.terminal[next_state]
            next_action = epsilon_greedy_actions(table[runs[:, None], keys[next_state]], epsilon, rng)
            target = reward + gamma * np.where(done, 0.0, table[runs, keys[next_state, next_action]])
            live = runs[active]
            key = keys[state[live], action[live]]
            table[live, key] += alpha * (target[live] - table[live, key])
            returns[live, episode] += reward[live]
            active &= ~done
            if not active.any():
                break
            state, action = next_state, next_action
    return returns


def _generate_softmax_episodes(
    model: GridWorldModel,
    q_table: np.ndarray,
    temperature: float,
    max_episode_steps: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Roll out one episode per run with the fixed policy ``softmax(Q(s, .) / T)``.

    :param model: the gridworld.
    :param q_table: ``[R x S x A]`` action values.
    :param temperature: Boltzmann temperature.
    :param max_episode_steps: truncation length ``H``.
    :param rng: random generator.
    :return: states, actions, rewards, each ``[R x H]``, and the ``[R x H]`` mask of the steps taken.
    """
    n_runs: int = q_table.shape[0]
    runs = np.arange(n_runs)
    shape = (n_runs, max_episode_steps)
    states, actions = np.zeros(shape, dtype=np.int64), np.zeros(shape, dtype=np.int64)
    rewards, taken = np.zeros(shape), np.zeros(shape, dtype=bool)
    # The policy is fixed during the episode, so its cumulative probabilities are computed once.
    cumulative = np.cumsum(softmax_probabilities(q_table, temperature), axis=2)
    state = np.full(n_runs, model.start_state)
    active = np.ones(n_runs, dtype=bool)
    for step in range(max_episode_steps):
        draws = rng.random(n_runs)
        action = np.minimum((cumulative[runs, state] <= draws[:, None]).sum(axis=1), model.n_actions - 1)
        states[:, step], actions[:, step], taken[:, step] = state, action, active
        rewards[:, step] = np.where(active, model.reward[state, action], 0.0)
        state = model.next_state[state, action]
        active &= ~model.terminal[state]
        if not active.any():
            break
    return states, actions, rewards, taken


def _returns_to_go(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted return after each step, ``G_t = sum_k gamma^k r_{t+k}``.

    :param rewards: ``[R x H]`` rewards, zero after the episode ended.
    :param gamma: discount factor.
    :return: ``[R x H]`` returns.
    """
    returns = np.zeros_like(rewards)
    running = np.zeros(rewards.shape[0])
    for step in range(rewards.shape[1] - 1, -1, -1):
        running = rewards[:, step] + gamma * running
        returns[:, step] = running
    return returns


def _first_visit_mask(entry: np.ndarray, taken: np.ndarray, n_entries: int) -> np.ndarray:
    """Mark the first occurrence of each table entry in each run's episode.

    :param entry: ``[R x H]`` table index of each step.
    :param taken: ``[R x H]`` mask of the steps taken.
    :param n_entries: table size ``K``.
    :return: ``[R x H]`` True at the first step that uses its entry.
    """
    n_runs, horizon = entry.shape
    steps = np.broadcast_to(np.arange(horizon), entry.shape)
    run_index = np.broadcast_to(np.arange(n_runs)[:, None], entry.shape)
    first = np.full((n_runs, n_entries), horizon)
    np.minimum.at(first, (run_index[taken], entry[taken]), steps[taken])
    return taken & (first[run_index, entry] == steps)


def run_softmax_mc(
    model: GridWorldModel,
    n_runs: int,
    n_episodes: int,
    *,
    initial_q: float,
    temperature: TemperatureSchedule | None = None,
    alpha: float | None = 0.05,
    gamma: float = 1.0,
    afterstates: bool = True,
    max_episode_steps: int = 100,
    seed: int | None = None,
) -> np.ndarray:
    """First-visit softmax Monte Carlo control (report Algorithm 1), ``R`` independent runs in parallel.

    Each episode follows ``pi(s, a) = softmax(Q(s, .) / T_e)``; afterwards every table entry (an (s, a)
    pair, or with ``afterstates`` the site a move leads to) takes the return that follows its first
    occurrence in the episode, ``Q <- Q + alpha (G - Q)``. ``alpha=None`` uses the sample mean of the
    returns instead (the initial value then only matters until the first visit). A high ``initial_q`` is
    the report's optimistic start, a low one its pessimistic start.

    :param model: the gridworld.
    :param n_runs: number of independent runs ``R``.
    :param n_episodes: episodes per run ``E``.
    :param initial_q: initial value of every ``Q(s, a)``.
    :param temperature: annealing schedule; :class:`TemperatureSchedule` defaults when None.
    :param alpha: constant step size in ``(0, 1]``, or None for sample averages.
    :param gamma: discount factor in ``(0, 1]``.
    :param afterstates: share one value between the pairs that lead to the same site (see :func:`value_keys`).
    :param max_episode_steps: truncation length, as in the env.
    :param seed: seed of the generator.
    :return: ``[R x E]`` undiscounted return of each episode.
    :raises ValueError: for arguments out of range.
    """
    _check_common(n_runs, n_episodes, alpha, gamma, max_episode_steps)
    schedule = temperature if temperature is not None else TemperatureSchedule()
    rng = np.random.default_rng(seed)
    keys = value_keys(model, afterstates)
    n_entries = int(keys.max()) + 1
    runs = np.arange(n_runs)
    table = np.full((n_runs, n_entries), float(initial_q))
    visits = np.zeros((n_runs, n_entries))
    returns = np.zeros((n_runs, n_episodes))
    for episode in range(n_episodes):
        q_table = table[:, keys]
        states, actions, rewards, taken = _generate_softmax_episodes(
            model, q_table, schedule(episode), max_episode_steps, rng
        )
        returns[:, episode] = rewards.sum(axis=1)
        returns_to_go = _returns_to_go(rewards, gamma)
        entry = keys[states, actions]
        first = _first_visit_mask(entry, taken, n_entries)
        run_index = np.broadcast_to(runs[:, None], entry.shape)[first]
        entries = entry[first]
        visits[run_index, entries] += 1.0
        step_size = 1.0 / visits[run_index, entries] if alpha is None else alpha
        table[run_index, entries] += step_size * (returns_to_go[first] - table[run_index, entries])
    return returns
