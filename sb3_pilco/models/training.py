r"""Maximum-marginal-likelihood training of the PILCO GPs with the hypCurb penalty and SNR control.

Objective per output a (``gp/train.m`` with ``gp/hypCurb.m``; ``spec/pilco_math.md`` §3(vii)-(viii)):

.. math::

    L_a(\theta_a) = -\log p(y_a \mid X, \theta_a)
        + \sum_d \Big(\frac{\log \ell_{a,d} - \log s_d}{\log \mathrm{ls}}\Big)^p
        + \Big(\frac{\log \sigma_{f,a} - \log \sigma_{\varepsilon,a}}{\log \mathrm{snr}}\Big)^p,

with ``s_d`` the std of input d, ``p = 30``, ``snr = 1000``, ``ls = 100``. The outputs share no
parameters, so the objective separates; by default each output is optimised on its own (as MATLAB's
column-by-column loop and the report's §4.3.1 per-output training), which also gives per-output
iteration counts and timings. Optimiser: torch L-BFGS with a strong-Wolfe line search (MATLAB's
``minimize.m`` is BFGS with a line-search budget, ``trainOpt = [300 300]`` for the helicopter); if it
produces NaN/inf or a failed factorisation, the start point is restored and Adam is run instead.

SNR control (report §4.3.1; ``spec/pilco_math.md`` §7, ``pmediano/helicopterRL``): an output whose
σ_f/σ_ε exceeds the threshold gets zero-mean Gaussian noise of 1 % of its target std added to its targets
and is retrained alone; the fraction doubles per round while the SNR is still above the threshold.
"""

from __future__ import annotations

import math
import time
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from linear_operator.utils.errors import NotPSDError

from sb3_pilco.common.lbfgs import GuardedLBFGS, failure_cause, listed_causes
from sb3_pilco.common.numerics import DTYPE, get_settings
from sb3_pilco.common.warnings import PILCOInputWarning, PILCONumericalError, PILCONumericalWarning
from sb3_pilco.models._validation import safe_std
from sb3_pilco.models.gp import DynamicsGP

#: Noise added by the SNR control, as a fraction of the target std (``pmediano/helicopterRL``,
#: ``helicopter/trainHelicopterModel.m``: "1 %"; ``spec/pilco_math.md`` §7).
DEFAULT_NOISE_FRACTION = 0.01


#: L-BFGS stopping tolerances on the N-normalised objective (torch's tolerance_grad, tolerance_change).
_TOLERANCE_GRAD = 1e-5
_TOLERANCE_CHANGE = 1e-9


def hyp_curb_penalty(
    lengthscales: torch.Tensor,
    signal_var: torch.Tensor,
    noise_var: torch.Tensor,
    input_std: torch.Tensor,
    *,
    snr: float | None = None,
    ls: float | None = None,
    power: int | None = None,
) -> torch.Tensor:
    r"""The hypCurb penalty per output (``gp/hypCurb.m``): a soft box on log-lengthscales and log-SNR.

    .. math::

        \sum_d \Big(\frac{\log \ell_d - \log s_d}{\log \mathrm{ls}}\Big)^p
        + \Big(\frac{\log \sigma_f - \log \sigma_\varepsilon}{\log \mathrm{snr}}\Big)^p

    Essentially flat while ``|log ℓ_d − log s_d| < log ls`` and ``|log SNR| < log snr``, then a steep wall
    (p is even, so it also curbs SNR < 1/snr and lengthscales far below s_d). Its gradient in log ℓ_d is
    ``p (log ℓ_d − log s_d)^{p−1} / log(ls)^p``. Differentiable.

    :param lengthscales: ``E x F`` ℓ.
    :param signal_var: ``E`` σ_f².
    :param noise_var: ``E`` σ_ε².
    :param input_std: ``F`` std of each input, ``s`` (``gp/train.m`` uses ``std(inputs)``).
    :param snr: SNR scale; default ``curb_snr`` (1000, ``gp/train.m``).
    :param ls: lengthscale scale; default ``curb_ls`` (100, ``gp/train.m``).
    :param power: even exponent p; default ``curb_power`` (30, ``gp/hypCurb.m``).
    :return: ``E`` penalty values.
    """
    settings = get_settings()
    snr = settings.curb_snr if snr is None else snr
    ls = settings.curb_ls if ls is None else ls
    power = settings.curb_power if power is None else power
    if snr <= 1.0 or ls <= 1.0:
        raise ValueError(f"hypCurb scales must exceed 1, got snr={snr}, ls={ls}")
    log_ratio_ls = (lengthscales.log() - input_std.log()) / math.log(ls)
    log_snr = 0.5 * (signal_var.log() - noise_var.log()) / math.log(snr)
    return log_ratio_ls.pow(power).sum(-1) + log_snr.pow(power)


