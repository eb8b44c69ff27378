"""PILCO on Gymnasium's classic control tasks, ``Pendulum-v1`` and ``MountainCarContinuous-v0``: what you get.

Usage::

    python examples/classic_control.py --env Pendulum-v1 --seed 0   # runs/classic_control/Pendulum-v1/seed0/
    python examples/classic_control.py --env MountainCarContinuous-v0 --max-trials 10

The point is what a user gets from ``PILCO("RBFPolicy", env)``, so the settings follow one rule, read from
the env and not from a table of tasks:

* the policy is ``"RBFPolicy"`` (both tasks need a nonlinear policy: swing up, rock back and forth);
* every other setting is PILCO's default, but ``start_components="auto"`` (a mixture of start Gaussians when
  the observed starts are wide, as Pendulum's uniform reset);
* the cost is learned from the env's reward (the default ``cost="reward_model"``); angle entries come from
  the env's ``observation_layout`` when it publishes one (PILCO's default; neither task does, and
  Pendulum's observation ``[cos θ, sin θ, θ̇]`` holds its angle as sin/cos already);
* an episode, and so every trial, ends at the env's own ``TimeLimit`` (200 steps for Pendulum, 999 for
  MountainCar) or when the env terminates (MountainCar at the goal);
* the planning horizon grows by PILCO's defaults (``horizon=5``, ``+10`` per optimisation, at most
  ``max_horizon=60`` steps), capped at the episode length.

After every trial the policy that just flew is evaluated with SB3's
``evaluate_policy(model, env, n_eval_episodes=10)`` on a separate env from its own reset (seed + 10000).
**Solved**: the mean evaluation return reaches ``--target-return``; NaN (the default) takes the env's
``spec.reward_threshold`` (MountainCarContinuous-v0: 90; Pendulum-v1 has none, so a Pendulum run without
``--target-return`` flies its ``--max-trials``). Learning stops at the first solved evaluation or after
``--max-trials`` trials. The script prints trials, experience (env steps × the env's control period,
``env.unwrapped.dt`` or ``1 / metadata["render_fps"]``: 0.05 s for Pendulum, 1/30 s for MountainCar, the
random steps included), wall time (evaluations excluded) and the evaluation return, and writes ``model.zip``
and ``summary.json`` to ``<out-dir>/<env>/seed<S>/``.

With the ``CI`` environment variable set (``smoke_test``), episodes, budgets and the trial cap are tiny.
"""

from __future__ import annotations

import inspect
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

from sb3_pilco import PILCO

try:  # run as a script, or imported with examples/ on sys.path
    import _trials
    from _args import parse_dataclass_args
except ModuleNotFoundError:  # imported as part of the ``examples`` package
    from examples import _trials
    from examples._args import parse_dataclass_args

ENV_IDS = ("Pendulum-v1", "MountainCarContinuous-v0")
SMOKE_EPISODE_STEPS = 20
SMOKE_MAX_TRIALS = 2


@dataclass
class Args:
    env: str = "Pendulum-v1"
    """Gymnasium id of the task (``Pendulum-v1``, ``MountainCarContinuous-v0`` or another continuous-action
    env with a 1-D Box observation)"""
    seed: int = 0
    """seed of PILCO and of the env (the evaluation env gets seed + 10000)"""
    max_trials: int = 20
    """stop after this many trials without a solved evaluation"""
    target_return: float = math.nan
    """solved once the mean evaluation return reaches this; NaN: the env's ``spec.reward_threshold``"""
    n_eval_episodes: int = 10
    """evaluation episodes after every trial, from the env's own reset"""
    n_threads: str = "auto"
    """threads of the moment-matching kernel while learning: ``auto`` (at most 2) or a number"""
    out_dir: str = "runs/classic_control"
    """folder for the model, the summary and TensorBoard logs (a sub-folder per env and seed)"""
    tensorboard: bool = False
    """write TensorBoard logs"""
    verbose: int = 1
    """0 quiet, 1 PILCO's log table after every trial"""
    smoke_test: bool = field(default_factory=lambda: bool(os.environ.get("CI")))
    """tiny budgets (default: on when the ``CI`` environment variable is set)"""

    @property
    def trial_cap(self) -> int:
        return min(self.max_trials, SMOKE_MAX_TRIALS) if self.smoke_test else self.max_trials

    def episode_steps(self) -> int:
        """The env's own TimeLimit (``spec.max_episode_steps``), or the smoke test's short episodes."""
        if self.smoke_test:
            return SMOKE_EPISODE_STEPS
        steps = gym.spec(self.env).max_episode_steps
        if steps is None:
            raise ValueError(f"{self.env} has no TimeLimit (spec.max_episode_steps); PILCO's trials need one")
        return int(steps)

    def target(self) -> float | None:
        """The solved threshold: ``target_return``, else the env's ``spec.reward_threshold`` (None: none)."""
        if not math.isnan(self.target_return):
            return float(self.target_return)
        threshold = gym.spec(self.env).reward_threshold
        return None if threshold is None else float(threshold)

    def pilco_kwargs(self) -> dict[str, Any]:
        """PILCO's settings by the rule above (the policy is ``"RBFPolicy"``)."""
        max_horizon = int(inspect.signature(PILCO.__init__).parameters["max_horizon"].default)
        kwargs: dict[str, Any] = dict(
            start_components="auto",
            max_horizon=min(max_horizon, self.episode_steps()),
            n_threads=self.n_threads if self.n_threads == "auto" else int(self.n_threads),
            seed=self.seed,
            verbose=self.verbose,
        )
        if self.smoke_test:
            kwargs.update(
                n_initial_transitions=SMOKE_EPISODE_STEPS,
                policy_opt_iters=3,
                gp_train_iters=5,
                policy_kwargs=dict(controller_kwargs=dict(n_basis=4)),
            )
        return kwargs

    def settings(self) -> dict[str, Any]:
        """What the run was made with: the arguments, PILCO's settings, the episode length and the target."""
        return {
            "env": self.env,
            "policy": "RBFPolicy",
            "args": {
                k: None if isinstance(v, float) and math.isnan(v) else v  # JSON, and NaN != NaN
                for k, v in asdict(self).items()
                if k not in ("out_dir", "verbose")
            },
            "pilco": {k: v for k, v in self.pilco_kwargs().items() if k != "verbose"},
            "episode_steps": self.episode_steps(),
            "target_return": self.target(),
            "max_trials": self.trial_cap,
        }


def parse_args(argv: list[str] | None = None) -> Args:
    """Build :class:`Args` from the command line (one ``--name`` option per field)."""
    return parse_dataclass_args(Args, argv, description=__doc__)


def make_env(args: Args) -> gym.Env:
    """The task with its own TimeLimit (a short one in a smoke test)."""
    return gym.make(args.env, max_episode_steps=args.episode_steps())


def learn(args: Args) -> tuple[_trials.LearningResult, dict[str, Any]]:
    """Learn ``args.env`` by the settings rule; return the result and the JSON summary (writes nothing)."""
    target = args.target()
    tb = str(Path(args.out_dir) / args.env / f"seed{args.seed}" / "tb") if args.tensorboard else None
    model = PILCO("RBFPolicy", make_env(args), tensorboard_log=tb, **args.pilco_kwargs())
    result = _trials.learn_until_solved(
        model,
        lambda: make_env(args),
        lambda e: target is not None and e.mean >= target,
        max_trials=args.trial_cap,
        n_eval_episodes=args.n_eval_episodes,
        eval_seed=args.seed + _trials.EVAL_SEED_OFFSET,
    )
    return result, {"env": args.env, **_trials.summary_dict(result, seed=args.seed, settings=args.settings())}


def main(args: Args | None = None) -> dict[str, Any]:
    """Learn, save the model and the summary under ``<out_dir>/<env>/seed<S>/``; return the summary."""
    args = args or parse_args()
    out = Path(args.out_dir) / args.env / f"seed{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    result, summary = learn(args)
    result.model.save(out / "model.zip")
    summary["model"] = str(out / "model.zip")
    _trials.write_summary(out / "summary.json", summary)
    target = args.target()
    if summary["solved"]:
        status = f"solved (evaluation ≥ {target}) at trial {summary['solved_at_trial']}"
    else:
        status = "no target return" if target is None else f"not solved (evaluation ≥ {target})"
        status += f" within {args.trial_cap} trials"
    print(
        f"{args.env}, seed {args.seed}: {status}; {_trials.describe(summary)}. "
        f"Summary: {out / 'summary.json'}"
    )
    return summary


if __name__ == "__main__":
    main()
