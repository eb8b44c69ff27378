"""One runner per algorithm family, and :func:`run_one`, which turns a :class:`RunSpec` into a run record.

Each runner trains (or, for the weak baseline, only flies) and returns a :class:`RunOutcome`; ``run_one`` adds
the machine, versions and settings, writes ``<out>/runs/<run_id>.json`` and returns the same dict. A failing
run is recorded with ``status="error"`` and its traceback instead of stopping the sweep.

SAC and PPO runs save a resume state after every checkpoint (:mod:`benchmarks.suite.resume`) and, unless
``spec.resume`` is off, go on from it when they are started again with the same settings.
"""

from __future__ import annotations

import datetime as _dt
import inspect
import json
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.suite.config import DT_S, FLIGHT_STEPS, RunSpec, eval_seeds
from benchmarks.suite.evaluation import (
    FlightStats,
    PredictFn,
    evaluate_flights,
    make_env,
    sb3_predict_fn,
    weak_baseline_predict,
)
from benchmarks.suite.progress import SuiteCallback, TrainingLog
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

#: The suite's own code, keyed beside ``sb3_pilco/`` and ``heli_gym/`` in every record (``records.code_key``).
CODE_FILES = ("benchmarks/heli_suite.py", "benchmarks/suite")


@dataclass
class RunOutcome:
    """What a runner hands back to :func:`run_one`.

    :param log: training episodes, first success and learning curve.
    :param final: the final evaluation flights.
    :param env_steps: real env steps used for training.
    :param train_wall_s: training time without the checkpoint evaluations.
    :param wall_total_s: training time including them.
    :param settings: the effective constructor settings of the learner.
    :param model_path: the saved model, relative to the output folder, or ``None``.
    :param stopped_because: ``"budget"``, ``"success"`` or ``"max_wall_s"``.
    :param parts: the parts of an SB3 run (one, or more when it was resumed); empty for the other runners.
    """

    log: TrainingLog
    final: FlightStats
    env_steps: int
    train_wall_s: float
    wall_total_s: float
    settings: dict[str, Any] = field(default_factory=dict)
    model_path: str | None = None
    stopped_because: str = "budget"
    parts: list[dict[str, Any]] = field(default_factory=list)


def flight_steps(spec: RunSpec) -> int:
    """Steps of a full-length flight for this run's env (``max_steps`` when the env kwargs set it)."""
    return int(spec.env_kwargs.get("max_steps", FLIGHT_STEPS))


def _evaluator(spec: RunSpec, predict: PredictFn, n_flights: int) -> Callable[[], FlightStats]:
    seeds = eval_seeds(spec.seed, n_flights)
    return lambda: evaluate_flights(predict, spec.mdp, seeds, spec.env_kwargs, max_steps=flight_steps(spec))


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
        write_json(Path(spec.out_dir) / "runs" / f"{spec.run_id}.json", record)

    return write


def _model_file(spec: RunSpec) -> Path:
    return Path(spec.out_dir) / "models" / spec.run_id


# --- weak baseline ------------------------------------------------------------------------------
def run_weak(spec: RunSpec) -> RunOutcome:
    """Fly the weak baseline (no training); its one checkpoint at 0 steps is the final evaluation."""
    final = _evaluator(spec, weak_baseline_predict, spec.eval_episodes)()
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
    env = HeliVecEnv(n_envs, mdp=spec.mdp, **spec.env_kwargs)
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
        env = make_vec_env(lambda: make_env(spec.mdp, spec.env_kwargs), n_envs=algo.n_envs, seed=spec.seed)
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
        stop_on_success=spec.stop_on_success,
        max_wall_s=spec.max_wall_s,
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
    return _outcome(callback, final, model.num_timesteps, settings, model_path, clock)


