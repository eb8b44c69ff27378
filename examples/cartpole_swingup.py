"""PILCO swings up the cart-pole with pilco-matlab's settings, until the evaluation says the pole is up.

Usage::

    python examples/cartpole_swingup.py                          # seed 0 -> runs/cartpole_swingup/seed0/
    python examples/cartpole_swingup.py --seed 1 --cost reward_model

The env is ``examples/CartPoleSwingUp-v0`` (``examples/envs/cartpole_swingup.py``), pilco-matlab's
``scenarios/cartPole/``. The settings are those of its ``settings_cp.m`` where PILCO has them:

* the nonlinear ``"RBFPolicy"`` with ``nc = 10`` basis functions (a linear policy cannot swing up);
* the planning horizon fixed at ``H = ceil(T / dt) = 40`` steps (``T = 4`` s, ``dt = 0.1`` s), the episode;
* ``J = 1`` random episode of ``H`` steps first (``n_initial_transitions = 40``);
* ``opt.length = 150``: 150 L-BFGS iterations per policy optimisation, all of them
  (``policy_opt_stall=None``: pilco-matlab's ``minimize`` has no stall rule, and PILCO's default rule, tuned
  on the helicopter, ended 13 of the swing-up's 14 optimisations after the first after 11–46 evaluations,
  on plateaus of ``J``: ``benchmarks/results/classic_control/cartpole_stall_d693cdc.json``);
  ``dynmodel.induce``: 300 inducing inputs once the data outgrow 300 transitions;
* ``plant.noise``: observation noise of std 0.01 on every entry (the reward uses the true state);
* ``N = 15``: at most 15 trials;
* the known cost of ``loss_cp.m`` (``--cost saturating``, the default, as pilco-matlab uses it): the
  saturating cost of the tip's distance from the upright target tip, width 0.25 m, moment-matched through the
  sin/cos of the angle (:class:`CartPoleLoss`). ``--cost reward_model`` learns the cost from the rewards
  instead (PILCO's default, no prior knowledge; the env's reward is ``-loss_cp``).

Where PILCO's own defaults differ from ``settings_cp.m``, the defaults are kept: the RBF centres start at
visited states (``rbf_centres="data"``; pilco-matlab draws them from the start distribution, where they
collapse onto one point, ``docs/modules/pilco.md``), and the GP fit's budget is ``gp_train_iters``.

After every trial the policy that just flew is evaluated over ``--n-eval-episodes`` (10) episodes from the
env's own reset (``evaluate_policy``, a separate env, seed + 10000). **Solved** (the rule of this script, not
pilco-matlab's, which has none and runs its ``N`` trials): in every evaluation episode the pole tip stays
within ``--solved-tip-distance`` (0.1 m) of the upright target tip at each step of the last
``--solved-steps`` (10 steps, 1 s) of the episode. Learning stops at the first solved evaluation or after
``--max-trials`` trials. The script prints trials, experience (env steps × 0.1 s, the random episode
included), wall time (evaluations excluded) and the evaluation return, and writes ``model.zip``,
``summary.json`` and ``swingup.gif`` (one evaluation episode of the final policy) to ``<out-dir>/seed<S>/``.

With the ``CI`` environment variable set (``smoke_test``), episodes, budgets and the trial cap are tiny.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: ``examples.envs``

from examples.envs import CARTPOLE_SWINGUP_ID  # noqa: E402  (registers examples/CartPoleSwingUp-v0)
from examples.envs.cartpole_swingup import (  # noqa: E402
    COST_WIDTH,
    DEFAULT_PARAMS,
    DT,
    MAX_EPISODE_STEPS,
    MEASUREMENT_NOISE_STD,
    OBSERVATION_LAYOUT,
)
from sb3_pilco import PILCO  # noqa: E402
from sb3_pilco.common.numerics import DTYPE  # noqa: E402
from sb3_pilco.costs import SaturatingCost  # noqa: E402
from sb3_pilco.moment_matching.trig import trig_moments  # noqa: E402
from sb3_pilco.moment_matching.types import GaussianMoments  # noqa: E402

try:  # run as a script, or imported with examples/ on sys.path
    import _trials
    from _args import parse_dataclass_args
except ModuleNotFoundError:  # imported as part of the ``examples`` package
    from examples import _trials
    from examples._args import parse_dataclass_args

ENV_ID = CARTPOLE_SWINGUP_ID
ANGLE = OBSERVATION_LAYOUT.angle_indices[0]  # theta, entry 3 (settings_cp.m angi = [4])
TARGET_ANGLE = math.pi  # upright (settings_cp.m cost.target = [0 0 0 pi])
SMOKE_EPISODE_STEPS = 10
SMOKE_MAX_TRIALS = 2


class CartPoleLoss:
    """pilco-matlab's ``loss_cp.m`` as a PILCO cost block: the saturating cost of the tip's distance.

    ``loss_cp.m`` appends ``[sin θ, cos θ]`` to the state ``[x, dx, dθ, θ]`` (``gTrig``) and applies
    ``lossSat`` with the target ``[0, 0, 0, π, sin π, cos π]`` and ``W = Q / cw²``, where ``Q`` picks
    ``(x + l sin θ)² + l² (cos θ + 1)²``, the squared distance ``d²`` of the tip from the upright target tip
    (``cost.p = l = 0.5``, ``cost.width = cw = 0.25``). For a state ``N(m, S)`` the augmented state is taken
    as Gaussian with the exact moments of the trig block, as in ``loss_cp.m``; the block's ``cross`` is
    ``S⁻¹ Cov[x, c] = [I, V_trig] · V_sat`` (Stein's lemma, ``sb3_pilco.moment_matching.compose``). At a point
    it is the env's :func:`~examples.envs.cartpole_swingup.saturating_loss`, i.e. minus its reward.

    :param pole_length: ``l`` in m.
    :param width: ``cw`` in m.
    """

    def __init__(self, pole_length: float = DEFAULT_PARAMS.pole_length, width: float = COST_WIDTH) -> None:
        self.pole_length, self.width = float(pole_length), float(width)
        target = torch.tensor(
            [0.0, 0.0, 0.0, TARGET_ANGLE, 0.0, -1.0], dtype=DTYPE
        )  # sin pi = 0, cos pi = -1
        q = torch.zeros(6, 6, dtype=DTYPE)
        q[0, 0], q[0, 4], q[4, 0], q[4, 4] = 1.0, self.pole_length, self.pole_length, self.pole_length**2
        q[5, 5] = self.pole_length**2
        self._cost = SaturatingCost(target, q, width=self.width)

    def __call__(self, mean: torch.Tensor, cov: torch.Tensor) -> GaussianMoments:
        """Moments of the cost for ``x ~ N(mean (..., 4), cov (..., 4, 4))``."""
        trig = trig_moments(mean, cov, indices=[ANGLE])
        cov_x_trig = cov @ trig.cross  # Cov[x, (sin, cos)]
        joint_mean = torch.cat([mean, trig.mean], -1)
        joint_cov = torch.cat(
            [torch.cat([cov, cov_x_trig], -1), torch.cat([cov_x_trig.transpose(-1, -2), trig.cov], -1)], -2
        )
        out = self._cost.moments(joint_mean, joint_cov)
        eye = torch.eye(mean.shape[-1], dtype=mean.dtype, device=mean.device).expand(
            trig.cross.shape[:-1] + (-1,)
        )
        return GaussianMoments(out.mean, out.cov, torch.cat([eye, trig.cross], -1) @ out.cross)

    def __repr__(self) -> str:
        return f"CartPoleLoss(pole_length={self.pole_length}, width={self.width})"


@dataclass
class Args:
    seed: int = 0
    """seed of PILCO and of the env's noise (the evaluation env gets seed + 10000)"""
    max_trials: int = 15
    """stop after this many trials without a solved evaluation (settings_cp.m ``N = 15``)"""
    cost: str = "saturating"
    """``saturating``: the known cost of loss_cp.m (pilco-matlab's); ``reward_model``: learned from the
    rewards (PILCO's default)"""
    policy_opt_iters: int = 150
    """L-BFGS iterations per policy optimisation (settings_cp.m ``opt.length = 150``)"""
    observation_noise_std: float = MEASUREMENT_NOISE_STD
    """std of the noise on every observed entry (settings_cp.m ``plant.noise``: 0.01)"""
    n_eval_episodes: int = 10
    """evaluation episodes after every trial, from the env's own reset"""
    solved_tip_distance: float = 0.1
    """[m] solved: the tip within this distance of the upright target tip ..."""
    solved_steps: int = 10
    """... at each of the last this many steps (10: 1 s) of every evaluation episode"""
    n_threads: str = "auto"
    """threads of the moment-matching kernel while learning: ``auto`` (at most 2) or a number"""
    out_dir: str = "runs/cartpole_swingup"
    """folder for the model, the summary, the GIF and TensorBoard logs (a sub-folder per seed)"""
    tensorboard: bool = False
    """write TensorBoard logs"""
    gif: bool = True
    """write a GIF of one evaluation episode of the final policy"""
    verbose: int = 1
    """0 quiet, 1 PILCO's log table after every trial"""
    smoke_test: bool = field(default_factory=lambda: bool(os.environ.get("CI")))
    """tiny budgets (default: on when the ``CI`` environment variable is set)"""

    @property
    def episode_steps(self) -> int:
        return SMOKE_EPISODE_STEPS if self.smoke_test else MAX_EPISODE_STEPS

    @property
    def trial_cap(self) -> int:
        return min(self.max_trials, SMOKE_MAX_TRIALS) if self.smoke_test else self.max_trials

    def pilco_kwargs(self) -> dict[str, Any]:
        """Constructor settings of PILCO (the policy is ``"RBFPolicy"``), JSON-friendly but for the cost."""
        horizon = self.episode_steps  # settings_cp.m H = ceil(T/dt), fixed
        kwargs: dict[str, Any] = dict(
            n_initial_transitions=self.episode_steps,  # settings_cp.m J = 1 random episode
            horizon=horizon,
            horizon_increment=0,
            max_horizon=horizon,
            cost=self.cost,
            policy_opt_iters=self.policy_opt_iters,
            policy_opt_stall=None,  # minimize.m runs the whole opt.length budget: no stall rule
            n_inducing=300,  # settings_cp.m dynmodel.induce = zeros(300, 0, 1)
            policy_kwargs=dict(controller_kwargs=dict(n_basis=10)),  # settings_cp.m nc = 10
            n_threads=self.n_threads if self.n_threads == "auto" else int(self.n_threads),
            seed=self.seed,
            verbose=self.verbose,
        )
        if self.smoke_test:
            kwargs.update(
                policy_opt_iters=3, gp_train_iters=5, policy_kwargs=dict(controller_kwargs=dict(n_basis=4))
            )
        return kwargs

    def settings(self) -> dict[str, Any]:
        """What the run was made with: the arguments, PILCO's settings and the episode length."""
        return {
            "env": ENV_ID,
            "policy": "RBFPolicy",
            "args": {k: v for k, v in asdict(self).items() if k not in ("out_dir", "verbose")},
            "pilco": {k: v for k, v in self.pilco_kwargs().items() if k != "verbose"},
            "episode_steps": self.episode_steps,
            "max_trials": self.trial_cap,
        }


def parse_args(argv: list[str] | None = None) -> Args:
    """Build :class:`Args` from the command line (one ``--name`` option per field)."""
    return parse_dataclass_args(Args, argv, description=__doc__)


def make_env(args: Args, render_mode: str | None = None) -> gym.Env:
    """The swing-up with the run's observation noise and episode length."""
    return gym.make(
        ENV_ID,
        render_mode=render_mode,
        observation_noise_std=args.observation_noise_std,
        max_episode_steps=args.episode_steps,
    )


def is_solved(evaluation: _trials.Evaluation, tip_distance: float, steps: int) -> bool:
    """Every episode's tip within ``tip_distance`` of the target at each of its last ``steps`` steps."""
    episodes = evaluation.infos.get("tip_distance", [])
    return bool(episodes) and all(len(d) >= steps and max(d[-steps:]) <= tip_distance for d in episodes)


def learn(args: Args) -> tuple[_trials.LearningResult, dict[str, Any]]:
    """Learn the swing-up with ``args``; return the result and the JSON summary (nothing is written)."""
    kwargs = args.pilco_kwargs()
    if kwargs["cost"] == "saturating":
        kwargs["cost"] = CartPoleLoss()
    tb = str(Path(args.out_dir) / f"seed{args.seed}" / "tb") if args.tensorboard else None
    model = PILCO("RBFPolicy", make_env(args), tensorboard_log=tb, **kwargs)
    result = _trials.learn_until_solved(
        model,
        lambda: make_env(args),
        lambda e: is_solved(e, args.solved_tip_distance, args.solved_steps),
        max_trials=args.trial_cap,
        n_eval_episodes=args.n_eval_episodes,
        eval_seed=args.seed + _trials.EVAL_SEED_OFFSET,
        info_keys=("tip_distance",),
    )
    summary = {"env": ENV_ID, **_trials.summary_dict(result, seed=args.seed, settings=args.settings())}
    final = result.evaluations[-1] if result.evaluations else None
    summary["eval_final_tip_distance"] = [d[-1] for d in final.infos["tip_distance"]] if final else []
    return result, summary


def write_gif(model: PILCO, args: Args, path: Path) -> int:
    """Render one evaluation episode (the first evaluation start) of ``model``; return its frame count."""
    from PIL import Image

    env = make_env(args, render_mode="rgb_array")
    frames = []
    try:
        obs, _ = env.reset(seed=args.seed + _trials.EVAL_SEED_OFFSET)
        frames.append(env.render())
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(action)
            frames.append(env.render())
            done = terminated or truncated
    finally:
        env.close()
    images = [Image.fromarray(np.asarray(frame)) for frame in frames]
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * DT), loop=0)
    return len(images)


def main(args: Args | None = None) -> dict[str, Any]:
    """Learn, save the model, the summary and the GIF under ``<out_dir>/seed<S>/``; return the summary."""
    args = args or parse_args()
    out = Path(args.out_dir) / f"seed{args.seed}"
    out.mkdir(parents=True, exist_ok=True)
    result, summary = learn(args)
    result.model.save(out / "model.zip")
    summary["model"] = str(out / "model.zip")
    if args.gif:
        summary["gif_frames"] = write_gif(result.model, args, out / "swingup.gif")
        summary["gif"] = str(out / "swingup.gif")
    _trials.write_summary(out / "summary.json", summary)
    status = (
        f"solved at trial {summary['solved_at_trial']}"
        if summary["solved"]
        else f"not solved within {args.trial_cap} trials"
    )
    print(
        f"cart-pole swing-up, seed {args.seed}: {status}; {_trials.describe(summary)}. "
        f"Summary: {out / 'summary.json'}"
    )
    return summary


if __name__ == "__main__":
    main()
