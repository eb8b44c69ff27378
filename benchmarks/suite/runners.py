"""One runner per algorithm family, and :func:`run_one`, which turns a :class:`RunSpec` into a run record.

Each runner trains (or, for the weak baseline, only flies) and returns a :class:`RunOutcome`; ``run_one`` adds
the machine, versions and settings, writes ``<out>/runs/<run_id>.json`` (schema ``heli_suite/run/v2``,
``benchmarks/README.md``) and returns the same dict. A failing run is recorded with ``status="error"`` and its
traceback instead of stopping the sweep. Every learner stops by the one rule of
:class:`~benchmarks.suite.progress.StopRule`; PILCO records also hold the whole flight log and its summary.

SAC and PPO runs save a resume state after every checkpoint (:mod:`benchmarks.suite.resume`) and, unless
``spec.resume`` is off, go on from it when they are started again with the same settings.
"""

from __future__ import annotations

import datetime as _dt
import inspect
import json
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.suite import flight_log
from benchmarks.suite.config import CODE_FILES, DT_S, FLIGHT_STEPS, RunSpec, eval_seeds
from benchmarks.suite.evaluation import (
    FlightStats,
    PredictFn,
    evaluate_flights,
    make_env,
    sb3_predict_fn,
    weak_baseline_predict,
)
from benchmarks.suite.progress import StopRule, SuiteCallback, TrainingLog
from benchmarks.suite.records import (
    RUN_SCHEMA,
    LoadMeter,
    code_key,
    git_revision,
    machine_info,
    package_versions,
    write_json,
)
from benchmarks.suite.resume import PartClock, ResumeState, clear_state, clocks, load_state, save_state
from benchmarks.suite.skip import record_path, run_key

__all__ = ["CODE_FILES", "RUNNERS", "RunOutcome", "build_record", "run_one"]
#: The per-flight lists of an evaluation, left out of ``best_eval``.
RAW_EVAL_FIELDS = ("returns", "lengths")


@dataclass
class RunOutcome:
    """What a runner hands back to :func:`run_one`.

    :param log: training episodes, first success and learning curve.
    :param final: the final evaluation flights (``None``: the spec asked for none).
    :param env_steps: real env steps used for training.
    :param train_wall_s: training time without the checkpoint evaluations.
    :param wall_total_s: training time including them.
    :param settings: the effective constructor settings of the learner.
    :param model_path: the saved model, relative to the output folder, or ``None``.
    :param stopped_because: ``"budget"``, or the :class:`StopRule` reason (``"success"``, ``"max_trials"``,
        ``"max_wall_s"``).
    :param parts: the parts of an SB3 run (one, or more when it was resumed); empty for the other runners.
    :param torch_threads: torch's threads while learning (PILCO with ``n_threads``: 1, its kernel has more).
    :param pilco: PILCO's own fields of the record (:func:`pilco_fields`); ``None`` for the other learners.
    """

    log: TrainingLog
    final: FlightStats | None
    env_steps: int
    train_wall_s: float
    wall_total_s: float
    settings: dict[str, Any] = field(default_factory=dict)
    model_path: str | None = None
    stopped_because: str = "budget"
    parts: list[dict[str, Any]] = field(default_factory=list)
    torch_threads: int | None = None
    pilco: dict[str, Any] | None = None


def flight_steps(spec: RunSpec) -> int:
    """Steps of a full-length flight for this run's env (``max_steps`` when the env kwargs set it)."""
    return int(spec.env_kwargs.get("max_steps", FLIGHT_STEPS))


def _evaluator(spec: RunSpec, predict: PredictFn, n_flights: int) -> Callable[[], FlightStats] | None:
    """The evaluation of ``n_flights`` flights on the run's task (``None`` for none)."""
    if n_flights <= 0:
        return None
    seeds = eval_seeds(spec.seed, n_flights)
    return lambda: evaluate_flights(predict, spec.mdp, seeds, spec.gym_kwargs, max_steps=flight_steps(spec))


def stop_rule(spec: RunSpec) -> StopRule:
    """The run's :class:`StopRule`, from its spec."""
    return StopRule(spec.stop_on_success, spec.extra_trials, spec.max_trials, spec.max_wall_s)