def _learn_evaluate_save(
    spec: RunSpec, model: Any, callback: SuiteCallback, predict: Any, norm: Any = None
) -> tuple[FlightStats, str | None]:
    """Learn for the rest of the budget, evaluate the final policy, save it (and ``norm``'s statistics) if
    asked.

    A model that has already trained (a resumed run) goes on counting its steps, up to ``spec.budget_steps``.

    :return: the final evaluation, and the saved model's path relative to ``spec.out_dir`` (None: not saved).
    """
    done = int(model.num_timesteps)
    model.learn(total_timesteps=spec.budget_steps - done, callback=callback, reset_num_timesteps=done == 0)
    final = _evaluator(spec, predict, spec.eval_episodes)()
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
    final: FlightStats,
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
def run_pilco(spec: RunSpec) -> RunOutcome:
    """Train ``sb3_pilco.PILCO`` on one Monitor-wrapped env; the curve has one checkpoint per trial."""
    from stable_baselines3.common.monitor import Monitor

    from sb3_pilco import PILCO

    kwargs = {**spec.algo_spec.kwargs, **spec.extra_kwargs}
    policy = kwargs.pop("policy")
    env = Monitor(make_env(spec.mdp, spec.env_kwargs))
    env.reset(seed=spec.seed)
    model = PILCO(policy, env, seed=spec.seed, device="cpu", verbose=0, **kwargs)
    predict = sb3_predict_fn(model)
    callback = SuiteCallback(
        _evaluator(spec, predict, spec.curve_episodes),
        success_steps=flight_steps(spec),
        eval_every=0,
        monitors=[env],
        stop_on_success=spec.stop_on_success,
        max_wall_s=spec.max_wall_s,
        label=spec.run_id,
        on_checkpoint=_partial_writer(spec, {"policy": policy, **kwargs}),
    )
    final, model_path = _learn_evaluate_save(spec, model, callback, predict)
    env.close()
    settings = effective_settings(model, kwargs)
    settings["policy"] = policy
    return _outcome(callback, final, model.num_timesteps, settings, model_path)


RUNNERS: dict[str, Callable[[RunSpec], RunOutcome]] = {
    "weak": run_weak,
    "sac": run_sb3,
    "ppo": run_sb3,
    "pilco": run_pilco,
}


# --- the record ---------------------------------------------------------------------------------
def _final_checkpoint(outcome: RunOutcome) -> dict[str, Any]:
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


def build_record(
    spec: RunSpec, outcome: RunOutcome | None, error: str | None, started: str
) -> dict[str, Any]:
    """The run's JSON record (schema ``heli_suite/run/v1``); see ``benchmarks/README.md`` for the fields."""
    algo = spec.algo_spec
    record: dict[str, Any] = {
        "schema": RUN_SCHEMA,
        "run_id": spec.run_id,
        "algo": spec.algo,
        "family": algo.family,
        "description": algo.description,
        "prior_knowledge": algo.prior_knowledge,
        "mdp": spec.mdp,
        "seed": spec.seed,
        "budget_steps": spec.budget_steps,
        "status": "ok" if error is None else "error",
        "error": error,
        "started_at": started,
        "spec": spec.to_dict(),
        "machine": machine_info(),
        "versions": package_versions(),
        "git": git_revision(),
        "code": code_key(extra=CODE_FILES),
    }
    if outcome is None:
        return record
    final = _final_checkpoint(outcome)
    curve = [*outcome.log.curve, final] if algo.family != "weak" else outcome.log.curve
    best = max(curve, key=lambda p: p["return_mean"])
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
        best_eval={k: v for k, v in best.items() if k not in ("returns", "lengths")},
        final_eval=final,
        curve=curve,
        training_episodes=outcome.log.episodes,
        model_path=outcome.model_path,
    )
    if outcome.parts:
        record["parts"] = outcome.parts
    return record


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run one spec in this process, write its JSON, return the record (errors are recorded, not raised)."""
    import torch

    torch.set_num_threads(max(1, spec.torch_threads))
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
    write_json(Path(spec.out_dir) / "runs" / f"{spec.run_id}.json", record)
    return record
