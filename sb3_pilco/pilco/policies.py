"""Policies of :class:`~sb3_pilco.pilco.PILCO`: a PILCO controller behind SB3's ``BasePolicy``.

A PILCO policy is deterministic: ``u = σ(π̃(x))`` with ``π̃`` a linear map (``control/conlin.m``) or an RBF
network, i.e. the mean of a GP (``control/congp.m``), and ``σ`` the trapezoid sine squash
``σ(z) = e·(9 sin z + sin 3z)/8`` (``util/gSat.m``, report eq. 24) that maps the unsquashed output to the
action bounds (``spec/pilco_math.md`` §3(ii)-§3(iv), §3(vi)).

Two views of the same function:

* :meth:`PILCOPolicy.forward` / :meth:`PILCOPolicy._predict`: the action at a point, used to fly the real env
  (``base/rollout.m`` evaluates the policy with a zero input covariance).
* :meth:`PILCOPolicy.moments`: the moment-matched action for a Gaussian policy input, used in planning.

The squash goes straight to ``[low, high]`` of the action space (``squash_output=False``): SB3's ``predict``
then only clips (a no-op), and the actions of planning and of the real env are in the same units, which are
the units the dynamics GP is trained on. This is the alternative to ``squash_output=True`` allowed by
``spec/sb3_contract.md`` §1.8, chosen so that ``moments()`` and ``_predict`` cannot disagree.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar, cast

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from sb3_pilco.common.numerics import DTYPE
from sb3_pilco.controllers import LinearController, RBFController, SquashedController
from sb3_pilco.controllers.centres import farthest_point_subset
from sb3_pilco.moment_matching.trig import trig_augment, trig_moments
from sb3_pilco.moment_matching.types import GaussianMoments
from sb3_pilco.pilco._validation import check_observation

__all__ = ["LinearPolicy", "MlpPolicy", "PILCOPolicy", "RBFPolicy"]


def torch_dtype(dtype: np.dtype | type | None) -> torch.dtype:
    """The torch dtype matching a numpy dtype (``float32`` → ``torch.float32``)."""
    return torch.from_numpy(np.zeros(0, dtype=dtype)).dtype


def _trig_augment(state: torch.Tensor, angle_indices: Sequence[int]) -> torch.Tensor:
    """The policy input at a point: the non-angle entries, then ``[sin θ_1, cos θ_1, ...]``.

    The layout of :func:`sb3_pilco.moment_matching.trig.trig_augment`, which ``propagate`` feeds to the policy
    (pilco-matlab's ``poli``): ``(..., D) -> (..., D + len(angle_indices))``.
    """
    if not angle_indices:
        return state
    return trig_augment(state, angle_indices)


class PILCOPolicy(BasePolicy):
    """A squashed PILCO controller as an SB3 policy (deterministic; no exploration noise).

    :param observation_space: a 1-D, float ``Box`` (the state, ``D`` entries).
    :param action_space: a bounded ``Box`` (``U`` entries); the squash maps to its bounds.
    :param controller: ``"rbf"`` (the report's nonlinear policy, eq. 32) or ``"linear"`` (``u = σ(Wx + b)``).
    :param controller_kwargs: passed to the controller constructor: for ``"linear"`` ``init_std`` (default
        0.01, i.e. ``W ~ 0.01·N(0, 1)``, ``b = 0``, as pmediano/helicopterRL); for ``"rbf"`` ``n_basis``
        (default 100, as pmediano/helicopterRL's commented-out RBF), ``init_mean`` ``(D',)`` and ``init_cov``
        ``(D', D')`` (centres are drawn from ``N(init_mean, init_cov)``; before the first policy optimisation
        PILCO resets them, by its setting ``rbf_centres``, at visited states
        (:meth:`reset_controller_from_states`) or from the estimated start distribution
        (:meth:`reset_controller`)).
    :param angle_indices: state indices that are angles; the policy input is then the non-angle entries
        followed by ``[sin θ_1, cos θ_1, ...]`` (``D' = D + len(angle_indices)``), as in ``base/propagate.m``.
    :param trapezoid: ``True`` for the trapezoid squash gSat, ``False`` for the plain sine gSin.
    :param normalize_images: unused (PILCO rejects images); kept for SB3's constructor protocol.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        controller: str = "rbf",
        controller_kwargs: dict[str, Any] | None = None,
        angle_indices: Sequence[int] = (),
        trapezoid: bool = True,
        normalize_images: bool = False,
    ) -> None:
        super().__init__(
            observation_space, action_space, normalize_images=normalize_images, squash_output=False
        )
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"PILCO policies need a 1-D Box observation space, got {observation_space}")
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"PILCO policies need a 1-D Box action space, got {action_space}")
        if controller not in ("rbf", "linear"):
            raise ValueError(f"controller must be 'rbf' or 'linear', got {controller!r}")
        self.controller_name = controller
        self.controller_kwargs = dict(controller_kwargs or {})
        self.angle_indices = tuple(int(i) for i in angle_indices)
        self.trapezoid = bool(trapezoid)
        self.state_dim = int(observation_space.shape[0])
        self.input_dim = self.state_dim + len(self.angle_indices)
        self.action_dim = int(action_space.shape[0])
        self.controller: SquashedController = self._make_controller(self.controller_kwargs)

    # ------------------------------------------------------------------------------------------------
    # construction
    def _make_controller(self, kwargs: dict[str, Any]) -> SquashedController:
        """Build ``SquashedController(base, low, high)`` from the constructor settings (float64)."""
        kwargs = dict(kwargs)
        generator = kwargs.pop("generator", None)
        base: torch.nn.Module
        if self.controller_name == "linear":
            kwargs.setdefault("init_std", 0.01)
            base = LinearController(self.input_dim, self.action_dim, generator=generator, **kwargs)
        else:
            kwargs.setdefault("n_basis", 100)
            if "init_mean" not in kwargs:
                kwargs["init_mean"] = torch.zeros(self.input_dim, dtype=DTYPE)
            if "init_cov" not in kwargs:
                kwargs["init_cov"] = torch.eye(self.input_dim, dtype=DTYPE)
            kwargs["init_mean"] = torch.as_tensor(kwargs["init_mean"], dtype=DTYPE)
            kwargs["init_cov"] = torch.as_tensor(kwargs["init_cov"], dtype=DTYPE)
            base = RBFController(self.input_dim, self.action_dim, generator=generator, **kwargs)
        assert isinstance(self.action_space, spaces.Box)
        low = torch.as_tensor(self.action_space.low, dtype=DTYPE)
        high = torch.as_tensor(self.action_space.high, dtype=DTYPE)
        return SquashedController(base, low, high, trapezoid=self.trapezoid).to(DTYPE)

    def reset_controller(
        self, init_mean: np.ndarray | torch.Tensor, init_cov: np.ndarray | torch.Tensor
    ) -> None:
        """Re-draw the controller's initial parameters around a start distribution of the *state*.

        Only the RBF controller uses it (centres ~ ``N(init_mean, init_cov)``, as ``settings_hc.m``); the
        linear controller is re-drawn with its usual ``init_std``. Shapes ``(D,)`` and ``(D, D)``; angle
        entries are trig-augmented by a point approximation (centres only need to be plausible inputs).
        """
        kwargs = dict(self.controller_kwargs)
        if self.controller_name == "rbf":
            mean = torch.as_tensor(init_mean, dtype=DTYPE)
            cov = torch.as_tensor(init_cov, dtype=DTYPE)
            if self.angle_indices:
                # moments of the augmented input [x without angles, sin θ, cos θ] (gTrig)
                keep = [i for i in range(self.state_dim) if i not in self.angle_indices]
                trig = trig_moments(mean, cov, indices=list(self.angle_indices))
                cross = cov @ trig.cross
                mean = torch.cat((mean[keep], trig.mean))
                top = torch.cat((cov[keep][:, keep], cross[keep]), dim=1)
                bottom = torch.cat((cross[keep].T, trig.cov), dim=1)
                cov = torch.cat((top, bottom), dim=0)
                cov = 0.5 * (cov + cov.T) + 1e-8 * torch.eye(self.input_dim, dtype=DTYPE)
            kwargs["init_mean"] = mean
            kwargs["init_cov"] = cov
        self.controller = self._make_controller(kwargs)

    def reset_controller_from_states(self, states: np.ndarray | torch.Tensor) -> None:
        """Re-draw the controller's initial parameters with the RBF centres at visited states.

        For the RBF controller (PILCO's ``rbf_centres="data"``):

        1. the policy inputs of ``states`` (:meth:`policy_input`, trig-augmented) are measured in units of
           their :meth:`input_spread` ``s`` ``(D',)``;
        2. the centres are the ``n_basis`` of them that
           :func:`~sb3_pilco.controllers.centres.farthest_point_subset` picks (no random draw): spread over
           the visited region, where a random subset of a random-action flight would mostly repeat the start;
        3. with fewer distinct inputs than ``n_basis``, the remaining centres are chosen ones (drawn
           uniformly) plus ``0.1·s·N(0, I)``;
        4. the lengthscales are ``s`` for every action, so a basis function spans about one std of the
           visited inputs (the floor of :meth:`input_spread`, 1e-3 of the largest, keeps them positive);
        5. the pseudo-targets are ``0.1·N(0, 1)`` as for :meth:`reset_controller`.

        Random draws (steps 3 and 5) use the controller's ``generator`` (``controller_kwargs``), else torch's
        global generator, which PILCO seeds. The linear controller is re-drawn with its usual ``init_std``.

        :param states: ``(N, D)`` visited states (N ≥ 1), in the env's units.
        :raises ValueError: for states of the wrong shape or non-finite ones.
        """
        kwargs = dict(self.controller_kwargs)
        if self.controller_name == "rbf":
            states_t = torch.as_tensor(states, dtype=DTYPE)
            spread = self.input_spread(states_t)  # checks the shape and finiteness
            inputs = self.policy_input(states_t)
            n_basis = int(kwargs.get("n_basis", 100))
            chosen = inputs[farthest_point_subset(inputs / spread, n_basis)]
            if chosen.shape[0] < n_basis:
                generator = kwargs.get("generator")
                n_fill = n_basis - chosen.shape[0]
                pick = torch.randint(chosen.shape[0], (n_fill,), generator=generator)
                noise = torch.randn(n_fill, self.input_dim, dtype=DTYPE, generator=generator)
                chosen = torch.cat((chosen, chosen[pick] + 0.1 * spread * noise))
            kwargs["init_inputs"] = chosen
            kwargs["init_lengthscales"] = spread
        self.controller = self._make_controller(kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        """Everything ``PILCOPolicy.load`` needs to rebuild the same architecture."""
        return dict(
            observation_space=self.observation_space,
            action_space=self.action_space,
            controller=self.controller_name,
            controller_kwargs={k: v for k, v in self.controller_kwargs.items() if k != "generator"},
            angle_indices=self.angle_indices,
            trapezoid=self.trapezoid,
        )

    # ------------------------------------------------------------------------------------------------
    # evaluation
    def policy_input(self, state: torch.Tensor) -> torch.Tensor:
        """The controller input at a point: ``(..., D) -> (..., D')`` (float64, trig-augmented)."""
        return _trig_augment(state.to(DTYPE), self.angle_indices)

    def input_spread(self, states: torch.Tensor) -> torch.Tensor:
        """``(D',)`` std of the controller input over ``states`` ``(N, D)``, floored at 1e-3 of the largest.

        An input that does not vary (or a single state) gets the floor, or 1 when no input varies, so the
        spread is always positive and finite.
        """
        inputs = self.policy_input(torch.as_tensor(states, dtype=DTYPE))
        if inputs.ndim != 2 or inputs.shape[-1] != self.input_dim:
            raise ValueError(f"states must have shape (N, {self.state_dim}), got {tuple(states.shape)}")
        std = inputs.std(0) if inputs.shape[0] > 1 else torch.zeros(self.input_dim, dtype=DTYPE)
        if not bool(torch.isfinite(std).all()):
            raise ValueError("the states must be finite to measure the spread of the policy input")
        largest = float(std.max())
        return std.clamp_min(1e-3 * largest) if largest > 0 else torch.ones_like(std)

    def optimisation_scales(self, states: torch.Tensor) -> list[torch.Tensor]:
        """Scales of the trainable parameters, in ``parameters()`` order, for the policy optimisation.

        From :meth:`input_spread` over ``states`` and the controller's
        :meth:`~sb3_pilco.controllers.base.Controller.parameter_scales`: the optimiser searches over
        ``z = θ · scale``, so gains are measured per input std and RBF centres in input stds.
        """
        scales = {
            f"controller.{k}": v
            for k, v in self.controller.parameter_scales(self.input_spread(states)).items()
        }
        return [
            scales.get(name, torch.ones((), dtype=param.dtype))
            for name, param in self.named_parameters()
            if param.requires_grad
        ]

    def forward(self, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """Squashed action at a point, float64: ``(..., D) -> (..., U)`` in ``[low, high]``."""
        return self.controller(self.policy_input(obs))

    def obs_to_tensor(self, observation: Any) -> tuple[Any, bool]:
        """SB3's conversion, after :func:`~sb3_pilco.pilco._validation.check_observation`.

        NaN/inf, strings, complex numbers, dicts and ragged lists raise an error naming the observation.
        """
        return super().obs_to_tensor(check_observation(observation))

    def _predict(
        self, observation: torch.Tensor | dict[str, torch.Tensor], deterministic: bool = True
    ) -> torch.Tensor:
        """SB3 hook: ``(B, D)`` observation of any float dtype → ``(B, U)`` action in the action-space dtype.

        The maths runs in float64; only the returned action is cast, so ``action_space.contains`` holds for a
        float32 action space (``spec/sb3_contract.md`` §1.8). ``deterministic`` is ignored: PILCO policies
        have no exploration noise.
        """
        if not isinstance(observation, torch.Tensor):
            raise TypeError("PILCO policies take a flat Box observation, not a dict")
        action = self.forward(observation)
        return action.to(torch_dtype(self.action_space.dtype))

    def moments_fn(self) -> Callable[[torch.Tensor, torch.Tensor], GaussianMoments]:
        """The planning block with the parameter-only work (e.g. the RBF solve for β) done once, now.

        ``sb3_pilco.moment_matching.as_block`` uses it, so one objective evaluation solves once, not per step.
        """
        return cast(Callable[[torch.Tensor, torch.Tensor], GaussianMoments], self.controller.moments_fn())

    def moments(self, mean: torch.Tensor, cov: torch.Tensor) -> GaussianMoments:
        """Moment-matched squashed action for a Gaussian policy input (a planning block).

        :param mean: ``(..., D')`` mean of the policy input (the state, trig-augmented if angles).
        :param cov: ``(..., D', D')``.
        :return: ``GaussianMoments`` with mean ``(..., U)``, cov ``(..., U, U)``, cross ``(..., D', U)``.
        """
        return self.controller.moments(mean, cov)


class _FixedControllerPolicy(PILCOPolicy):
    """A :class:`PILCOPolicy` whose controller is set by its class (:attr:`fixed_controller`), not passed.

    The constructor is :class:`PILCOPolicy`'s without the choice of controller. ``controller`` is still
    accepted, last, because SB3's ``BasePolicy.load`` passes back every entry of
    :meth:`~PILCOPolicy._get_constructor_parameters`; None (the default) means the class's own.

    :raises ValueError: for a ``controller`` other than the class's.
    """

    #: the ``controller`` of :class:`PILCOPolicy` that this class always uses
    fixed_controller: ClassVar[str]

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        controller_kwargs: dict[str, Any] | None = None,
        angle_indices: Sequence[int] = (),
        trapezoid: bool = True,
        normalize_images: bool = False,
        controller: str | None = None,
    ) -> None:
        name = self.fixed_controller
        if controller is not None and controller != name:
            raise ValueError(
                f"{type(self).__name__} always uses the {name!r} controller, got controller={controller!r}"
            )
        super().__init__(
            observation_space,
            action_space,
            controller=name,
            controller_kwargs=controller_kwargs,
            angle_indices=angle_indices,
            trapezoid=trapezoid,
            normalize_images=normalize_images,
        )


class RBFPolicy(_FixedControllerPolicy):
    """RBF-network (GP-mean) controller with trapezoid squash: the report's nonlinear policy (eq. 32)."""

    fixed_controller = "rbf"


class LinearPolicy(_FixedControllerPolicy):
    """Linear controller with trapezoid squash, ``u = σ(Wx + b)``: the 2014 helicopter agent's policy."""

    fixed_controller = "linear"


#: ``"MlpPolicy"`` is SB3's name for the default policy of a flat observation. For PILCO it is the linear
#: controller with the trapezoid sine squash, the report's helicopter policy: its moments are exact and cheap,
#: and it learned where the RBF controller did not (``docs/modules/pilco.md``, *Findings*). Use
#: ``"RBFPolicy"`` for a nonlinear policy (swing-ups).
MlpPolicy = LinearPolicy