@dataclass(frozen=True)
class GPTrainingReport:
    """What :func:`train_gp` did, per output (arrays of length E, in output order).

    :param nlml: final negative log marginal likelihood, summed over the N points, without the penalty.
    :param penalty: final hypCurb penalty.
    :param snr: final signal-to-noise ratio σ_f/σ_ε.
    :param signal_var: final σ_f².
    :param noise_var: final σ_ε².
    :param lengthscales: ``E x F`` final lengthscales.
    :param iterations: L-BFGS iterations (line searches), over restarts and SNR retrains.
    :param evaluations: objective evaluations (L-BFGS and Adam).
    :param seconds: wall time spent on the output (in joint mode, the shared time).
    :param fallback: whether Adam replaced L-BFGS at least once.
    :param noise_added: whether the SNR control added noise to the output's targets.
    :param snr_before_noise: SNR before noise was added (equal to ``snr`` when none was).
    :param noise_fraction: std of the added noise as a fraction of the target std (0 if none).
    :param noise_std: std of the added noise (0 if none).
    :param noise_rounds: retraining rounds of the SNR control.
    :param total_seconds: wall time of the whole call.
    :param messages: warnings emitted (SNR control, sanity checks), in order.
    """

    nlml: np.ndarray
    penalty: np.ndarray
    snr: np.ndarray
    signal_var: np.ndarray
    noise_var: np.ndarray
    lengthscales: np.ndarray
    iterations: np.ndarray
    evaluations: np.ndarray
    seconds: np.ndarray
    fallback: np.ndarray
    noise_added: np.ndarray
    snr_before_noise: np.ndarray
    noise_fraction: np.ndarray
    noise_std: np.ndarray
    noise_rounds: np.ndarray
    total_seconds: float
    messages: tuple[str, ...] = field(default=())

    @property
    def num_outputs(self) -> int:
        """E."""
        return int(self.nlml.shape[0])

    @property
    def outputs_with_noise(self) -> tuple[int, ...]:
        """Indices of the outputs whose targets received noise."""
        return tuple(int(i) for i in np.flatnonzero(self.noise_added))

    def log_dict(self) -> dict[str, float]:
        """Scalars for SB3's logger (``spec/sb3_contract.md`` §5.6 ``train/gp_*`` keys)."""
        out = {
            "train/gp_neg_log_marglik": float(self.nlml.sum()),
            "train/gp_noise_std_mean": float(np.sqrt(self.noise_var).mean()),
            "train/gp_lengthscale_mean": float(self.lengthscales.mean()),
            "train/gp_snr_max": float(self.snr.max()),
            "train/gp_n_noise_added": float(self.noise_added.sum()),
            "train/gp_n_fallback": float(self.fallback.sum()),
            "train/gp_iterations": float(self.iterations.sum()),
            "time/model_fit_s": float(self.total_seconds),
        }
        out.update({f"train/gp_nlml_d{a}": float(v) for a, v in enumerate(self.nlml)})
        return out


