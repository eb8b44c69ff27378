"""Policy optimisation: L-BFGS with a strong-Wolfe line search on ``J(θ)``, restarting on NaN/inf.

pilco-matlab minimises ``J(θ)`` with ``util/minimize.m`` (BFGS with a line-search budget,
``base/learnPolicy.m``);
here ``torch.optim.LBFGS(line_search_fn="strong_wolfe")`` plays that role and the gradient comes from autograd
through the unrolled moment-matching rollout (``spec/pilco_math.md`` §3(viii)). The parameters are updated in
place and warm-started by the caller (the policy keeps its parameters between trials).

Numerical failures (a NaN/inf objective or gradient, or a Cholesky that fails even with jitter) do not end
the optimisation. A failure at a trial point of the line search is reported to L-BFGS as a very high
objective with a zero gradient, so the strong-Wolfe search backtracks from the step that made the predicted
state distribution diverge (typically an over-long step that makes the policy gains huge); after the
optimisation one :class:`~sb3_pilco.common.warnings.PILCONumericalWarning` gives how many such points failed
and why (:func:`backed_off_message`), and :class:`OptimisationResult` keeps the causes. A failure at the
very first point restores the start (perturbed by ``perturb_std·N(0, 1)``, as MC-PILCO re-initialises "in case
of NaN cost") and restarts L-BFGS, at most ``max_restarts`` times. The best parameters seen are returned.
The guarded loop is :class:`~sb3_pilco.common.lbfgs.GuardedLBFGS`, shared with the GP fit.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from sb3_pilco.common.lbfgs import GuardedLBFGS, listed_causes
from sb3_pilco.common.warnings import PILCONumericalWarning

__all__ = ["OptimisationResult", "backed_off_message", "minimise_lbfgs"]


@dataclass(frozen=True)
class OptimisationResult:
    """What :func:`minimise_lbfgs` did.

    :param best_value: lowest objective seen (the parameters are left at its minimiser).
    :param initial_value: objective at the start (NaN if the first evaluation failed).
    :param iterations: L-BFGS iterations over all restarts.
    :param evaluations: successful objective (+ gradient) evaluations.
    :param restarts: restarts after a numerical failure at the start point.
    :param grad_norm: gradient norm at the best parameters.
    :param failed_evaluations: line-search points where J was not finite or a factorisation failed (backed
        off from).
    :param failure_causes: ``(cause, count)`` of those points, most frequent first
        (:func:`~sb3_pilco.common.lbfgs.failure_cause`).
    :param values: the objective at every finite evaluation, in order (``evaluations`` of them).
    :param seconds: wall-clock seconds of the whole optimisation.
    :param stalled: the stall rule ended it (``stall_evals``).
    """

    best_value: float
    initial_value: float
    iterations: int
    evaluations: int
    restarts: int
    grad_norm: float
    failed_evaluations: int = 0
    failure_causes: tuple[tuple[str, int], ...] = ()
    values: tuple[float, ...] = ()
    seconds: float = 0.0
    stalled: bool = False


def minimise_lbfgs(
    objective: Callable[[], torch.Tensor],
    module: torch.nn.Module,
    *,
    lr: float = 1.0,
    max_iter: int = 50,
    max_evals: int | None = None,
    max_restarts: int = 2,
    perturb_std: float = 0.01,
    history_size: int = 20,
    stall_evals: int | None = None,
    stall_rtol: float = 0.0,
    scales: list[torch.Tensor] | None = None,
) -> OptimisationResult:
    """Minimise a scalar ``objective()`` over the trainable parameters of ``module``, in place.

    The guarded loop is :class:`~sb3_pilco.common.lbfgs.GuardedLBFGS` with ``back_off=True``; this
    function adds the evaluation budget over restarts and the restart policy of the module notes.

    :param objective: recomputes the differentiable scalar objective from the current parameters.
    :param module: owner of the parameters; those with ``requires_grad`` are optimised.
    :param lr: L-BFGS step size (1 is natural with the strong-Wolfe line search).
    :param max_iter: iteration budget (each iteration is one line search, like ``minimize.m``'s length).
    :param max_evals: evaluation budget (default ``1.25·max_iter``, torch's default ratio).
    :param max_restarts: restarts after a numerical failure at the start point.
    :param perturb_std: std of the perturbation when no finite point was found yet.
    :param history_size: L-BFGS memory.
    :param stall_evals: stop once the best J improved by at most ``stall_rtol·|J|`` over this many
        evaluations (:class:`~sb3_pilco.common.lbfgs.GuardedLBFGS`); None runs to the budget.
    :param stall_rtol: the relative improvement that counts as none.
    :param scales: per trainable parameter, L-BFGS searches over ``z = θ · scale``
        (:class:`~sb3_pilco.common.lbfgs.GuardedLBFGS`); None: over ``θ``.
    :return: an :class:`OptimisationResult`; ``module`` holds the best parameters found.
    :raises ValueError: if ``module`` has no trainable parameters.
    """
    start = time.perf_counter()
    params = [p for p in module.parameters() if p.requires_grad]
    if not params:
        raise ValueError("the policy has no trainable parameters")
    eval_budget = int(max_evals) if max_evals is not None else max(1, int(1.25 * max_iter))
    lbfgs = GuardedLBFGS(
        objective,
        params,
        lr=lr,
        history_size=history_size,
        back_off=True,
        name="J",
        stall_evals=stall_evals,
        stall_rtol=stall_rtol,
        scales=scales,
    )
    stalled = False

    iterations = 0
    restarts = 0
    iters_left = int(max_iter)
    while iters_left > 0 and lbfgs.evaluations < eval_budget:
        run = lbfgs.run(max_iter=iters_left, max_eval=max(1, eval_budget - lbfgs.evaluations))
        iterations += run.iterations
        stalled = run.stalled
        if run.failure is None:
            break
        err = run.failure
        iters_left -= max(run.iterations, 1)
        restarts += 1
        if restarts > max_restarts:
            warnings.warn(
                f"policy optimisation stopped after a numerical failure ({err}); keeping the best "
                "parameters found",
                PILCONumericalWarning,
                stacklevel=2,
            )
            break
        warnings.warn(
            f"policy optimisation hit a numerical failure ({err}); restarting L-BFGS from the best "
            f"parameters found (restart {restarts} of {max_restarts})",
            PILCONumericalWarning,
            stacklevel=2,
        )
        lbfgs.restore_best()
        if not np.isfinite(lbfgs.best_value):
            with torch.no_grad():
                for p in params:
                    p.add_(perturb_std * torch.randn_like(p))
    lbfgs.restore_best()
    causes = tuple(lbfgs.failure_causes.most_common())
    if causes:
        warnings.warn(
            backed_off_message(lbfgs.failed_evaluations, lbfgs.attempts, causes),
            PILCONumericalWarning,
            stacklevel=2,
        )
    return OptimisationResult(
        best_value=lbfgs.best_value,
        initial_value=lbfgs.initial_value,
        iterations=iterations,
        evaluations=lbfgs.evaluations,
        restarts=restarts,
        grad_norm=lbfgs.grad_norm,
        failed_evaluations=lbfgs.failed_evaluations,
        failure_causes=causes,
        values=tuple(lbfgs.values),
        seconds=time.perf_counter() - start,
        stalled=stalled,
    )


def backed_off_message(failed: int, attempts: int, causes: tuple[tuple[str, int], ...]) -> str:
    """The warning for line-search points that failed and were backed off from (module notes)."""
    return (
        f"policy optimisation: {failed} of {attempts} evaluations of J failed ({listed_causes(causes)}); "
        "each was a trial point of the line search, which backtracked to a shorter step, so the result is "
        "the best finite J found. Frequent failures mean that long steps take the predicted states far from "
        "the data"
    )
