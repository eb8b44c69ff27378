"""L-BFGS with a strong-Wolfe line search, guarded against NaN/inf objectives and failed factorisations.

One loop serves both optimisations of PILCO: the GP hyperparameters (:func:`sb3_pilco.models.train_gp`,
``gp/train.m``) and the policy parameters (:func:`sb3_pilco.pilco.optimise.minimise_lbfgs`,
``base/learnPolicy.m``). pilco-matlab uses ``util/minimize.m`` (BFGS with a line-search budget) for both;
here ``torch.optim.LBFGS(line_search_fn="strong_wolfe")`` plays that role.

Each evaluation of the objective is guarded. An evaluation *fails* when the objective raises one of the
exceptions in ``catch`` (by default :class:`~sb3_pilco.common.warnings.PILCONumericalError`, a Cholesky that
failed even with jitter), or when the objective or its gradient is not finite. What a failure does:

* ``back_off=False``: the run stops at once (:attr:`LBFGSRun.failure` says why). The GP fit then restarts
  from the best point with Adam.
* ``back_off=True``: once a finite point has been seen, the failure is reported to L-BFGS as a very high
  objective, ``10·|best| + 1e6``, with a zero gradient, so the strong-Wolfe search backtracks from the step
  that made the objective diverge. A failure before any finite point still stops the run. The policy
  optimisation then perturbs the start and runs again.

With ``scales``, L-BFGS works in the coordinates ``z = θ · scale`` (elementwise, one positive tensor per
parameter) instead of ``θ``: a diagonal change of variables, so that a unit step moves each parameter by
``1/scale`` (e.g. a policy gain by one action unit per input standard deviation). The objective is still
evaluated at ``θ = z / scale``; only the geometry of the search changes (the quasi-Newton start ``H_0 = γ I``
and the first step act on comparable coordinates). The scales are rounded to powers of two, so that
``θ → z → θ`` is exact: the first evaluation is at the start itself, and a run leaves no rounding behind.
Without ``scales`` the parameters are optimised as they are.

The lowest finite objective seen and its parameters are kept across runs (:attr:`GuardedLBFGS.best_value`,
:meth:`GuardedLBFGS.restore_best`); the parameters are not restored automatically.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import torch

from sb3_pilco.common.warnings import PILCONumericalError

__all__ = [
    "GuardedLBFGS",
    "LBFGSRun",
    "NonFiniteObjective",
    "failure_cause",
    "listed_causes",
    "stall_point",
    "stall_reached",
]


class _Stalled(Exception):
    """Raised inside the closure when the stall rule fires; ends the run as converged."""


class NonFiniteObjective(ArithmeticError):
    """An evaluation of the objective failed (NaN/inf value or gradient, or a guarded exception).

    Raised inside the L-BFGS closure to stop a run; :meth:`GuardedLBFGS.run` catches it and returns it as
    :attr:`LBFGSRun.failure`. Its message names the cause (the original exception is its ``__cause__``).
    """


@dataclass(frozen=True)
class LBFGSRun:
    """Outcome of one :meth:`GuardedLBFGS.run`.

    :param iterations: L-BFGS iterations of this run (torch's ``n_iter``; each is one line search).
    :param failure: the failure that stopped the run, or None when L-BFGS ended by itself (tolerance reached
        or budget spent) or the stall rule stopped it.
    :param stalled: the stall rule stopped the run (see :class:`GuardedLBFGS`).
    """

    iterations: int
    failure: NonFiniteObjective | None
    stalled: bool = False


class GuardedLBFGS:
    """Minimise a scalar objective over ``params`` in place by strong-Wolfe L-BFGS, guarding each evaluation.

    The counters and the best point persist over several :meth:`run` calls (restarts).

    :param objective: recomputes the differentiable objective from the current ``params``; a tensor with
        more than one element is summed (e.g. ``E`` independent GP objectives).
    :param params: the parameters to optimise (leaf tensors with ``requires_grad``); non-empty.
    :param lr: L-BFGS step size (1 is natural with the strong-Wolfe line search).
    :param history_size: L-BFGS memory (torch's default 100).
    :param tolerance_grad: stop when the largest gradient entry is below this (torch's default 1e-7).
    :param tolerance_change: stop when the objective or the step changes less than this (torch's default
        1e-9).
    :param back_off: answer a failure after a finite point with a high objective and a zero gradient instead
        of stopping (see the module notes).
    :param catch: exception types from ``objective`` that count as a failure; others propagate.
    :param name: the objective's name in failure messages (e.g. ``"J"``).
    :param stall_evals: with ``stall_rtol``, the stall rule: stop once the best objective has improved by
        at most ``stall_rtol · |best|`` over the last ``stall_evals`` finite evaluations. None: no such rule
        (L-BFGS runs until its tolerances or its budget stop it).
    :param stall_rtol: the relative improvement that counts as none (see ``stall_evals``).
    :param scales: one positive, finite tensor per parameter, broadcastable to it: L-BFGS searches over
        ``z = θ · scale``, each scale rounded to a power of two (see the module notes); None: over ``θ``.
    :raises ValueError: if ``params`` is empty, the stall rule is malformed, or a scale does not fit its
        parameter or is not positive and finite.
    """

    def __init__(
        self,
        objective: Callable[[], torch.Tensor],
        params: Sequence[torch.Tensor],
        *,
        lr: float = 1.0,
        history_size: int = 100,
        tolerance_grad: float = 1e-7,
        tolerance_change: float = 1e-9,
        back_off: bool = False,
        catch: tuple[type[Exception], ...] = (PILCONumericalError,),
        name: str = "the objective",
        stall_evals: int | None = None,
        stall_rtol: float = 0.0,
        scales: Sequence[torch.Tensor] | None = None,
    ) -> None:
        self.params = list(params)
        if not self.params:
            raise ValueError("GuardedLBFGS needs at least one parameter to optimise")
        self.scales = None if scales is None else _checked_scales(self.params, scales)
        #: what torch's L-BFGS moves: ``params`` themselves, or the scaled coordinates of the current run
        self._coords: list[torch.Tensor] = self.params
        if stall_evals is not None and (int(stall_evals) < 1 or not stall_rtol >= 0.0):
            raise ValueError(
                f"the stall rule needs stall_evals >= 1 and stall_rtol >= 0, got {stall_evals}, {stall_rtol}"
            )
        self.stall_evals = None if stall_evals is None else int(stall_evals)
        self.stall_rtol = float(stall_rtol)
        self.objective = objective
        self.lr = lr
        self.history_size = history_size
        self.tolerance_grad = tolerance_grad
        self.tolerance_change = tolerance_change
        self.back_off = back_off
        self.catch = catch
        self.name = name
        #: lowest finite objective seen (inf before the first finite evaluation)
        self.best_value = math.inf
        #: the parameters at :attr:`best_value` (the start until a finite evaluation)
        self.best_params = [p.detach().clone() for p in self.params]
        #: first finite objective (NaN until one was seen)
        self.initial_value = math.nan
        #: gradient norm at :attr:`best_value` (NaN until a finite evaluation)
        self.grad_norm = math.nan
        #: calls of ``objective``, failed ones included
        self.attempts = 0
        #: finite evaluations (value and gradient)
        self.evaluations = 0
        #: failures answered by backing off (``back_off=True``); the failure that stops a run is not counted
        self.failed_evaluations = 0
        #: why those evaluations failed: the cause's text (:func:`failure_cause`) and how often
        self.failure_causes: Counter[str] = Counter()
        #: the objective at every finite evaluation, in order (the best so far is its running minimum)
        self.values: list[float] = []

    def run(self, *, max_iter: int, max_eval: int) -> LBFGSRun:
        """One L-BFGS run from the current parameters, with a fresh L-BFGS memory.

        :param max_iter: iteration budget of this run.
        :param max_eval: budget of closure calls of this run (torch's ``max_eval``).
        :return: the iterations done and the failure that stopped the run, if any.
        """
        if self.scales is not None:
            self._coords = [
                (p.detach() * s).requires_grad_(True) for p, s in zip(self.params, self.scales, strict=True)
            ]
        optimiser = torch.optim.LBFGS(
            self._coords,
            lr=self.lr,
            max_iter=max_iter,
            max_eval=max_eval,
            tolerance_grad=self.tolerance_grad,
            tolerance_change=self.tolerance_change,
            history_size=self.history_size,
            line_search_fn="strong_wolfe",
        )
        failure: NonFiniteObjective | None = None
        stalled = False
        try:
            optimiser.step(self._closure)
        except NonFiniteObjective as err:
            failure = err
        except _Stalled:
            stalled = True
        iterations = int(optimiser.state.get(self._coords[0], {}).get("n_iter", 0))
        return LBFGSRun(iterations, failure, stalled)

    def stalled(self) -> bool:
        """The stall rule (:func:`stall_reached`) on the finite values seen so far."""
        return self.stall_evals is not None and stall_reached(self.values, self.stall_evals, self.stall_rtol)

    def restore_best(self) -> None:
        """Copy the best parameters seen (the start if none was finite) back into ``params``."""
        with torch.no_grad():
            for param, saved in zip(self.params, self.best_params, strict=True):
                param.copy_(saved)

    def _failed(self, err: Exception) -> torch.Tensor:
        """A failed evaluation: stop the run, or back off with a high value and no gradient."""
        if not self.back_off or not math.isfinite(self.best_value):
            raise NonFiniteObjective(str(err)) from err
        self.failed_evaluations += 1
        self.failure_causes[failure_cause(err)] += 1
        for p in (*self.params, *self._coords):
            p.grad = torch.zeros_like(p)
        return torch.tensor(abs(self.best_value) * 10.0 + 1e6, dtype=self.params[0].dtype)

    def _closure(self) -> torch.Tensor:
        if self.scales is not None:
            with torch.no_grad():
                for p, z, s in zip(self.params, self._coords, self.scales, strict=True):
                    p.copy_(z / s)
        for p in self.params:
            p.grad = None
        self.attempts += 1
        try:
            value = self.objective()
        except self.catch as err:
            return self._failed(err)
        if value.ndim != 0:
            value = value.sum()
        if not bool(torch.isfinite(value)):
            return self._failed(NonFiniteObjective(f"{self.name} = {float(value.detach())}"))
        value.backward()
        norm_sq = sum(float((p.grad**2).sum()) for p in self.params if p.grad is not None)
        if not math.isfinite(norm_sq):
            return self._failed(NonFiniteObjective(f"non-finite gradient of {self.name}"))
        if self.scales is not None:
            # dJ/dz = dJ/dθ / scale (θ = z / scale)
            for p, z, s in zip(self.params, self._coords, self.scales, strict=True):
                z.grad = torch.zeros_like(z) if p.grad is None else p.grad / s
        current = float(value.detach())
        if self.evaluations == 0:
            self.initial_value = current
        self.evaluations += 1
        self.values.append(current)
        if current < self.best_value:
            self.best_value = current
            self.best_params = [p.detach().clone() for p in self.params]
            self.grad_norm = math.sqrt(norm_sq)
        if self.stalled():
            raise _Stalled
        return value


def failure_cause(err: BaseException) -> str:
    """The cause of a failed evaluation in one line: the original exception's type and message.

    A :class:`NonFiniteObjective` raised for a guarded exception names that exception (its ``__cause__``);
    one raised for a NaN/inf value or gradient is itself the cause. Long messages are cut to 200 characters.
    """
    cause = err.__cause__ if isinstance(err, NonFiniteObjective) and err.__cause__ is not None else err
    text = next(iter(str(cause).strip().splitlines()), "")
    if len(text) > 200:
        text = text[:197] + "..."
    return f"{type(cause).__name__}: {text}" if text else type(cause).__name__


def listed_causes(counts: Iterable[tuple[str, int]]) -> str:
    """``(cause, count)`` pairs as the warnings list them: ``"3x Cause; 1x Other"``."""
    return "; ".join(f"{count}x {cause}" for cause, count in counts)


def stall_reached(values: Sequence[float], evals: int, rtol: float) -> bool:
    """Whether the best of ``values`` improved by at most ``rtol·|best|`` over its last ``evals`` entries.

    :param values: ``(n,)`` the finite objective values in evaluation order.
    :param evals: the window (``policy_opt_stall[0]``); False while ``n <= evals``.
    :param rtol: the relative improvement that counts as none (``policy_opt_stall[1]``).
    """
    if len(values) <= evals:
        return False
    best = min(values)
    return min(values[:-evals]) - best <= rtol * abs(best)


def stall_point(values: Sequence[float], evals: int, rtol: float) -> int:
    """The number of evaluations after which the stall rule would end a run whose values were ``values``.

    ``len(values)`` if it never fires: replaying a recorded trace (``benchmarks/stall_rules.py``) gives the
    evaluations that a rule would have spent, without running the optimisation again.
    """
    return next((n for n in range(1, len(values) + 1) if stall_reached(values[:n], evals, rtol)), len(values))


def _checked_scales(params: Sequence[torch.Tensor], scales: Sequence[torch.Tensor]) -> list[torch.Tensor]:
    """``scales`` as tensors of their parameters' dtype, after checking their number, shapes and values."""
    scales = list(scales)
    if len(scales) != len(params):
        raise ValueError(
            f"scales needs one tensor per parameter: {len(params)} parameters, {len(scales)} scales"
        )
    out = []
    for i, (param, scale) in enumerate(zip(params, scales, strict=True)):
        scale_t = torch.as_tensor(scale, dtype=param.dtype).detach()
        try:
            fits = torch.broadcast_shapes(scale_t.shape, param.shape) == param.shape
        except RuntimeError:
            fits = False
        if not fits:
            raise ValueError(
                f"scale {i} of shape {tuple(scale_t.shape)} does not broadcast to its parameter's shape "
                f"{tuple(param.shape)}"
            )
        if not bool((torch.isfinite(scale_t) & (scale_t > 0)).all()):
            raise ValueError(f"scale {i} must be positive and finite everywhere")
        # a power of two: multiplying and dividing by it is exact
        out.append(torch.exp2(torch.log2(scale_t).round()).expand(param.shape).clone())
    return out
