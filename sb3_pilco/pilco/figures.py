"""Diagnostic figures of PILCO's last trial, logged to TensorBoard as SB3 ``Figure`` objects.

* :func:`cost_figure`: predicted immediate cost ``E[c(x_t)] ± 2 std`` over the planning horizon against the
  real cost along the flown trajectory (report Fig. 20 and Fig. 23).
* :func:`nlpd_figure`: NLPD of each observed transition under the dynamics GP, with the optimal-NLPD mean and
  its 2σ band (report Fig. 24; :func:`~sb3_pilco.pilco.data_selection.optimal_nlpd`).

matplotlib is imported lazily and pyplot is not used (no backend or window is touched); both return a
``matplotlib.figure.Figure`` that the caller wraps in ``stable_baselines3.common.logger.Figure``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["cost_figure", "nlpd_figure"]


def _new_figure() -> tuple[Any, Any]:
    try:
        from matplotlib.figure import Figure
    except ImportError as err:  # pragma: no cover - matplotlib is a dependency
        raise ImportError("PILCO's TensorBoard figures need matplotlib: pip install matplotlib") from err
    fig = Figure(figsize=(6.0, 3.5), dpi=80)
    ax = fig.add_subplot(1, 1, 1)
    return fig, ax


def cost_figure(
    pred_mean: np.ndarray, pred_std: np.ndarray, real_cost: np.ndarray, *, title: str = ""
) -> Any:
    """Predicted vs real immediate cost along the last trial.

    :param pred_mean: ``(H,)`` predicted ``E[c(x_t)]``, t = 1..H.
    :param pred_std: ``(H,)`` predicted std of ``c(x_t)``.
    :param real_cost: ``(T,)`` cost of the observed states x_1..x_T of the flight.
    """
    fig, ax = _new_figure()
    horizon = len(pred_mean)
    t_pred = np.arange(1, horizon + 1)
    ax.fill_between(
        t_pred, pred_mean - 2 * pred_std, pred_mean + 2 * pred_std, alpha=0.25, label="predicted ±2σ"
    )
    ax.plot(t_pred, pred_mean, label="predicted E[c]")
    t_real = np.arange(1, len(real_cost) + 1)
    shown = min(len(real_cost), max(3 * horizon, horizon + 20))
    ax.plot(t_real[:shown], real_cost[:shown], "k.-", markersize=3, label="real cost")
    ax.axvline(horizon, color="grey", linestyle=":", linewidth=1)
    return _finish(fig, ax, "immediate cost", title or "predicted vs real cost (last trial)")


def nlpd_figure(
    nlpd: np.ndarray, optimal_mean: np.ndarray, optimal_std: np.ndarray, *, title: str = ""
) -> Any:
    """NLPD along the last trial, with the optimal-NLPD 95% band.

    :param nlpd: ``(T,)`` NLPD of each observed transition.
    :param optimal_mean: ``(T,)`` mean NLPD of a sample of the model's own predictive distribution.
    :param optimal_std: ``(T,)`` its std.
    """
    fig, ax = _new_figure()
    t = np.arange(len(nlpd))
    ax.fill_between(t, optimal_mean - 2 * optimal_std, optimal_mean + 2 * optimal_std, color="red", alpha=0.2)
    ax.plot(t, optimal_mean, color="red", label="optimal NLPD (±2σ)")
    ax.plot(t, nlpd, "k-", linewidth=0.8, label="NLPD")
    return _finish(fig, ax, "NLPD", title or "NLPD along the last trial")


def _finish(fig: Any, ax: Any, ylabel: str, title: str) -> Any:
    """Label the axes (time, ``ylabel``), set the title and the legend, tighten the layout; return ``fig``."""
    ax.set_xlabel("time step t")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    return fig