@dataclass
class _FitStats:
    """Mutable per-output counters (internal)."""

    iterations: int = 0
    evaluations: int = 0
    seconds: float = 0.0
    fallback: bool = False
    #: why L-BFGS stopped early, once per fallback (:func:`~sb3_pilco.common.lbfgs.failure_cause`)
    fallback_causes: list[str] = field(default_factory=list)


#: Exceptions of a failed factorisation; the objective is treated as non-finite when one is raised.
_FACTORISATION_ERRORS = (NotPSDError, PILCONumericalError, torch.linalg.LinAlgError)


def _objective(model: DynamicsGP, input_std: torch.Tensor) -> torch.Tensor:
    """``E`` penalised objective per output, divided by N (the optimum is unchanged)."""
    lengthscales, signal_var, noise_var = model._hyperparameters()
    penalty = hyp_curb_penalty(lengthscales, signal_var, noise_var, input_std)
    return (model.negative_log_marginal_likelihood() + penalty) / model.num_data


def _safe_objective(model: DynamicsGP, input_std: torch.Tensor) -> torch.Tensor | None:
    """The objective, or None when it is not finite or a factorisation failed."""
    try:
        value = _objective(model, input_std)
    except _FACTORISATION_ERRORS:
        return None
    return value if bool(torch.isfinite(value).all()) else None


def _run_lbfgs(
    model: DynamicsGP, params: list[torch.nn.Parameter], input_std: torch.Tensor, max_iter: int
) -> tuple[int, int, str | None]:
    """Minimise the summed objective with :class:`~sb3_pilco.common.lbfgs.GuardedLBFGS` (strong Wolfe).

    On NaN/inf or a failed factorisation the run stops and the best finite point seen is restored.

    :return: ``(iterations, evaluations, failure)``; ``failure`` names the cause when the run was stopped
        that way (None: it ended by itself).
    """
    lbfgs = GuardedLBFGS(
        lambda: _objective(model, input_std),
        params,
        lr=1.0,
        history_size=50,
        tolerance_grad=_TOLERANCE_GRAD,
        tolerance_change=_TOLERANCE_CHANGE,
        catch=_FACTORISATION_ERRORS,
        name="the GP objective",
    )
    run = lbfgs.run(max_iter=max_iter, max_eval=int(max_iter * 2))
    failure = None if run.failure is None else failure_cause(run.failure)
    if failure is None and not all(bool(torch.isfinite(p).all()) for p in params):
        failure = "non-finite hyperparameters"
    if failure is not None:
        lbfgs.restore_best()
    return run.iterations, lbfgs.attempts, failure


def _run_adam(
    model: DynamicsGP, params: list[torch.nn.Parameter], input_std: torch.Tensor, steps: int, lr: float
) -> int:
    """Adam on the raw (log) parameters, keeping the best finite point. Return the evaluations."""
    optimizer = torch.optim.Adam(params, lr=lr)
    best_loss = math.inf
    best = [p.detach().clone() for p in params]
    evaluations = 0
    for _ in range(steps):
        optimizer.zero_grad()
        value = _safe_objective(model, input_std)
        evaluations += 1
        if value is None:
            with torch.no_grad():
                for param, saved in zip(params, best, strict=True):
                    param.copy_(saved)
            for group in optimizer.param_groups:
                group["lr"] *= 0.5
            if optimizer.param_groups[0]["lr"] < lr * 1e-3:
                break
            continue
        loss = value.sum()
        if float(loss.detach()) < best_loss:
            best_loss = float(loss.detach())
            best = [p.detach().clone() for p in params]
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        for param, saved in zip(params, best, strict=True):
            param.copy_(saved)
    return evaluations


