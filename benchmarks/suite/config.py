"""Algorithms, their documented settings, and the specification of one benchmark run.

The SAC and PPO settings come from `spec/sb3_contract.md`:

* ``*-default``: the SB3 2.9.2 constructor defaults (§8.1), nothing changed.
* ``sac-tuned``: the RL-Zoo "PyBullet anchor" of §8.3 / §9.3 (``learning_rate 7.3e-4``, ``buffer_size 3e5``,
  ``batch_size 256``, ``gamma 0.98``, ``tau 0.02``, ``train_freq`` = ``gradient_steps`` = 8,
  ``learning_starts`` 10k), with ``learning_starts`` capped at a tenth of the budget so tiny budgets
  still learn.
* ``ppo-tuned``: the Pendulum/PyBullet-style recipe of §9.3 (``VecNormalize`` on observations and rewards,
  ``n_envs 8``, ``n_steps 512``, ``gamma 0.99``, ``gae_lambda 0.95``, ``use_sde`` with ``sde_sample_freq 4``
  from the zoo's Pendulum entry).

PILCO runs take the library's own defaults (the 2014 agent's settings live in `spec/pilco_math.md` §7) and
only choose the policy class; extra constructor kwargs can be passed from the CLI.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from heli_gym import FULL_FLIGHT_STEPS

#: Control period of the simulator (s); experience time = env steps × DT (spec heli_competition §4).
DT_S = 0.1
#: Length of a full competition episode: a "10-minute flight" (spec heli_competition §4.1, §5).
FLIGHT_STEPS = FULL_FLIGHT_STEPS
#: The ten 2009 training MDPs (spec heli_competition §7.1).
ALL_MDPS = tuple(range(10))
#: Offset of the evaluation seeds, far from any training seed (training uses ``seed`` .. ``seed + n_envs``).
EVAL_SEED_OFFSET = 1_000_000
#: The suite's own code, keyed beside ``sb3_pilco/`` and ``heli_gym/`` in every record (``records.code_key``):
#: the runner, and the two entry points that turn a command line into :class:`RunSpec` s.
CODE_FILES = ("benchmarks/heli_suite.py", "benchmarks/pilco_learn.py", "benchmarks/suite")


@dataclass(frozen=True)
class AlgoSpec:
    """One benchmarked algorithm variant.

    :param name: the CLI name, e.g. ``"sac-tuned"``.
    :param family: ``"weak"``, ``"sac"``, ``"ppo"`` or ``"pilco"``; selects the runner.
    :param description: one line for the report.
    :param kwargs: constructor kwargs beyond the defaults (JSON-serialisable).
    :param n_envs: training envs (PPO may use several; SAC and PILCO use one).
    :param normalize: wrap the training env in ``VecNormalize`` (obs and reward).
    :param default_budget: env steps when the CLI gives none.
    :param default_eval_every: env steps between learning-curve evaluations (PILCO: after each trial).
    :param prior_knowledge: what the method is told about the problem (Table 2's last row).
    """

    name: str
    family: str
    description: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 1
    normalize: bool = False
    default_budget: int = 0
    default_eval_every: int = 0
    prior_knowledge: str = "None"


ALGOS: dict[str, AlgoSpec] = {
    spec.name: spec
    for spec in (
        AlgoSpec(
            name="weak",
            family="weak",
            description="Competition weak baseline (fixed linear controller, spec heli_competition §9.1)",
            prior_knowledge="Hand-designed controller",
        ),
        *(
            AlgoSpec(
                name=f"pilco-{short}",
                family="pilco",
                description=f"sb3_pilco PILCO, {policy}, library defaults",
                kwargs={"policy": policy},
                default_budget=30_000,
            )
            for short, policy in (("linear", "LinearPolicy"), ("rbf", "RBFPolicy"))
        ),
        AlgoSpec(
            name="sac-default",
            family="sac",
            description="SB3 SAC, constructor defaults (sb3_contract §8.1)",
            default_budget=100_000,
            default_eval_every=5_000,
        ),
        AlgoSpec(
            name="sac-tuned",
            family="sac",
            description="SB3 SAC, RL-Zoo PyBullet anchor (sb3_contract §8.3, §9.3)",
            kwargs={
                "learning_rate": 7.3e-4,
                "buffer_size": 300_000,
                "batch_size": 256,
                "gamma": 0.98,
                "tau": 0.02,
                "train_freq": 8,
                "gradient_steps": 8,
                "learning_starts": 10_000,
            },
            default_budget=100_000,
            default_eval_every=5_000,
        ),
        AlgoSpec(
            name="ppo-default",
            family="ppo",
            description="SB3 PPO, constructor defaults, 1 env (sb3_contract §8.1)",
            default_budget=500_000,
            default_eval_every=25_000,
        ),
        AlgoSpec(
            name="ppo-tuned",
            family="ppo",
            description="SB3 PPO, VecNormalize, 8 envs, n_steps 512, gSDE (sb3_contract §9.3)",
            kwargs={
                "n_steps": 512,
                "gamma": 0.99,
                "gae_lambda": 0.95,
                "use_sde": True,
                "sde_sample_freq": 4,
            },
            n_envs=8,
            normalize=True,
            default_budget=500_000,
            default_eval_every=25_000,
        ),
    )
}


@dataclass(frozen=True)
class RunSpec:
    """Everything one independent run needs; picklable, so it crosses process and Ray boundaries.

    :param algo: a key of :data:`ALGOS`.
    :param mdp: the 2009 training MDP (0..9).
    :param seed: training seed (policy init and the training env's noise).
    :param budget_steps: real env steps of training (0 for the weak baseline).
    :param eval_every: env steps between learning-curve evaluations (SAC/PPO).
    :param eval_episodes: flights of the final evaluation (0: none).
    :param curve_episodes: flights per learning-curve checkpoint (0: no checkpoints).
    :param out_dir: the suite's output folder (string, so the spec stays JSON-friendly).
    :param env_kwargs: extra ``gym.make`` kwargs, the same for training and evaluation.
    :param extra_kwargs: algorithm constructor kwargs overriding the documented settings (PILCO: the
        ``--set`` overrides of ``pilco_learn.py``).
    :param stop_on_success: stop training ``extra_trials`` trials after the first full-length training
        flight (the stop rule, :class:`benchmarks.suite.progress.StopRule`).
    :param max_wall_s: stop training after this many seconds (0: no limit).
    :param save_model: save the trained model next to the run JSON.
    :param torch_threads: ``torch.set_num_threads`` in the worker (0: leave torch's own setting, as
        ``pilco_learn.py`` does, so that PILCO's ``n_threads="auto"`` sees the machine's threads).
    :param vec_env: ``"auto"`` (HeliVecEnv for several PPO envs when it imports), ``"dummy"`` or ``"heli"``.
    :param resume: SAC/PPO: go on from the run's resume state under ``<out>/resume/<run_id>/`` when there is
        one with the same settings (``False``: start over; the old state is replaced at the first checkpoint).
    :param task: the task's name (``""``: ``mdp<mdp>``; ``sampled<k>`` for a drawn task).
    :param wind_params: a drawn task's raw wind (``benchmarks.suite.tasks.sampled_tasks``), or ``None``.
    :param label: the name of the configuration (``pilco_learn.py --label``); part of the run id.
    :param extra_trials: trials flown after the first full flight before stopping (with ``stop_on_success``).
    :param max_trials: stop after this many trials without a full flight (0: no limit).
    :param verbose: the learner's ``verbose``.
    :param checkpoint_dir: PILCO: save the model after every trial into this folder
        (``CheckpointEveryTrial``).
    """

    algo: str
    mdp: int
    seed: int
    budget_steps: int
    eval_every: int
    eval_episodes: int
    curve_episodes: int
    out_dir: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    extra_kwargs: dict[str, Any] = field(default_factory=dict)
    stop_on_success: bool = False
    max_wall_s: float = 0.0
    save_model: bool = False
    torch_threads: int = 1
    vec_env: str = "auto"
    resume: bool = True
    task: str = ""
    wind_params: tuple[float, ...] | None = None
    label: str = ""
    extra_trials: int = 0
    max_trials: int = 0
    verbose: int = 0
    checkpoint_dir: str | None = None

    @property
    def task_name(self) -> str:
        """The task's name: :attr:`task`, or ``mdp<mdp>``."""
        return self.task or f"mdp{self.mdp}"

    @property
    def run_id(self) -> str:
        """Stable name of the run, used for its JSON and model files: ``algo[_label]_task_seedS``."""
        label = f"_{self.label}" if self.label else ""
        return f"{self.algo}{label}_{self.task_name}_seed{self.seed}"

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        """The env kwargs of training and evaluation: :attr:`env_kwargs` and the task's ``wind_params``."""
        if self.wind_params is None:
            return dict(self.env_kwargs)
        return {**self.env_kwargs, "wind_params": list(self.wind_params)}

    @property
    def algo_spec(self) -> AlgoSpec:
        """The :class:`AlgoSpec` of :attr:`algo`."""
        try:
            return ALGOS[self.algo]
        except KeyError as e:
            raise ValueError(f"unknown algorithm {self.algo!r}; choose from {sorted(ALGOS)}") from e

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy of the fields."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        """The spec a record's ``spec`` holds; fields it lacks (an older record) take their defaults."""
        names = {f.name for f in dataclasses.fields(cls)}
        fields = {k: v for k, v in data.items() if k in names}
        if fields.get("wind_params") is not None:
            fields["wind_params"] = tuple(fields["wind_params"])
        return cls(**fields)


def eval_seeds(seed: int, n_flights: int) -> list[int]:
    """Seeds of the evaluation flights of a run trained with ``seed``; disjoint from every training seed.

    The same seeds are used at every checkpoint (common random numbers make the curve less noisy).
    """
    return [EVAL_SEED_OFFSET + 1_000 * seed + i for i in range(n_flights)]


def resolve_per_algo(values: dict[str, int], algo: str, fallback: int) -> int:
    """Look ``algo`` up in a CLI ``KEY=VALUE`` mapping: exact name, then family, then ``fallback``."""
    family = ALGOS[algo].family
    if algo in values:
        return values[algo]
    if family in values:
        return values[family]
    return fallback