def _torch_threads() -> int:
    import torch

    return int(torch.get_num_threads())


def _jsonable(value: Any) -> Any:
    try:
        json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)
    return value


def effective_settings(model: Any, given: dict[str, Any]) -> dict[str, Any]:
    """Constructor arguments as the model holds them (defaults included), overlaid with the ``given`` ones."""
    settings: dict[str, Any] = {}
    for name in inspect.signature(type(model).__init__).parameters:
        if name in ("self", "env", "policy", "_init_setup_model", "tensorboard_log", "verbose"):
            continue
        if hasattr(model, name):
            settings[name] = _jsonable(getattr(model, name))
    settings.update({k: _jsonable(v) for k, v in given.items()})
    return settings


def _partial_writer(
    spec: RunSpec, settings: dict[str, Any], clock: PartClock | None = None
) -> Callable[[SuiteCallback], None]:
    """Write the run so far with ``status="partial"`` (the last checkpoint stands in for the final one).

    :param clock: the parts of an SB3 run, recorded with it.
    """
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")

    def write(callback: SuiteCallback) -> None:
        last = callback.log.curve[-1]
        final = FlightStats(
            tuple(last["returns"]),
            tuple(last["lengths"]),
            tuple(n < flight_steps(spec) for n in last["lengths"]),
        )
        outcome = _outcome(callback, final, int(last["env_steps"]), settings, None, clock)
        outcome.stopped_because = "partial"
        record = build_record(spec, outcome, None, started)
        record["status"] = "partial"
        write_json(record_path(spec), record)

    return write


def _model_file(spec: RunSpec) -> Path:
    return Path(spec.out_dir) / "models" / spec.run_id


# --- weak baseline ------------------------------------------------------------------------------
def run_weak(spec: RunSpec) -> RunOutcome:
    """Fly the weak baseline (no training); its one checkpoint at 0 steps is the final evaluation."""
    final = evaluate_flights(
        weak_baseline_predict,
        spec.mdp,
        eval_seeds(spec.seed, spec.eval_episodes),
        spec.gym_kwargs,
        max_steps=flight_steps(spec),
    )
    log = TrainingLog()
    log.add_checkpoint(final, env_steps=0, wall_s=0.0, trial=None)
    if final.survival == 1.0:
        # Needs no experience: every evaluation flight of the untrained controller is full length.
        log.first_success = {
            "episode": 0,
            "trial": 0,
            "env_steps": 0,
            "experience_s": 0.0,
            "wall_s": 0.0,
            "length": int(max(final.lengths)),
            "return": float(np.mean(final.returns)),
        }
    return RunOutcome(
        log=log,
        final=final,
        env_steps=0,
        train_wall_s=0.0,
        wall_total_s=0.0,
        settings={"controller": "heli_gym.baselines.weak_baseline"},
    )


# --- SB3 SAC / PPO ------------------------------------------------------------------------------
def _heli_vec_env(spec: RunSpec, n_envs: int) -> Any | None:
    """``heli_gym.vector.HeliVecEnv`` behind ``VecMonitor``, or ``None`` when it is unavailable or refused."""
    if spec.vec_env == "dummy" or n_envs == 1:
        return None
    try:
        from stable_baselines3.common.vec_env import VecMonitor

        from heli_gym.vector import HeliVecEnv
    except ImportError:
        if spec.vec_env == "heli":
            raise
        return None
    env = HeliVecEnv(n_envs, mdp=spec.mdp, **spec.gym_kwargs)
    env.seed(spec.seed)
    return VecMonitor(env)


def build_train_env(spec: RunSpec, norm_file: Path | None = None) -> tuple[Any, Any | None]:
    """The SB3 training VecEnv (``Monitor``-wrapped), and its ``VecNormalize`` layer if it has one.

    :param norm_file: saved ``VecNormalize`` statistics to start from (a resumed run); they keep updating.
    """
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    algo = spec.algo_spec
    env = _heli_vec_env(spec, algo.n_envs)
    if env is None:
        env = make_vec_env(lambda: make_env(spec.mdp, spec.gym_kwargs), n_envs=algo.n_envs, seed=spec.seed)
    if not algo.normalize:
        return env, None
    if norm_file is not None:
        norm = VecNormalize.load(str(norm_file), env)
        norm.training = True
        return norm, norm
    gamma = float({**algo.kwargs, **spec.extra_kwargs}.get("gamma", 0.99))
    norm = VecNormalize(env, norm_obs=True, norm_reward=True, gamma=gamma)
    return norm, norm


def sb3_kwargs(spec: RunSpec) -> dict[str, Any]:
    """Documented settings of the variant, the CLI overrides, and the budget-aware ``learning_starts`` cap."""
    kwargs = {**spec.algo_spec.kwargs, **spec.extra_kwargs}
    if "learning_starts" in spec.algo_spec.kwargs and "learning_starts" not in spec.extra_kwargs:
        kwargs["learning_starts"] = min(int(kwargs["learning_starts"]), max(100, spec.budget_steps // 10))
    return kwargs


def _sb3_model(spec: RunSpec, env: Any, kwargs: dict[str, Any], state: ResumeState | None) -> Any:
    """A new SAC/PPO model, or the one saved in ``state`` (with SAC's replay buffer) on ``env``."""
    from stable_baselines3 import PPO, SAC

    cls: Any = {"sac": SAC, "ppo": PPO}[spec.algo_spec.family]
    if state is None:
        return cls("MlpPolicy", env, seed=spec.seed, device="cpu", verbose=0, **kwargs)
    model = cls.load(state.model_file, env=env, device="cpu")
    if state.buffer_file.exists():
        model.load_replay_buffer(state.buffer_file)
    model.set_random_seed(spec.seed)
    return model


def _resume_saver(
    spec: RunSpec, kwargs: dict[str, Any], model: Any, norm: Any, clock: PartClock
) -> Callable[[SuiteCallback], None]:
    """Save the run's resume state (model, replay buffer, normaliser statistics, callback, parts)."""

    def save(callback: SuiteCallback) -> None:
        state = callback.state_dict()
        parts = clock.parts(model.num_timesteps, *clocks(state))
        save_state(spec, kwargs, model, norm, state, parts)

    return save


def run_sb3(spec: RunSpec) -> RunOutcome:
    """Train SB3 SAC or PPO for ``budget_steps``, evaluating every ``eval_every`` steps.

    After each checkpoint the run's resume state is saved; a run started again with the same settings goes
    on from it (unless ``spec.resume`` is off), and the state is removed when the run completes.
    """
    kwargs = sb3_kwargs(spec)
    state = load_state(spec, kwargs) if spec.resume else None
    env, norm = build_train_env(spec, state.norm_file if state is not None else None)
    model = _sb3_model(spec, env, kwargs, state)
    normalizer = norm.normalize_obs if norm is not None else None
    predict = sb3_predict_fn(model, normalizer)
    clock = PartClock.after(state)
    callback = SuiteCallback(
        _evaluator(spec, predict, spec.curve_episodes),
        success_steps=flight_steps(spec),
        eval_every=spec.eval_every,
        stop=stop_rule(spec),
        label=spec.run_id,
        on_checkpoint=_partial_writer(spec, kwargs, clock),
        save_resume=_resume_saver(spec, kwargs, model, norm, clock),
    )
    if state is not None:
        callback.load_state_dict(state.callback)
    final, model_path = _learn_evaluate_save(spec, model, callback, predict, norm)
    env.close()
    clear_state(spec)
    settings = effective_settings(model, kwargs)
    settings.update(
        n_envs=spec.algo_spec.n_envs, normalize=spec.algo_spec.normalize, vec_env=type(env.unwrapped).__name__
    )
    outcome = _outcome(callback, final, model.num_timesteps, settings, model_path, clock)
    outcome.torch_threads = _torch_threads()
    return outcome


def _learn_evaluate_save(
    spec: RunSpec,
    model: Any,
    callback: SuiteCallback,
    predict: Any,
    norm: Any = None,
    others: Sequence[Any] = (),
) -> tuple[FlightStats | None, str | None]:
    """Learn for the rest of the budget, evaluate the final policy, save it (and ``norm``'s statistics) if
    asked.

    A model that has already trained (a resumed run) goes on counting its steps, up to ``spec.budget_steps``.

    :param others: more callbacks (PILCO: the per-trial checkpoints).
    :return: the final evaluation (None: ``eval_episodes`` is 0), and the saved model's path relative to
        ``spec.out_dir`` (None: not saved).
    """
    done = int(model.num_timesteps)
    callbacks = [callback, *others] if others else callback
    model.learn(total_timesteps=spec.budget_steps - done, callback=callbacks, reset_num_timesteps=done == 0)
    evaluate = _evaluator(spec, predict, spec.eval_episodes)
    final = evaluate() if evaluate is not None else None
    if not spec.save_model:
        return final, None
    path = _model_file(spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(path)
    if norm is not None:
        norm.save(str(path) + "_vecnormalize.pkl")
    return final, str(path.relative_to(spec.out_dir)) + ".zip"


def _outcome(
    callback: SuiteCallback,
    final: FlightStats | None,
    env_steps: int,
    settings: dict[str, Any],
    model_path: str | None,
    clock: PartClock | None = None,
) -> RunOutcome:
    train_s, total_s = callback.elapsed(), callback.wall_total()
    return RunOutcome(
        log=callback.log,
        final=final,
        env_steps=int(env_steps),
        train_wall_s=train_s,
        wall_total_s=total_s,
        settings=settings,
        model_path=model_path,
        stopped_because=callback.stopped_because or "budget",
        parts=clock.parts(env_steps, train_s, total_s) if clock is not None else [],
    )


# --- PILCO --------------------------------------------------------------------------------------
def _checkpoints(spec: RunSpec) -> list[Any]:
    """``CheckpointEveryTrial`` into ``spec.checkpoint_dir`` (every trial kept), or nothing."""
    if spec.checkpoint_dir is None:
        return []
    from sb3_pilco.pilco.callbacks import CheckpointEveryTrial

    return [CheckpointEveryTrial(spec.checkpoint_dir, keep_last=None)]


def pilco_fields(model: Any, log: TrainingLog, policy: str, full_steps: int) -> dict[str, Any]:
    """PILCO's fields of a record (its ``pilco`` block).

    :returns: ``policy`` (the policy name given), ``kernel_workers`` (threads of the fused moment-matching
        kernel while learning), ``flight_log`` (``PILCO.flight_log``, one entry per trial), ``flight_end_s``
        (the training wall time at the end of each trial) and ``summary`` (:func:`flight_log.summarise`).
    """
    from sb3_pilco.common.numerics import resolve_threads

    flights = [dict(f) for f in model.flight_log]
    end_s = log.trial_end_s()
    return {
        "policy": policy,
        "kernel_workers": resolve_threads(model.n_threads) or _torch_threads(),
        "flight_log": flights,
        "flight_end_s": end_s,
        "summary": flight_log.summarise(flights, end_s, full_steps),
    }


def run_pilco(spec: RunSpec) -> RunOutcome:
    """Train ``sb3_pilco.PILCO`` on one Monitor-wrapped env; the curve has one checkpoint per trial (none
    when ``curve_episodes`` is 0)."""
    from stable_baselines3.common.monitor import Monitor

    from sb3_pilco import PILCO

    kwargs = {**spec.algo_spec.kwargs, **spec.extra_kwargs}
    policy = kwargs.pop("policy")
    env = Monitor(make_env(spec.mdp, spec.gym_kwargs))
    env.reset(seed=spec.seed)
    model = PILCO(policy, env, seed=spec.seed, device="cpu", verbose=spec.verbose, **kwargs)
    predict = sb3_predict_fn(model)
    callback = SuiteCallback(
        _evaluator(spec, predict, spec.curve_episodes),
        success_steps=flight_steps(spec),
        eval_every=0,
        monitors=[env],
        stop=stop_rule(spec),
        label=spec.run_id,
        on_checkpoint=_partial_writer(spec, {"policy": policy, **kwargs}),
    )
    final, model_path = _learn_evaluate_save(spec, model, callback, predict, others=_checkpoints(spec))
    env.close()
    settings = effective_settings(model, kwargs)
    settings["policy"] = policy
    outcome = _outcome(callback, final, model.num_timesteps, settings, model_path)
    outcome.torch_threads = 1 if model.n_threads is not None else _torch_threads()
    outcome.pilco = pilco_fields(model, callback.log, policy, flight_steps(spec))
    return outcome


RUNNERS: dict[str, Callable[[RunSpec], RunOutcome]] = {
    "weak": run_weak,
    "sac": run_sb3,
    "ppo": run_sb3,
    "pilco": run_pilco,
}


# --- the record ---------------------------------------------------------------------------------
def _final_checkpoint(outcome: RunOutcome) -> dict[str, Any] | None:
    if outcome.final is None:
        return None
    point = outcome.final.to_dict()
    point.update(
        env_steps=outcome.env_steps,
        experience_s=outcome.env_steps * DT_S,
        episodes=outcome.log.n_episodes,
        trials=outcome.log.n_trials,
        wall_s=outcome.train_wall_s,
        final=True,
    )
    return point


def provenance() -> dict[str, Any]:
    """Where and by what code a run is made now: ``machine``, ``versions``, ``git`` and ``code`` (the code key
    over ``sb3_pilco/``, ``heli_gym/`` and :data:`CODE_FILES`)."""
    return {
        "machine": machine_info(),
        "versions": package_versions(),
        "git": git_revision(),
        "code": code_key(extra=CODE_FILES),
    }


def build_record(
    spec: RunSpec,
    outcome: RunOutcome | None,
    error: str | None,
    started: str | None,
    made_by: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The run's JSON record (schema ``heli_suite/run/v2``); see ``benchmarks/README.md`` for the fields.

    :param made_by: the :func:`provenance` fields (default: this process's; the converter gives the old
        record's).
    """
    algo = spec.algo_spec
    record: dict[str, Any] = {
        "schema": RUN_SCHEMA,
        "run_id": spec.run_id,
        "key": run_key(spec),
        "algo": spec.algo,
        "family": algo.family,
        "label": spec.label,
        "description": algo.description,
        "prior_knowledge": algo.prior_knowledge,
        "task": {
            "name": spec.task_name,
            "mdp": spec.mdp,
            "wind_params": None if spec.wind_params is None else list(spec.wind_params),
        },
        "mdp": spec.mdp,
        "seed": spec.seed,
        "budget_steps": spec.budget_steps,
        "status": "ok" if error is None else "error",
        "error": error,
        "started_at": started,
        "spec": spec.to_dict(),
        **(provenance() if made_by is None else made_by),
    }
    if outcome is None:
        return record
    final = _final_checkpoint(outcome)
    curve = [*outcome.log.curve, final] if algo.family != "weak" and final is not None else outcome.log.curve
    best = max(curve, key=lambda p: p["return_mean"]) if curve else None
    record.update(
        settings=outcome.settings,
        stopped_because=outcome.stopped_because,
        flight_steps=flight_steps(spec),
        total={
            "env_steps": outcome.env_steps,
            "episodes": outcome.log.n_episodes,
            "trials": outcome.log.n_trials,
            "experience_s": outcome.env_steps * DT_S,
            "wall_s": outcome.train_wall_s,
            "wall_total_s": outcome.wall_total_s,
        },
        first_success=outcome.log.first_success,
        longest_training_flight=outcome.log.longest,
        best_eval=None if best is None else {k: v for k, v in best.items() if k not in RAW_EVAL_FIELDS},
        final_eval=final,
        curve=curve,
        training_episodes=outcome.log.episodes,
        model_path=outcome.model_path,
        torch_threads=outcome.torch_threads,
    )
    if outcome.parts:
        record["parts"] = outcome.parts
    if outcome.pilco is not None:
        record["pilco"] = outcome.pilco
    return record


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run one spec in this process, write its JSON, return the record (errors are recorded, not raised)."""
    import torch

    if spec.torch_threads > 0:
        torch.set_num_threads(spec.torch_threads)
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    t0, load = time.perf_counter(), LoadMeter()
    outcome: RunOutcome | None = None
    error: str | None = None
    try:
        outcome = RUNNERS[spec.algo_spec.family](spec)
    except Exception:  # noqa: BLE001 - one failing run must not end a sweep; its traceback is recorded
        error = traceback.format_exc()
    record = build_record(spec, outcome, error, started)
    record["process_wall_s"] = time.perf_counter() - t0
    record.update(load.fields())  # this process's: the last part of a resumed run
    write_json(record_path(spec), record)
    return record