def _fit(
    model: DynamicsGP,
    *,
    max_iter: int,
    n_restarts: int,
    restart_scale: float,
    hyperparameters: bool,
    adam_steps: int,
    adam_lr: float,
    generator: torch.Generator | None,
) -> _FitStats:
    """Optimise ``model`` in place from its current hyperparameters (+ random restarts); keep the best."""
    stats = _FitStats()
    start_time = time.perf_counter()
    params = model.trainable_parameters(hyperparameters=hyperparameters)
    if not params:
        return stats
    input_std = safe_std(model.inputs, "input", warn=False)
    start = [p.detach().clone() for p in params]
    perturbed = {id(p) for p in model.per_output_parameters()}  # restarts move hyperparameters only
    best_loss, best = math.inf, start
    for restart in range(n_restarts + 1):
        with torch.no_grad():
            for param, value in zip(params, start, strict=True):
                jump = restart > 0 and id(param) in perturbed
                noise = torch.randn(value.shape, dtype=DTYPE, generator=generator) if jump else 0.0
                param.copy_(value + restart_scale * noise)
        iterations, evaluations, failure = _run_lbfgs(model, params, input_std, max_iter)
        stats.iterations += iterations
        stats.evaluations += evaluations
        if failure is not None:  # NaN/inf: continue from the best finite point with Adam
            stats.fallback = True
            stats.fallback_causes.append(failure)
            stats.evaluations += _run_adam(model, params, input_std, adam_steps, adam_lr)
        with torch.no_grad():
            final = _safe_objective(model, input_std)
        loss = math.inf if final is None else float(final.sum())
        if loss < best_loss:
            best_loss, best = loss, [p.detach().clone() for p in params]
    with torch.no_grad():
        for param, value in zip(params, best, strict=True):
            param.copy_(value)
    stats.seconds = time.perf_counter() - start_time
    return stats


def _merge(total: _FitStats, extra: _FitStats) -> None:
    total.iterations += extra.iterations
    total.evaluations += extra.evaluations
    total.seconds += extra.seconds
    total.fallback = total.fallback or extra.fallback
    total.fallback_causes.extend(extra.fallback_causes)


