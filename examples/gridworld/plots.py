"""The report's Figure 2 (``V*`` as a greyscale map) and Figure 3 (learning curves with 95% bands).

Figures are built with :class:`matplotlib.figure.Figure` directly, so no pyplot backend is needed.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TypedDict

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from examples.gridworld.env import Cell, GridWorldModel

#: Normal quantile of a two-sided 95% interval.
Z_95 = 1.959963984540054


class MarkerStyle(TypedDict, total=False):
    """Keyword arguments of :meth:`matplotlib.axes.Axes.scatter` that draw one site type."""

    marker: str
    s: float
    facecolors: str
    linewidths: float


#: Marker per site type, as in Figure 2: square start, star goal, circles obstructed, crosses traps.
CELL_MARKERS: dict[Cell, MarkerStyle] = {
    Cell.START: {"marker": "s", "s": 420, "facecolors": "none", "linewidths": 2.5},
    Cell.GOAL: {"marker": "*", "s": 420},
    Cell.OBSTRUCTED: {"marker": "o", "s": 260, "facecolors": "none", "linewidths": 2.5},
    Cell.TRAP: {"marker": "x", "s": 200, "linewidths": 2.5},
}

#: Colour per learner name used by :func:`plot_learning_curves` (the report's Figure 3 colours).
LEARNER_COLOURS: dict[str, str] = {
    "ε-greedy SARSA": "tab:blue",
    "softmax MC, pessimistic": "tab:green",
    "softmax MC, optimistic": "tab:red",
}


def mean_and_ci95(returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean over runs and the half-width of its 95% confidence interval (normal approximation).

    .. math:: \\bar G_e \\pm 1.96 \\, s_e / \\sqrt{R}

    :param returns: ``[R x E]`` return of each run and episode, ``R >= 2``.
    :return: ``[E]`` mean and ``[E]`` half-width.
    :raises ValueError: for fewer than two runs or a non-2-D array.
    """
    if returns.ndim != 2 or returns.shape[0] < 2:
        raise ValueError(f"returns must be [R x E] with R >= 2 runs, got shape {returns.shape}")
    mean = returns.mean(axis=0)
    half_width = Z_95 * returns.std(axis=0, ddof=1) / np.sqrt(returns.shape[0])
    return mean, half_width


def _annotate_values(ax: Axes, grid: np.ndarray) -> None:
    low, high = float(grid.min()), float(grid.max())
    middle = 0.5 * (low + high)
    for (row, col), value in np.ndenumerate(grid):
        colour = "black" if value > middle else "white"
        ax.text(col, row + 0.33, f"{value:.0f}", ha="center", va="center", fontsize=7, color=colour)


def plot_value_function(
    model: GridWorldModel, values: np.ndarray, path: str | Path | None = None, annotate: bool = True
) -> Figure:
    """Figure 2: ``V*(s)`` per site in greyscale (white high, black low) with red site-type markers.

    Terminal sites (goal, obstructed) carry ``V* = 0``, the value of the report's fictitious terminal state.

    :param model: the gridworld.
    :param values: ``[S]`` state values.
    :param path: where to save a PNG; not saved when None.
    :param annotate: write each value in its site.
    :return: the figure.
    :raises ValueError: if ``values`` does not have one entry per site.
    """
    if values.shape != (model.n_states,):
        raise ValueError(f"values must have shape ({model.n_states},), got {values.shape}")
    grid = values.reshape(model.shape)
    fig = Figure(figsize=(6.4, 5.6), layout="constrained")
    ax = fig.add_subplot()
    image = ax.imshow(grid, cmap="gray", interpolation="nearest")
    fig.colorbar(image, ax=ax, label="$V^*(s)$")
    for cell, style in CELL_MARKERS.items():
        rows, cols = np.nonzero(model.cells == cell)
        ax.scatter(cols, rows, color="red", label=cell.name.lower(), **style)
    if annotate:
        _annotate_values(ax, grid)
    ax.set_xticks(range(model.shape[1]))
    ax.set_yticks(range(model.shape[0]))
    ax.set_title("Optimal state values $V^*$ (value iteration)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=4, frameon=False, markerscale=0.6)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def plot_learning_curves(
    curves: Mapping[str, np.ndarray],
    optimal_return: float,
    path: str | Path | None = None,
    ylim: tuple[float, float] | None = None,
) -> Figure:
    """Figure 3: mean return per episode with its 95% band for each learner, and the optimal return line.

    :param curves: learner name -> ``[R x E]`` returns (colours from :data:`LEARNER_COLOURS` when known).
    :param optimal_return: return of the optimal policy, drawn as a grey line.
    :param path: where to save a PNG; not saved when None.
    :param ylim: vertical limits; matplotlib's choice when None.
    :return: the figure.
    """
    fig = Figure(figsize=(7.5, 4.8), layout="constrained")
    ax = fig.add_subplot()
    for name, returns in curves.items():
        mean, half_width = mean_and_ci95(returns)
        episodes = np.arange(1, mean.size + 1)
        colour = LEARNER_COLOURS.get(name)
        ax.fill_between(episodes, mean - half_width, mean + half_width, color=colour, alpha=0.3, linewidth=0)
        ax.plot(episodes, mean, color=colour, linewidth=1.0, label=f"{name} ({returns.shape[0]} runs)")
    ax.axhline(optimal_return, color="grey", linewidth=1.5, label=f"optimal return R = {optimal_return:g}")
    ax.set_xlabel("episode")
    ax.set_ylabel("total return of the episode")
    ax.set_title("Mean return per episode with 95% confidence band")
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig
