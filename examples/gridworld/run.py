"""Reproduce the report's Figures 2 and 3 on the gridworld of §2.1.7.

Run from the repository root::

    python -m examples.gridworld.run                 # 200 runs per learner -> docs/images/gridworld_*.png
    python -m examples.gridworld.run --n-runs 50 --output-dir /tmp/gw
    CI=1 python -m examples.gridworld.run            # smoke test: few runs and episodes, temporary folder
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import os
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypedDict

import numpy as np

from examples.gridworld.env import GridWorldEnv, GridWorldModel
from examples.gridworld.learners import TemperatureSchedule, run_sarsa, run_softmax_mc
from examples.gridworld.plots import plot_learning_curves, plot_value_function
from examples.gridworld.value_iteration import greedy_policy, rollout_return, value_iteration

REPO_ROOT = Path(__file__).resolve().parents[2]
VALUE_FIGURE = "gridworld_value.png"
LEARNING_FIGURE = "gridworld_learning.png"


def smoke_test_from_env() -> bool:
    """True when the ``CI`` environment variable is set to something other than ``""``, ``0`` or ``false``."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


@dataclass
class Args:
    """Settings of the Figure 2 / Figure 3 reproduction (report §2.1.7)."""

    seed: int = 0
    """seed of the experiment; each learner draws from its own stream spawned from it"""
    n_runs: int = 200
    """independent learning runs per learner (the report averages 200)"""
    n_episodes: int = 500
    """episodes per run"""
    max_episode_steps: int = 100
    """truncation length of an episode, so that random policies end"""
    epsilon: float = 0.1
    """exploration probability of ε-greedy SARSA (the report's value)"""
    sarsa_alpha: float = 0.1
    """SARSA step size"""
    sarsa_initial_q: float = 0.0
    """initial SARSA action value ("arbitrary" in Algorithm 2)"""
    mc_alpha: float = 0.05
    """constant step size of the softmax Monte Carlo update"""
    optimistic_q: float = 10.0
    """initial Q of the optimistic start: the goal reward, an upper bound on every return"""
    pessimistic_q: float = -100.0
    """initial Q of the pessimistic start: far below every optimal value"""
    initial_temperature: float = 5.0
    """Boltzmann temperature of the first episode"""
    final_temperature: float = 0.1
    """Boltzmann temperature after annealing (nearly greedy)"""
    anneal_episodes: int = 400
    """episodes over which the temperature falls geometrically"""
    afterstates: bool = True
    """share values between moves that lead to the same site (report footnote 4)"""
    output_dir: str | None = None
    """folder for the PNGs; docs/images of the repository, or a temporary folder under smoke_test"""
    smoke_test: bool = field(default_factory=smoke_test_from_env)
    """cut runs and episodes for CI; on by default when the CI environment variable is set"""


@dataclass(frozen=True)
class RunResult:
    """What :func:`main` produced.

    :param curves: learner name -> ``[R x E]`` returns.
    :param optimal_return: return of the value-iteration policy, rolled out in the env.
    :param value_figure: path of the Figure 2 PNG.
    :param learning_figure: path of the Figure 3 PNG.
    """

    curves: dict[str, np.ndarray]
    optimal_return: float
    value_figure: Path
    learning_figure: Path


def apply_smoke_test(args: Args) -> Args:
    """Copy of ``args`` with few runs and episodes when ``args.smoke_test`` is set.

    :param args: the settings.
    :return: the settings to run with.
    """
    if not args.smoke_test:
        return args
    return dataclasses.replace(args, n_runs=min(args.n_runs, 8), n_episodes=min(args.n_episodes, 30))


def resolve_output_dir(args: Args) -> Path:
    """Folder for the figures, created if needed.

    :param args: the settings.
    :return: the folder.
    """
    if args.output_dir is not None:
        folder = Path(args.output_dir)
    elif args.smoke_test:
        folder = Path(tempfile.mkdtemp(prefix="gridworld_smoke_"))
    else:
        folder = REPO_ROOT / "docs" / "images"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def learner_seeds(seed: int, n_learners: int) -> list[int]:
    """Independent integer seeds spawned from one experiment seed.

    :param seed: experiment seed.
    :param n_learners: number of seeds.
    :return: one seed per learner.
    """
    return [int(child.generate_state(1)[0]) for child in np.random.SeedSequence(seed).spawn(n_learners)]


class _CommonKwargs(TypedDict):
    """The keyword arguments all three learners of :func:`run_learners` share."""

    n_runs: int
    n_episodes: int
    afterstates: bool
    max_episode_steps: int


class _MonteCarloKwargs(_CommonKwargs):
    """The keyword arguments both softmax Monte Carlo learners share."""

    temperature: TemperatureSchedule
    alpha: float


def run_learners(args: Args, model: GridWorldModel) -> dict[str, np.ndarray]:
    """Run the three learners of Figure 3.

    :param args: the settings (after :func:`apply_smoke_test`).
    :param model: the gridworld.
    :return: learner name -> ``[R x E]`` returns.
    """
    sarsa_seed, pessimistic_seed, optimistic_seed = learner_seeds(args.seed, 3)
    schedule = TemperatureSchedule(args.initial_temperature, args.final_temperature, args.anneal_episodes)
    common: _CommonKwargs = {
        "n_runs": args.n_runs,
        "n_episodes": args.n_episodes,
        "afterstates": args.afterstates,
        "max_episode_steps": args.max_episode_steps,
    }
    mc: _MonteCarloKwargs = {"temperature": schedule, "alpha": args.mc_alpha, **common}
    return {
        "ε-greedy SARSA": run_sarsa(
            model,
            epsilon=args.epsilon,
            alpha=args.sarsa_alpha,
            initial_q=args.sarsa_initial_q,
            seed=sarsa_seed,
            **common,
        ),
        "softmax MC, pessimistic": run_softmax_mc(
            model, initial_q=args.pessimistic_q, seed=pessimistic_seed, **mc
        ),
        "softmax MC, optimistic": run_softmax_mc(
            model, initial_q=args.optimistic_q, seed=optimistic_seed, **mc
        ),
    }


def main(args: Args | None = None) -> RunResult:
    """Solve the gridworld by value iteration, run the learners and save Figures 2 and 3.

    :param args: the settings; :class:`Args` defaults when None.
    :return: the learning curves, the optimal return and the figure paths.
    """
    args = apply_smoke_test(args if args is not None else Args())
    env = GridWorldEnv(max_episode_steps=args.max_episode_steps)
    model = env.model
    solution = value_iteration(model)
    optimal_return = rollout_return(env, greedy_policy(solution.q_values))
    output_dir = resolve_output_dir(args)
    value_figure = output_dir / VALUE_FIGURE
    plot_value_function(model, solution.values, value_figure)

    start = time.perf_counter()
    curves = run_learners(args, model)
    elapsed = time.perf_counter() - start
    learning_figure = output_dir / LEARNING_FIGURE
    plot_learning_curves(curves, optimal_return, learning_figure, ylim=(-60.0, 5.0))

    print(f"optimal return (value iteration, {solution.n_iterations} sweeps): {optimal_return:g}")
    for name, returns in curves.items():
        print(
            f"{name:>24}: first 10 episodes {returns[:, :10].mean():8.2f}, "
            f"last 20 episodes {returns[:, -20:].mean():7.2f}"
        )
    print(f"learners: {args.n_runs} runs x {args.n_episodes} episodes each in {elapsed:.1f} s")
    print(f"saved {value_figure} and {learning_figure}")
    return RunResult(curves, optimal_return, value_figure, learning_figure)


def _field_help(cls: type) -> dict[str, str]:
    """Field docstrings of a dataclass, read from its source (the cleanrl convention)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    helps: dict[str, str] = {}
    for node, following in zip(body, body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant):
                helps[node.target.id] = str(following.value.value)
    return helps


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Command-line flags ``--field-name`` for every :class:`Args` field.

    :param argv: arguments without the program name; ``sys.argv[1:]`` when None.
    :return: the settings.
    """
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    helps = _field_help(Args)
    defaults = Args()
    for item in dataclasses.fields(Args):
        flag = "--" + item.name.replace("_", "-")
        default = getattr(defaults, item.name)
        if isinstance(default, bool):
            parser.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=default, help=helps[item.name]
            )
        else:
            kind = {"int": int, "float": float}.get(str(item.type), str)
            parser.add_argument(flag, type=kind, default=default, help=helps[item.name])
    return Args(**vars(parser.parse_args(argv)))


if __name__ == "__main__":
    main(parse_args())