def train_gp(
    model: DynamicsGP,
    *,
    max_iter: int = 100,
    snr_threshold: float | None = None,
    noise_fraction: float = DEFAULT_NOISE_FRACTION,
    max_noise_rounds: int = 5,
    per_output: bool = True,
    n_restarts: int = 0,
    restart_scale: float = 1.0,
    reinitialize: bool = False,
    train_hyperparameters: bool = True,
    adam_steps: int = 300,
    adam_lr: float = 0.05,
    generator: torch.Generator | None = None,
    warn: bool = True,
) -> GPTrainingReport:
    """Fit the hyperparameters of a :class:`DynamicsGP` (or subclass) by penalised maximum likelihood.

    Starts from the model's current hyperparameters (warm start; MATLAB initialisation at construction),
    optimises each output independently, then applies the SNR control and the sanity checks.

    :param model: the GP; modified in place (hyperparameters, and targets of outputs that get noise).
    :param max_iter: L-BFGS budget per output and start, in iterations (each one line search; MATLAB's
        ``trainOpt(1)`` counts line searches, 300 in ``settings_*.m``). At most ``2 × max_iter``
        evaluations.
    :param snr_threshold: SNR above which noise is added; default ``snr_threshold`` (500,
        ``base/trainDynModel.m``). ``math.inf`` disables the SNR control.
    :param noise_fraction: std of the first noise added, as a fraction of the output's target std (1 %,
        ``pmediano/helicopterRL``); doubled in each further round.
    :param max_noise_rounds: rounds of add-noise-and-retrain per output before giving up (with a warning).
    :param per_output: optimise outputs one at a time (report §4.3.1). Models whose outputs share trainable
        parameters (FITC with learnt inducing inputs) are always optimised jointly; the SNR retrains are
        always per output.
    :param n_restarts: extra random restarts: the start point's raw (log) parameters plus
        ``restart_scale × N(0, 1)``; the best penalised objective wins.
    :param restart_scale: std of the restart perturbation, in log units.
    :param reinitialize: reset to MATLAB's data-based initialisation first instead of warm-starting.
    :param train_hyperparameters: optimise kernel and noise hyperparameters (False: only the other trainable
        parameters, e.g. FITC inducing inputs, as ``gp/train.m`` does for the sparse model).
    :param adam_steps: Adam steps of the NaN fallback.
    :param adam_lr: Adam learning rate of the fallback (log units).
    :param generator: random source for restarts and the SNR noise (default: torch's global RNG).
    :param warn: emit :class:`~sb3_pilco.common.warnings.PILCONumericalWarning` when noise is added and
        :class:`~sb3_pilco.common.warnings.PILCOInputWarning` for doubtful hyperparameters. A failed search
        (the Adam fallback) is a :class:`~sb3_pilco.common.warnings.PILCONumericalWarning` in any case
        (:func:`fallback_message`).
    :return: per-output :class:`GPTrainingReport`.
    """
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    if not noise_fraction > 0.0:
        raise ValueError(f"noise_fraction must be > 0, got {noise_fraction}")
    threshold = get_settings().snr_threshold if snr_threshold is None else float(snr_threshold)
    total_start = time.perf_counter()
    if reinitialize:
        model.initialize_hyperparameters()
    num_outputs = model.num_outputs
    stats = [_FitStats() for _ in range(num_outputs)]
    messages: list[str] = []

    def fit(target: DynamicsGP, *, hyperparameters: bool = train_hyperparameters) -> _FitStats:
        return _fit(
            target,
            max_iter=max_iter,
            n_restarts=n_restarts,
            restart_scale=restart_scale,
            hyperparameters=hyperparameters,
            adam_steps=adam_steps,
            adam_lr=adam_lr,
            generator=generator,
        )

    shared = model.trainable_parameters(hyperparameters=False)
    if per_output and num_outputs > 1 and not shared:
        for a in range(num_outputs):
            stats[a] = _fit_outputs(model, [a], fit)
    else:
        joint = fit(model)
        for a in range(num_outputs):
            _merge(stats[a], joint)

    snr_before = model.snr.numpy().copy()
    noise = _snr_control(
        model,
        threshold=threshold,
        noise_fraction=noise_fraction,
        max_rounds=max_noise_rounds,
        fit=fit,
        stats=stats,
        generator=generator,
        messages=messages,
        warn=warn,
        train_hyperparameters=train_hyperparameters,
    )

    for a in range(num_outputs):
        if stats[a].fallback_causes:
            message = fallback_message(a, stats[a].fallback_causes)
            warnings.warn(message, PILCONumericalWarning, stacklevel=2)  # a failure: warned whatever ``warn``
            messages.append(message)

    sanity = model.sanity_messages()
    if warn:
        for message in sanity:
            warnings.warn(message, PILCOInputWarning, stacklevel=2)
    messages.extend(sanity)

    with torch.no_grad():
        nlml = model.negative_log_marginal_likelihood().numpy().copy()
        lengthscales, signal_var, noise_var = (t.numpy().copy() for t in model._hyperparameters())
        penalty = hyp_curb_penalty(
            model.lengthscales, model.signal_var, model.noise_var, safe_std(model.inputs, "input", warn=False)
        ).numpy()
    return GPTrainingReport(
        nlml=nlml,
        penalty=penalty,
        snr=np.sqrt(signal_var / noise_var),
        signal_var=signal_var,
        noise_var=noise_var,
        lengthscales=lengthscales,
        iterations=np.array([s.iterations for s in stats], dtype=np.int64),
        evaluations=np.array([s.evaluations for s in stats], dtype=np.int64),
        seconds=np.array([s.seconds for s in stats]),
        fallback=np.array([s.fallback for s in stats], dtype=bool),
        noise_added=noise["rounds"] > 0,
        snr_before_noise=snr_before,
        noise_fraction=noise["fraction"],
        noise_std=noise["std"],
        noise_rounds=noise["rounds"].astype(np.int64),
        total_seconds=time.perf_counter() - total_start,
        messages=tuple(messages),
    )


