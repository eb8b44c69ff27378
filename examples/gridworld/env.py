"""The 10x10 gridworld of the report's §2.1.7 as a pure tabular model and a thin Gymnasium env.

The model (:class:`GridWorldModel`) holds the layout and the full transition and reward tables, so value
iteration and the vectorised learners read the very same dynamics that :class:`GridWorldEnv` steps through.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class Cell(IntEnum):
    """Type of a grid site (report §2.1.7: empty, trap or obstructed, plus start and goal)."""

    EMPTY = 0
    START = 1
    GOAL = 2
    TRAP = 3
    OBSTRUCTED = 4


#: Layout characters: ``.`` empty, ``S`` start, ``G`` goal, ``X`` trap, ``O`` obstructed.
CELL_CHARS: dict[str, Cell] = {
    ".": Cell.EMPTY,
    "S": Cell.START,
    "G": Cell.GOAL,
    "X": Cell.TRAP,
    "O": Cell.OBSTRUCTED,
}

#: Action index -> (row change, column change). Same order as Gymnasium's FrozenLake: left, down, right, up.
ACTION_MOVES: tuple[tuple[int, int], ...] = ((0, -1), (1, 0), (0, 1), (-1, 0))
ACTION_NAMES: tuple[str, ...] = ("left", "down", "right", "up")

#: The default layout (row 0 at the top). The start is 15 moves from the goal and a trap-free shortest path
#: exists, so with the rewards of :class:`GridRewards` the optimal return is 14 * (-1) + 10 = -4, as in the
#: report. Every obstructed site is at least 12 moves from the start, so ending the episode there (return
#: at most -11) never beats the goal; they sit on the goal's side, where they do not lure learners early.
DEFAULT_LAYOUT: tuple[str, ...] = (
    "...O......",
    ".......G.O",
    "....XO....",
    "..X....XO.",
    "..X..X....",
    "......X..O",
    ".XX..X....",
    "....X..X..",
    ".X........",
    "S...X.....",
)


@dataclass(frozen=True)
class GridRewards:
    """Reward for the step that ends in a site of each type (report §2.1.7).

    The reward of a step depends only on the site the agent is in after the step, as in the report's
    afterstate remark (footnote 4); a move that would leave the grid keeps the agent in place and is
    charged for the site it stays in.

    :param move: reward for ending a step on an empty (or the start) site.
    :param trap: reward for ending a step on a trap; the episode goes on.
    :param goal: reward for entering the goal; the episode ends.
    :param obstructed: reward for entering an obstructed site; the episode ends.
    """

    move: float = -1.0
    trap: float = -6.0
    goal: float = 10.0
    obstructed: float = 0.0

    def for_cell(self, cell: Cell) -> float:
        """Reward for ending a step in a site of type ``cell``.

        :param cell: the site type.
        :return: the reward.
        """
        return {
            Cell.EMPTY: self.move,
            Cell.START: self.move,
            Cell.TRAP: self.trap,
            Cell.GOAL: self.goal,
            Cell.OBSTRUCTED: self.obstructed,
        }[cell]


def parse_layout(layout: Sequence[str]) -> np.ndarray:
    """Turn rows of layout characters into an ``(H, W)`` array of :class:`Cell` codes.

    :param layout: equal-length strings over :data:`CELL_CHARS`, row 0 at the top; exactly one ``S`` and
        at least one ``G``.
    :return: ``[H x W]`` integer array of :class:`Cell` values.
    :raises ValueError: for an empty or ragged layout, an unknown character or a wrong start/goal count.
    """
    if isinstance(layout, str) or len(layout) == 0:
        raise ValueError("layout must be a non-empty sequence of row strings, e.g. DEFAULT_LAYOUT")
    widths = {len(row) for row in layout}
    if len(widths) != 1 or 0 in widths:
        raise ValueError(f"layout rows must be non-empty and of equal length, got lengths {sorted(widths)}")
    try:
        cells = np.array([[CELL_CHARS[ch] for ch in row] for row in layout], dtype=np.int64)
    except KeyError as e:
        raise ValueError(f"unknown layout character {e.args[0]!r}; use one of {''.join(CELL_CHARS)}") from e
    n_start = int(np.sum(cells == Cell.START))
    if n_start != 1:
        raise ValueError(f"layout needs exactly one start 'S', found {n_start}")
    if not np.any(cells == Cell.GOAL):
        raise ValueError("layout needs at least one goal 'G'")
    return cells


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class GridWorldModel:
    """Deterministic tabular MDP of a gridworld: states are sites, numbered ``row * n_cols + col``.

    Terminal sites (goal and obstructed) are absorbing with zero reward in the tables, which plays the role
    of the report's fictitious terminal state.

    :param cells: ``[H x W]`` array of :class:`Cell` codes (see :func:`parse_layout`).
    :param rewards: reward per site type.
    """

    cells: np.ndarray
    rewards: GridRewards = field(default_factory=GridRewards)
    #: ``[S x A]`` index of the next state.
    next_state: np.ndarray = field(init=False, repr=False)
    #: ``[S x A]`` reward of the transition.
    reward: np.ndarray = field(init=False, repr=False)
    #: ``[S]`` True for goal and obstructed sites.
    terminal: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        cells = _frozen(np.array(self.cells, dtype=np.int64, copy=True))
        if cells.ndim != 2:
            raise ValueError(f"cells must be a 2-D array, got shape {cells.shape}")
        if not np.isin(cells, list(Cell)).all():
            raise ValueError(f"cells must hold Cell codes {[int(c) for c in Cell]}, got {np.unique(cells)}")
        if int(np.sum(cells == Cell.START)) != 1:
            raise ValueError(f"cells need exactly one START site, found {int(np.sum(cells == Cell.START))}")
        object.__setattr__(self, "cells", cells)
        next_state, reward, terminal = self._build_tables(cells, self.rewards)
        object.__setattr__(self, "next_state", _frozen(next_state))
        object.__setattr__(self, "reward", _frozen(reward))
        object.__setattr__(self, "terminal", _frozen(terminal))

    @classmethod
    def from_layout(
        cls, layout: Sequence[str] = DEFAULT_LAYOUT, rewards: GridRewards | None = None
    ) -> GridWorldModel:
        """Build the model from layout strings.

        :param layout: rows of layout characters (see :func:`parse_layout`).
        :param rewards: reward per site type; the report's values by default.
        :return: the model.
        """
        return cls(parse_layout(layout), rewards if rewards is not None else GridRewards())

    @staticmethod
    def _build_tables(cells: np.ndarray, rewards: GridRewards) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n_rows, n_cols = cells.shape
        n_states, n_actions = n_rows * n_cols, len(ACTION_MOVES)
        flat = cells.ravel()
        terminal = np.isin(flat, (Cell.GOAL, Cell.OBSTRUCTED))
        next_state = np.empty((n_states, n_actions), dtype=np.int64)
        reward = np.empty((n_states, n_actions), dtype=np.float64)
        for state in range(n_states):
            row, col = divmod(state, n_cols)
            for action, (d_row, d_col) in enumerate(ACTION_MOVES):
                if terminal[state]:
                    next_state[state, action], reward[state, action] = state, 0.0
                    continue
                # Moving off the grid keeps the agent where it is.
                new_row = min(max(row + d_row, 0), n_rows - 1)
                new_col = min(max(col + d_col, 0), n_cols - 1)
                target = new_row * n_cols + new_col
                next_state[state, action] = target
                reward[state, action] = rewards.for_cell(Cell(flat[target]))
        return next_state, reward, terminal

    @property
    def shape(self) -> tuple[int, int]:
        """``(n_rows, n_cols)`` of the grid."""
        return (int(self.cells.shape[0]), int(self.cells.shape[1]))

    @property
    def n_states(self) -> int:
        """Number of sites ``S``."""
        return int(self.cells.size)

    @property
    def n_actions(self) -> int:
        """Number of actions ``A`` (4)."""
        return len(ACTION_MOVES)

    @property
    def start_state(self) -> int:
        """Index of the start site."""
        return int(np.flatnonzero(self.cells.ravel() == Cell.START)[0])

    def to_row_col(self, state: int) -> tuple[int, int]:
        """Row and column of a state index.

        :param state: state index in ``[0, S)``.
        :return: ``(row, col)``.
        """
        return divmod(int(state), self.shape[1])


class GridWorldEnv(gym.Env[np.int64, np.int64]):
    """## Description

    The gridworld of the report's §2.1.7 (Figures 2 and 3): a 10x10 grid whose sites are empty, traps or
    obstructed, with a start and a goal. The agent knows its site exactly.

    ## Action Space

    ``Discrete(4)``: 0 left, 1 down, 2 right, 3 up (row 0 is the top row). A move off the grid keeps the
    agent in place.

    ## Observation Space

    ``Discrete(H * W)``: the site index ``row * W + col``.

    ## Rewards

    The reward of a step is set by the site the agent ends it in: -1 for an empty site (including staying in
    place at the border), -6 for a trap (the episode goes on), +10 for the goal, 0 for an obstructed site.
    With the default layout the best return is -4 (14 moves at -1, then +10 for the goal).

    ## Starting State

    The ``S`` site; the start is deterministic.

    ## Episode End

    - Termination: the agent enters the goal or an obstructed site.
    - Truncation: ``max_episode_steps`` steps (default 100), so that random policies end.

    ## Arguments

    | Parameter | Type | Default | Description |
    |---|---|---|---|
    | ``layout`` | ``Sequence[str]`` | ``DEFAULT_LAYOUT`` | rows over ``.SGXO`` |
    | ``rewards`` | ``GridRewards \\| None`` | report values | reward per site type |
    | ``max_episode_steps`` | ``int`` | 100 | truncation length |
    | ``render_mode`` | ``str \\| None`` | ``None`` | ``"ansi"`` or ``None`` |

    ## Version History

    - v0: initial version.

    :param layout: rows of layout characters (see :func:`parse_layout`).
    :param rewards: reward per site type; the report's values by default.
    :param max_episode_steps: number of steps after which the episode is truncated (positive).
    :param render_mode: ``"ansi"`` to render the grid as text, or ``None``.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(
        self,
        layout: Sequence[str] = DEFAULT_LAYOUT,
        rewards: GridRewards | None = None,
        max_episode_steps: int = 100,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int | np.integer):
            raise ValueError(f"max_episode_steps must be an int, got {max_episode_steps!r}")
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be positive, got {max_episode_steps}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.model = GridWorldModel.from_layout(layout, rewards)
        self.max_episode_steps = int(max_episode_steps)
        self.render_mode = render_mode
        self.observation_space = spaces.Discrete(self.model.n_states)
        self.action_space = spaces.Discrete(self.model.n_actions)
        self._state = self.model.start_state
        self._elapsed_steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.int64, dict]:
        """Put the agent on the start site.

        :param seed: seed for ``self.np_random`` (the dynamics are deterministic; kept for the API).
        :param options: unused.
        :return: the start observation and an info dict.
        """
        super().reset(seed=seed)
        self._state = self.model.start_state
        self._elapsed_steps = 0
        return np.int64(self._state), self._info()

    def step(self, action: int | np.integer) -> tuple[np.int64, float, bool, bool, dict]:
        """Move one site.

        :param action: 0 left, 1 down, 2 right, 3 up.
        :return: observation, reward, terminated, truncated, info (``cell`` type of the new site).
        :raises ValueError: for an action outside the action space.
        """
        if (
            isinstance(action, bool)
            or not isinstance(action, int | np.integer)
            or not 0 <= action < self.model.n_actions
        ):
            raise ValueError(f"action must be an int in [0, {self.model.n_actions}), got {action!r}")
        reward = float(self.model.reward[self._state, action])
        self._state = int(self.model.next_state[self._state, action])
        self._elapsed_steps += 1
        terminated = bool(self.model.terminal[self._state])
        truncated = not terminated and self._elapsed_steps >= self.max_episode_steps
        return np.int64(self._state), reward, terminated, truncated, self._info()

    def render(self) -> str | None:
        """Text picture of the grid with the agent as ``A`` (``render_mode="ansi"``).

        :return: the picture, or None without a render mode.
        """
        if self.render_mode is None:
            return None
        chars = {cell: ch for ch, cell in CELL_CHARS.items()}
        rows = [[chars[Cell(c)] for c in row] for row in self.model.cells]
        row, col = self.model.to_row_col(self._state)
        rows[row][col] = "A"
        return "\n".join("".join(r) for r in rows) + "\n"

    def _info(self) -> dict[str, Any]:
        row, col = self.model.to_row_col(self._state)
        return {"cell": Cell(int(self.model.cells[row, col])).name.lower(), "row": row, "col": col}
