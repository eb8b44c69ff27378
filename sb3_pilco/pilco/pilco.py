"""PILCO (Deisenroth & Rasmussen, ICML 2011) as a Stable-Baselines3 algorithm.

The loop follows sb3-contrib's ARS (``sb3_contrib/ars/ars.py``): :class:`PILCO` subclasses ``BaseAlgorithm``
directly and owns its ``learn()``. One iteration, after the random initial data, is:

1. fit the dynamics GP (and the reward GP) to all data (:mod:`sb3_pilco.models.fitting`);
2. optimise the policy on the predicted cost ``J(θ)`` (:mod:`sb3_pilco.pilco.planning`);
3. fly it (a *trial*), re-flying up to ``max_reruns`` times while shorter than ``ΔN_l``, and add at most
   ``ΔN_u`` transitions per flight (report §4.3.3, §4.4; :mod:`sb3_pilco.pilco.experience`).

Logger keys: :mod:`sb3_pilco.pilco.logging`; checks: :mod:`sb3_pilco.pilco._validation`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import VecEnv

from sb3_pilco.common.files import atomic_save
from sb3_pilco.common.numerics import DTYPE, learning_threads, resolve_threads
from sb3_pilco.models import DynamicsGP, RewardModel
from sb3_pilco.models.data import TransitionDataset
from sb3_pilco.models.fitting import FitSettings, fit_models, restore_models
from sb3_pilco.pilco import _loading, diagnostics, experience, planning
from sb3_pilco.pilco import logging as pilco_logging
from sb3_pilco.pilco._compat import resolve_gradient_checkpointing, upgrade_saved_state
from sb3_pilco.pilco._validation import (
    check_angle_indices,
    check_delta_indices,
    check_env,
    check_settings,
    check_stall,
    check_start_components,
)
from sb3_pilco.pilco.diagnostics import PhaseTimes
from sb3_pilco.pilco.optimise import OptimisationResult
from sb3_pilco.pilco.policies import LinearPolicy, MlpPolicy, PILCOPolicy, RBFPolicy
from sb3_pilco.pilco.start_state import StartDistribution

if TYPE_CHECKING:
    from sb3_pilco.trajectory import Trajectory

SelfPILCO = TypeVar("SelfPILCO", bound="PILCO")


class PILCO(BaseAlgorithm):
    """PILCO: Probabilistic Inference for Learning COntrol, with the helicopter modifications of the report.

    Paper: https://dl.acm.org/doi/10.5555/3104482.3104541 (Deisenroth & Rasmussen, ICML 2011); the modified
    algorithm (learned reward model with a pessimistic cost transform, growing horizon, ``ΔN_u``/``ΔN_l`` data
    rules, NLPD data selection) is from the MEng report "Data-Efficient Reinforcement Learning for Autonomous
    Helicopters" (§4), whose 2014 agent is pmediano/helicopterRL (``spec/pilco_math.md`` §7). Reference
    implementation: UCL-SML/pilco-matlab. User guide, every default and its source: ``docs/modules/pilco.md``.

    One environment (a gymnasium env or a 1-env VecEnv), a 1-D ``Box`` observation and a bounded 1-D ``Box``
    action. ``num_timesteps`` counts real env steps; ``total_timesteps`` is a lower bound (the current flight
    is finished, DLR-RM/stable-baselines3#1150).

    :param policy: ``"MlpPolicy"`` / ``"LinearPolicy"`` (linear controller, the default), ``"RBFPolicy"``
        (RBF controller), or a :class:`~sb3_pilco.pilco.policies.PILCOPolicy` subclass.
    :param env: the environment (or its registered id).
    :param learning_rate: L-BFGS step size, a float or a schedule (1 suits the strong-Wolfe line search).
    :param n_initial_transitions: random transitions before the first model fit (pmediano ``n_init = 100``).
    :param horizon: planning horizon ``H`` of the first policy optimisation (pmediano: 5).
    :param horizon_increment: added to ``H`` before every later optimisation (report §4.3.2; pmediano +5).
    :param max_horizon: cap of the growing horizon.
    :param max_new_transitions: ``ΔN_u``, most transitions one flight adds (pmediano: 100).
    :param min_trial_length: ``ΔN_l``, shortest flight accepted before re-flying; ``None``: the horizon.
    :param max_reruns: re-flights of one policy while the flight is shorter than ``ΔN_l`` (each is a trial;
        0: off, since a deterministic policy mostly re-flies the same crash; pmediano: 10).
    :param keep_short_flights: also add the data of rejected (too short) flights (pmediano aggregates them).
    :param data_selection: ``"nlpd"``: the ``ΔN_u`` transitions of a long flight with the highest NLPD under
        the dynamics GP (report §4.4), or ``"first"``: its first ``ΔN_u`` (pmediano).
    :param cost: ``"reward_model"`` (no prior knowledge: a GP learns ``C(r)`` from the states, report §4.1),
        ``"saturating"`` (known cost around ``cost_kwargs["target"]``, report eq. 28) or a cost block
        ``(mean (..., D), cov (..., D, D)) -> GaussianMoments``.
    :param cost_transform: ``"pessimistic"`` ``C(r) = −exp(r/r0)`` (report eq. 26) or ``"optimistic"``
        ``C(r) = 1 − exp(r/r0)`` (:mod:`sb3_pilco.models.reward`).
    :param reward_scale: ``r0`` of the transform (pmediano ``reward2loss``: 5; report §4.1: 10).
    :param cost_kwargs: for ``cost="saturating"``: ``target`` ``(D,)`` (zeros), ``width`` (1), ``weight``.
    :param gp_train_iters: L-BFGS budget of each GP output's hyperparameter fit (``train_gp(max_iter=...)``).
    :param policy_opt_iters: L-BFGS iterations per policy optimisation (pmediano: 50 line searches).
    :param policy_opt_max_evals: most evaluations of ``J`` per optimisation (``1.25·policy_opt_iters``).
    :param policy_restarts: restarts after a NaN/inf objective or a failed Cholesky at the start point.
    :param policy_opt_stall: ``(evals, rtol)``: end a policy optimisation early once the best ``J`` has
        improved by at most ``rtol·|J|`` over the last ``evals`` evaluations. Default ``(10, 1e-3)``: on the
        recorded traces of MDP 0 it stops the flat tails after 28–29 of 53–59 evaluations, below the
        full-budget ``J`` (``benchmarks/results/planning/stall_rules.json``). None: every optimisation spends
        its budget (the behaviour before this default, and pilco-matlab's).
    :param policy_opt_precondition: search over the policy parameters in units of the spread of the policy
        input over the data (gains per input std, RBF centres in input stds; a diagonal change of variables,
        :meth:`~sb3_pilco.pilco.policies.PILCOPolicy.optimisation_scales`). On (default): it reaches the same
        ``J`` in fewer evaluations, and with ``policy_opt_stall=(10, 1e-3)`` MDPs 0–9 flew in a median of
        4.5 flights against 7 (``docs/modules/pilco.md``, *Speed*). Off: the parameters' own units, as
        pilco-matlab.
    :param sparse_threshold: use the sparse (FITC) dynamics GP above this many transitions: an int (default
        300), ``"auto"`` (``n_inducing``: once the data outgrow the inducing set, as pilco-matlab's ``N > M``;
        cheaper, but it learned in more flights on MDPs 1, 5 and 6, see the docs) or None (never).
    :param n_inducing: inducing inputs of the sparse GP.
    :param gp_kwargs: extra dynamics-GP arguments: ``noise_floor``; sparse only: ``learn_inducing``
        (default False: a random data subset, each output trained alone, seconds instead of minutes).
    :param snr_threshold: per-output signal-to-noise ratio above which noise is added (report §4.3.1).
    :param start_var_floor: variance added to the estimated start covariance (pmediano ``Σ0 = 1e-4·I``).
    :param start_components: plan from one start Gaussian (1, the default: PILCO's ``mu0Sim``/``S0Sim``), from
        a mixture of at most this many Gaussians clustered from the observed starts (``J = Σ_k w_k J_k``,
        K rollouts batched), or ``"auto"``: 8 when the starts are wide (as for ``Pendulum-v1``), else 1
        (:mod:`sb3_pilco.pilco.start_state`).
    :param rbf_centres: where the RBF controller's centres (pseudo-inputs) start, set before the first policy
        optimisation. ``"data"`` (default): at ``n_basis`` of the visited states (the random initial data),
        spread over them by a farthest-point selection, with lengthscales equal to the spread of the policy
        input over those states
        (:meth:`~sb3_pilco.pilco.policies.PILCOPolicy.reset_controller_from_states`). ``"start"``: drawn from
        the estimated start distribution ``N(μ0, Σ0)`` with lengthscales 1, as pilco-matlab's
        ``settings_cp.m``; with a nearly fixed start (a swing-up) these centres collapse onto one point and
        the policy can hardly act differently in different parts of the state space. Ignored by the linear
        controller.
    :param angle_indices: observation entries that are angles (sin/cos-augmented); ``None`` reads them from
        the env's ``observation_layout`` when it has one.
    :param n_threads: threads of the fused moment-matching kernel while learning, torch itself on one
        thread (restored afterwards), so that what is learned does not depend on it: an int, ``"auto"``
        (default: ``min(2, torch.get_num_threads())``, so ``OMP_NUM_THREADS`` caps it), or None (leave
        torch's setting, the kernel takes as many). Run side-by-side jobs with ``n_threads=1``.
    :param log_figures: log the cost and NLPD figures (TensorBoard only).
    :param gradient_checkpointing: ``torch.utils.checkpoint`` per predicted step of the policy optimisation
        (less memory, about twice the time). None (default): off. Not to be confused with
        :class:`~sb3_pilco.pilco.callbacks.CheckpointEveryTrial`, which saves the model.
    :param policy_kwargs: extra arguments of the policy (:class:`~sb3_pilco.pilco.policies.PILCOPolicy`).
    :param stats_window_size: episodes in ``rollout/ep_rew_mean`` (``spec/sb3_contract.md`` §5.7).
    :param tensorboard_log: TensorBoard log folder (None: none).
    :param verbose: 0 silent, 1 info (the stdout log table), 2 debug.
    :param seed: seed of every random draw (torch, numpy, the env, the action space).
    :param device: torch device; PILCO's float64 maths runs on the CPU.
    :param _init_setup_model: build the model at construction (``load`` passes False).
    :param checkpoint: deprecated name of ``gradient_checkpointing`` (a ``DeprecationWarning``; giving both
        is a ``ValueError``).
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "RBFPolicy": RBFPolicy,
        "LinearPolicy": LinearPolicy,
    }
    policy: PILCOPolicy

    def __init__(
        self,
        policy: str | type[PILCOPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1.0,
        n_initial_transitions: int = 100,
        horizon: int = 5,
        horizon_increment: int = 10,
        max_horizon: int = 60,
        max_new_transitions: int = 100,
        min_trial_length: int | None = None,
        max_reruns: int = 0,
        keep_short_flights: bool = True,
        data_selection: str = "nlpd",
        cost: str | planning.CostBlock = "reward_model",
        cost_transform: str = "pessimistic",
        reward_scale: float = 5.0,
        cost_kwargs: dict[str, Any] | None = None,
        gp_train_iters: int = 100,
        policy_opt_iters: int = 50,
        policy_opt_max_evals: int | None = None,
        policy_restarts: int = 2,
        policy_opt_stall: tuple[int, float] | None = (10, 1e-3),
        policy_opt_precondition: bool = True,
        sparse_threshold: int | str | None = 300,
        n_inducing: int = 200,
        gp_kwargs: dict[str, Any] | None = None,
        snr_threshold: float = 500.0,
        start_var_floor: float = 1e-4,
        start_components: int | str = 1,
        rbf_centres: str = "data",
        angle_indices: tuple[int, ...] | list[int] | None = None,
        n_threads: int | str | None = "auto",
        log_figures: bool = True,
        gradient_checkpointing: bool | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 1,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        _init_setup_model: bool = True,
        checkpoint: bool | None = None,
    ) -> None:
        if env is None and _init_setup_model:
            raise ValueError("PILCO needs an environment (env=None is only valid inside PILCO.load)")
        gradient_checkpointing = resolve_gradient_checkpointing(gradient_checkpointing, checkpoint)
        settings = {k: v for k, v in locals().items() if k not in ("self", "policy", "env", "__class__")}
        super().__init__(
            policy=policy,
            env=env,
            learning_rate=learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=False,
            monitor_wrapper=True,
            seed=seed,
            supported_action_spaces=(spaces.Box,),
        )
        check_settings(settings)
        self.n_initial_transitions = int(n_initial_transitions)
        self.horizon = int(horizon)
        self.horizon_increment = int(horizon_increment)
        self.max_horizon = int(max_horizon)
        self.max_new_transitions = int(max_new_transitions)
        self.min_trial_length = None if min_trial_length is None else int(min_trial_length)
        self.max_reruns = int(max_reruns)
        self.keep_short_flights = bool(keep_short_flights)
        self.data_selection = data_selection
        self.cost = cost
        self.cost_transform = cost_transform
        self.reward_scale = float(reward_scale)
        self.cost_kwargs = dict(cost_kwargs or {})
        self.gp_train_iters = int(gp_train_iters)
        self.policy_opt_iters = int(policy_opt_iters)
        self.policy_opt_max_evals = policy_opt_max_evals
        self.policy_restarts = int(policy_restarts)
        self.policy_opt_stall = check_stall(policy_opt_stall)
        self.policy_opt_precondition = bool(policy_opt_precondition)
        self.sparse_threshold = sparse_threshold
        self.n_inducing = int(n_inducing)
        self.gp_kwargs = {"learn_inducing": False, **(gp_kwargs or {})}
        self.snr_threshold = float(snr_threshold)
        self.start_var_floor = float(start_var_floor)
        self.start_components = check_start_components(start_components)
        self.rbf_centres = rbf_centres
        resolve_threads(n_threads)  # a bad value fails here, not at learn()
        self.n_threads = n_threads
        self.log_figures = bool(log_figures)
        self.gradient_checkpointing = gradient_checkpointing
        # ``load`` constructs with env=None and then restores every attribute below from the zip
        state_dim = self.observation_space.shape[0] if self.env is not None else 1  # type: ignore[index]
        layout = self._env_attr("observation_layout")  # heli_gym's StateLayout, or None
        if angle_indices is None:
            angle_indices = getattr(layout, "angle_indices", ()) or ()
        self.angle_indices = check_angle_indices(angle_indices, state_dim)
        self.dataset = TransitionDataset(
            state_dim,
            self.action_space.shape[0] if self.env is not None else 1,  # type: ignore[index]
            delta_indices=check_delta_indices(layout, state_dim),
        )
        self.start_states = np.zeros((0, state_dim))  # (K, D) first observation of every episode
        # Learning state (saved, so that learn() continues where it stopped).
        self.n_trials = 0  # flights of a learned policy (every ΔN_l re-flight counts; random ones do not)
        self.n_policy_optimisations = 0
        self.flight_log: list[dict[str, float]] = []  # one entry per trial, see docs/modules/pilco.md
        self._fit_state: dict[str, Any] | None = None  # FitResult.state() of the last model fit
        self._policy_initialised = False
        self._start_checked = False
        if _init_setup_model:
            self._setup_model()

    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        """Validate the spaces (clear ValueErrors), then wrap as SB3 does."""
        check_env(env)
        return BaseAlgorithm._wrap_env(env, verbose, monitor_wrapper)

    def _env_attr(self, name: str) -> Any:
        """``<name>`` of the (single) env, looked up through its wrappers; None if it has none, or no env.

        There is no env inside ``load``. Only a missing attribute gives None: ``VecEnv.has_attr`` is False
        exactly when the lookup raises ``AttributeError``, which is what gymnasium's wrappers and SB3's
        VecEnvs raise for a missing attribute (a ``SubprocVecEnv`` checks in its worker, which a failed
        ``get_attr`` would kill). Any other error, e.g. from a property of the env with a bug, propagates.
        """
        if self.env is None or not self.env.has_attr(name):
            return None
        return self.env.get_attr(name, indices=0)[0]

    def _setup_model(self) -> None:
        """Build the policy and, from the (possibly restored) data set, the GP models."""
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        policy_kwargs = dict(self.policy_kwargs)
        policy_kwargs.setdefault("angle_indices", self.angle_indices)
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, **policy_kwargs
        ).to(self.device)
        self.dynamics: DynamicsGP | None = None
        self.reward_model: RewardModel | None = None
        self.last_prediction: dict[str, np.ndarray] | None = None
        upgrade_saved_state(self)  # a zip of an older version: old data arrays, old attribute names
        if self._fit_state is not None:  # after load: set_parameters then restores the hyperparameters
            inputs = self.gp_training_data(self.dataset)[0]
            restored = restore_models(
                self._fit_state, inputs, self.dataset.reward_data(), self._fit_settings()
            )
            self.dynamics, self.reward_model = restored

    def _fit_settings(self) -> FitSettings:
        return FitSettings(
            sparse_threshold=self.resolved_sparse_threshold,
            n_inducing=self.n_inducing,
            gp_kwargs=self.gp_kwargs,
            train_kwargs=dict(
                max_iter=self.gp_train_iters, snr_threshold=self.snr_threshold, warn=self.verbose >= 2
            ),
            reward_model=self.uses_reward_model,
            r0=self.reward_scale,
            transform=self.cost_transform,
        )

    # ------------------------------------------------------------------------------------------------
    @property
    def uses_reward_model(self) -> bool:
        """Whether the cost is the learned reward model (``cost="reward_model"``)."""
        return isinstance(self.cost, str) and self.cost == "reward_model"

    @property
    def resolved_sparse_threshold(self) -> int | None:
        """``sparse_threshold`` with ``"auto"`` resolved to ``n_inducing`` (None: never sparse)."""
        if self.sparse_threshold == "auto":
            return self.n_inducing
        return None if self.sparse_threshold is None else int(self.sparse_threshold)

    @property
    def dataset_size(self) -> int:
        """Number of transitions N in the data set."""
        return len(self.dataset)

    @property
    def next_horizon(self) -> int:
        """Planning horizon ``H`` of the next policy optimisation (``horizon`` before any)."""
        return self._scheduled_horizon(self.n_policy_optimisations)

    @property
    def last_horizon(self) -> int:
        """Horizon ``H`` of the last policy optimisation, the policy flown now (``horizon`` before any)."""
        return self._scheduled_horizon(max(self.n_policy_optimisations - 1, 0))

    def _scheduled_horizon(self, k: int) -> int:
        """``H_k = min(H_0 + k·ΔH, H_max)``, the horizon of optimisation k (0-based; report §4.3.2)."""
        return min(self.horizon + self.horizon_increment * k, self.max_horizon)

    @property
    def control_period(self) -> float | None:
        """Seconds per env step (``env.unwrapped.dt`` or ``1/render_fps``), None if unknown."""
        dt = self._env_attr("dt")
        if dt:
            return float(dt)
        fps = (self._env_attr("metadata") or {}).get("render_fps")
        return 1.0 / float(fps) if fps else None

    def gp_training_data(self, data: TransitionDataset) -> tuple[torch.Tensor, torch.Tensor]:
        """The dynamics GP's inputs and targets for ``data``: inputs ``(T, F)``, targets ``(T, E)``.

        Inputs: the policy input (the non-angle entries of x, then sin/cos of the angles) followed by u, so
        ``F = D + len(angle_indices) + U``; targets: ``data.targets()``. Without angles the inputs equal
        :meth:`~sb3_pilco.models.data.TransitionDataset.raw_training_data`'s ``[x, u]``.
        """
        x = torch.as_tensor(data.observations, dtype=DTYPE)
        inputs = torch.cat((self.policy.policy_input(x), torch.as_tensor(data.actions, dtype=DTYPE)), dim=-1)
        return inputs, data.targets()

    def start_distribution(self, *, warn: bool = False) -> StartDistribution:
        """The start distribution ``N(μ_0, Σ_0)`` estimated from the observed first observations."""
        return planning.start_distribution(self, warn=warn)

    def predict_trajectory(
        self,
        horizon: int | None = None,
        *,
        gradient_checkpointing: bool | None = None,
        checkpoint: bool | None = None,
    ) -> Trajectory:
        """Moment-matched prediction of the current policy from the start distribution.

        :param horizon: steps to predict (default: :attr:`last_horizon`).
        :param gradient_checkpointing: ``torch.utils.checkpoint`` per step (matters only when autograd
            records the rollout); off by default.
        :param checkpoint: deprecated name of ``gradient_checkpointing`` (a ``DeprecationWarning``).
        """
        per_step = resolve_gradient_checkpointing(
            gradient_checkpointing, checkpoint, where="PILCO.predict_trajectory"
        )
        horizon = int(horizon or self.last_horizon)
        return planning.predict_trajectory(self, horizon, gradient_checkpointing=per_step)

    # ------------------------------------------------------------------------------------------------
    def learn(
        self: SelfPILCO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "PILCO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfPILCO:
        """Collect random data, then repeat (fit models, optimise the policy, fly it) for ``total_timesteps``.

        :param total_timesteps: real env steps to take at least (the current flight is always finished).
        :param callback: SB3 callback(s): ``on_step`` once per real env step, ``on_rollout_start`` /
            ``on_rollout_end`` around the random data and every flight (the end once its data is stored).
        :param log_interval: dump the logs every this many iterations (random data, or fit + optimise + fly).
        :param tb_log_name: TensorBoard run name.
        :param reset_num_timesteps: restart the step counter (and the TensorBoard run); False continues.
        :param progress_bar: show a tqdm/rich progress bar over the real env steps.
        """
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        n_iterations = 0
        with learning_threads(self.n_threads):
            while self.num_timesteps < total_timesteps:
                keep_going = self._do_one_iteration(callback)
                self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
                n_iterations += 1
                if log_interval is not None and n_iterations % log_interval == 0:
                    self.dump_logs()
                if not keep_going:
                    break
        callback.on_training_end()
        return self

    def _do_one_iteration(self, callback: BaseCallback) -> bool:
        """Random data if there is not enough yet; else fit, optimise and fly. Returns False to stop."""
        if self.dataset_size < self.n_initial_transitions:
            keep_going = self._collect_random(callback)
            pilco_logging.record_random(self.logger, self.n_trials, self.dataset_size)
            return keep_going
        model_fit_s = self._fit_models()
        horizon = self.next_horizon
        self.n_policy_optimisations += 1
        optimisation = self._optimise_policy(horizon)
        phase = PhaseTimes(model_fit_s, optimisation.seconds, float(optimisation.evaluations))
        self._n_updates += 1  # before the flight: a checkpoint at on_rollout_end has the whole iteration
        return self._run_trials(callback, phase)

    def _collect_random(self, callback: BaseCallback) -> bool:
        """One random-data phase (a rollout): store its episodes and starts. False: a callback stopped."""
        experience.ensure_episode_start(self)
        callback.on_rollout_start()
        random = experience.collect_random(self, callback)
        self.start_states = np.concatenate((self.start_states, random.starts), axis=0)
        for episode in random.episodes:
            self.dataset.extend_episode(episode)
        if random.keep_going:  # SB3 skips on_rollout_end after a stop
            callback.on_rollout_end()
        return random.keep_going

    def _fit_models(self) -> float:
        """Fit the dynamics GP and, in reward-model mode, the reward GP to all data; return the seconds."""
        data = self.gp_training_data(self.dataset), self.dataset.reward_data()
        fit = fit_models(self.dynamics, self.reward_model, *data, self._fit_settings())
        self.dynamics, self.reward_model, self._fit_state = fit.dynamics, fit.reward_model, fit.state()
        pilco_logging.record_model_fit(self.logger, fit, self.dataset_size)
        return fit.seconds

    def _optimise_policy(self, horizon: int) -> OptimisationResult:
        """Optimise the policy on ``J`` over ``horizon`` steps, keep its prediction and log it.

        The start distribution warns (once) about widely varying starts as soon as two were seen. Before the
        first optimisation the RBF controller is initialised (:meth:`_initialise_policy`).
        """
        warn = not self._start_checked and self.start_states.shape[0] >= 2
        start = self.start_distribution(warn=warn)
        self._start_checked = self._start_checked or warn
        if not self._policy_initialised:
            self._initialise_policy(start)
            self._policy_initialised = True
        optimisation = planning.optimise_policy(self, horizon, start)
        self.last_prediction = optimisation.prediction
        pilco_logging.record_policy_optimisation(self.logger, optimisation, horizon)
        return optimisation.result

    def _initialise_policy(self, start: StartDistribution) -> None:
        """Reset the RBF controller by ``rbf_centres``; the linear one keeps ``W ~ 0.01 N(0, 1)``, ``b = 0``.

        ``"data"``: centres at visited states (:meth:`visited_states`); ``"start"``: drawn from
        ``N(μ0, Σ0)`` of ``start`` (``settings_cp.m``, ``settings_hc.m``).
        """
        if self.policy.controller_name != "rbf":
            return
        if self.rbf_centres == "data":
            self.policy.reset_controller_from_states(self.visited_states())
        else:
            self.policy.reset_controller(start.mean, start.cov)

    def visited_states(self) -> np.ndarray:
        """``(N + E, D)``: the data set's N observations, then the last next observation of its E episodes.

        Every state the stored transitions visit, once per transition (a state stored twice, e.g. by two
        episodes, appears twice).
        """
        data = self.dataset
        ids = data.episode_ids
        last = np.flatnonzero(np.append(ids[1:] != ids[:-1], True)) if len(ids) else np.zeros(0, dtype=int)
        return np.concatenate((data.observations, data.next_observations[last]), axis=0)

    def _run_trials(self, callback: BaseCallback, phase: PhaseTimes) -> bool:
        """Fly the policy; re-fly while shorter than ``ΔN_l`` (at most ``max_reruns`` times). False: stop.

        Every flight is a trial: it is counted, its start kept, its selected transitions added (a rejected
        re-flight's only with ``keep_short_flights``) and its ``flight_log`` entry written before
        ``on_rollout_end``, whose ``locals`` also hold ``flight``, ``accepted`` and ``n_flights``.
        """
        min_length = self.min_trial_length if self.min_trial_length is not None else self.last_horizon
        n_flights = added = 0
        while True:
            experience.ensure_episode_start(self)
            callback.on_rollout_start()
            flight = experience.fly(self, callback)
            self.n_trials += 1
            n_flights += 1
            self.start_states = np.concatenate((self.start_states, flight.start[None]), axis=0)
            accepted = flight.length >= min_length or n_flights > self.max_reruns or flight.stopped
            select = accepted or self.data_selection == "nlpd"
            nlpd = diagnostics.flight_nlpd(self, flight.data) if select else None
            if accepted or self.keep_short_flights:
                kept = experience.selected_transitions(self, flight, nlpd)
                self.dataset.extend_episode(kept)
                added += len(kept)
            real_cost = planning.real_cost(self, flight.data)
            rerun = n_flights - 1
            record = diagnostics.flight_record(
                self, flight, nlpd=nlpd, real_cost=real_cost, accepted=accepted, rerun=rerun, phase=phase
            )
            self.flight_log.append(record)
            if not flight.stopped:  # the flight's data is stored: end the rollout (SB3 skips it after a stop)
                callback.update_locals(locals())
                callback.on_rollout_end()
            if accepted:
                break
        pilco_logging.record_trial(
            self, flight, real_cost, nlpd, n_flights=n_flights, added=added, rss_mb=record["rss_mb"]
        )
        return not flight.stopped

    # SB3 hooks
    def dump_logs(self) -> None:
        """Write the standard ``rollout/`` and ``time/`` keys, then dump at ``step=num_timesteps``."""
        pilco_logging.record_sb3_defaults(self)
        self.logger.dump(step=self.num_timesteps)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        names = ["policy"] + [n for n in ("dynamics", "reward_model") if getattr(self, n, None) is not None]
        return names, []

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "dynamics", "reward_model", "last_prediction"]

    def save(self, path: Any, exclude: Any = None, include: Any = None) -> None:
        """``BaseAlgorithm.save``, atomic for a file path (:func:`~sb3_pilco.common.files.atomic_save`)."""
        atomic_save(super().save, path, exclude=exclude, include=include)

    load = classmethod(_loading.load)  # SB3's load; a truncated or foreign file: a ValueError naming it