def fallback_message(output: int, causes: list[str]) -> str:
    """The warning for an output whose L-BFGS search failed and fell back to Adam (one cause per fall)."""
    listed = listed_causes(Counter(causes).most_common())
    return (
        f"output {output}: the hyperparameter search stopped at a failed evaluation ({listed}); Adam went on "
        "from the best finite point, and the best penalised likelihood found is kept"
    )


def _fit_outputs(
    model: DynamicsGP, indices: list[int], fit: Callable[..., _FitStats], **kwargs: bool
) -> _FitStats:
    """Train the outputs ``indices`` alone (in place when they are all the outputs)."""
    if indices == list(range(model.num_outputs)):
        return fit(model, **kwargs)
    sub = model.output_subset(indices)
    result = fit(sub, **kwargs)
    model.assign_outputs(indices, sub)
    return result


def _snr_control(
    model: DynamicsGP,
    *,
    threshold: float,
    noise_fraction: float,
    max_rounds: int,
    fit: Callable[..., _FitStats],
    stats: list[_FitStats],
    generator: torch.Generator | None,
    messages: list[str],
    warn: bool,
    train_hyperparameters: bool,
) -> dict[str, np.ndarray]:
    """Add noise to, and retrain, each output whose SNR exceeds ``threshold`` (report §4.3.1)."""
    num_outputs = model.num_outputs
    result = {
        "fraction": np.zeros(num_outputs),
        "std": np.zeros(num_outputs),
        "rounds": np.zeros(num_outputs),
    }
    snr = model.snr
    high = [a for a in range(num_outputs) if float(snr[a]) > threshold]
    if not high or not train_hyperparameters:
        if high and warn:
            message = f"outputs {high} have SNR above {threshold:g} but hyperparameters are not being trained"
            warnings.warn(message, PILCONumericalWarning, stacklevel=3)
            messages.append(message)
        return result
    inputs = model.inputs
    clean = model.targets
    noisy_all = clean.clone()
    target_std = safe_std(clean - model.mean_const, "target", warn=False)
    for a in high:
        snr_start = float(snr[a])
        fraction = noise_fraction
        snr_now = snr_start
        for round_index in range(max_rounds):
            std = fraction * float(target_std[a])
            noisy = clean[:, a] + std * torch.randn(clean.shape[0], dtype=DTYPE, generator=generator)
            sub = model if num_outputs == 1 else model.output_subset([a])
            sub.set_data(inputs, noisy[:, None])
            # Start the noise at the level just added (σ_ε ≥ the added std), keeping ℓ and σ_f.
            sub.set_hyperparameters(noise_var=torch.maximum(sub.noise_var, torch.tensor(std**2, dtype=DTYPE)))
            _merge(stats[a], fit(sub))
            if sub is not model:
                model.assign_outputs([a], sub)
            noisy_all[:, a] = noisy
            result["fraction"][a], result["std"][a], result["rounds"][a] = fraction, std, round_index + 1
            snr_now = float(model.snr[a])
            if snr_now <= threshold:
                break
            fraction *= 2.0
        message = (
            f"output {a}: SNR {snr_start:.4g} > {threshold:g}; added noise of std {result['std'][a]:.3g} "
            f"({100 * result['fraction'][a]:.3g} % of the target std) to its targets in "
            f"{int(result['rounds'][a])} round(s) and retrained it: SNR now {snr_now:.4g}"
        )
        if snr_now > threshold:
            message += " (still above the threshold; raise max_noise_rounds or noise_fraction)"
        messages.append(message)
        if warn:
            warnings.warn(message, PILCONumericalWarning, stacklevel=3)
    model.set_data(inputs, noisy_all)
    return result
