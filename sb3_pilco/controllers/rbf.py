"""RBF-network controller, the deterministic mean of a GP.

Sources: pilco-matlab ``control/congp.m`` with ``gp/gp2.m``; ``pilco_math.md`` §3(iii).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from sb3_pilco.common.kernels import se_ard_kernel
from sb3_pilco.common.numerics import DTYPE, get_settings, safe_cholesky
from sb3_pilco.controllers.base import Controller
from sb3_pilco.moment_matching.compose import Block
from sb3_pilco.moment_matching.gp_prediction import gp_moments
from sb3_pilco.moment_matching.types import GaussianMoments


class RBFController(Controller):
    r"""``π_a(x) = Σ_i β_{a,i} k_a(x_i, x)``: the posterior mean of a GP through pseudo-data (congp).

    .. math::

        k_a(x, x') = \exp\big(-\tfrac12 (x - x')^\top \Lambda_a^{-1} (x - x')\big), \qquad
        \beta_a = (K_a + \sigma_\varepsilon^2 I)^{-1} Y_{:,a},

    with σ_f = 1 and σ_ε = ``numerics.rbf_policy_noise_std`` (0.01) fixed, as ``congp.m`` overwrites them
    "to avoid numerical problems". β is recomputed from the parameters by :meth:`beta` (once per objective
    evaluation via :meth:`moments_fn`), and gradients flow through that Cholesky solve.

    The moments are gp2's (``gp_moments(k_inv=None)``) plus ``numerics.rbf_policy_jitter`` (1e-6) on
    the diagonal of the action covariance, as ``gp2.m`` does. The jitter lives here, not in
    :func:`~sb3_pilco.moment_matching.gp_moments`, because it is a regularisation of the *policy*
    (keeps the action covariance positive definite even at a point-mass state), not part of the exact
    expectation that ``gp_moments`` computes and that the tests compare with Monte Carlo.

    Initialisation (``settings_cp.m``, ``pilco_math.md`` §3(iii), §7): pseudo-inputs drawn from
    ``N(init_mean, init_cov)``, pseudo-targets ``0.1 · N(0, 1)``, lengthscales 1. Given ``init_inputs``, the
    pseudo-inputs are those points instead (nothing is drawn for them; PILCO's ``rbf_centres="data"`` puts
    them at visited states), and ``init_lengthscales`` replaces the lengthscales 1.

    :param state_dim: D (the policy input; with angles, the trig-augmented size).
    :param action_dim: U.
    :param n_basis: number of basis functions (pseudo-data points); 10 as the cart-pole, 100 as the
        helicopter alternative.
    :param init_mean: ``(D,)`` mean of the initial pseudo-inputs (default 0).
    :param init_cov: ``(D, D)`` covariance of the initial pseudo-inputs (default I).
    :param init_inputs: ``(n_basis, D)`` finite pseudo-inputs to start from, or None (default): drawn from
        ``N(init_mean, init_cov)``.
    :param init_lengthscales: ``(D,)`` positive, finite lengthscales, the same for every action (``(U, D)``
        ``log_lengthscales`` = their log), or None (default): 1.
    :param generator: optional ``torch.Generator`` for a seeded initialisation.

    Parameters (float64): ``pseudo_inputs (n_basis, D)``, ``pseudo_targets (n_basis, U)``,
    ``log_lengthscales (U, D)``.
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        *,
        n_basis: int = 10,
        init_mean: Any = None,
        init_cov: Any = None,
        init_inputs: Any = None,
        init_lengthscales: Any = None,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__(state_dim, action_dim)
        if int(n_basis) < 1:
            raise ValueError(f"n_basis must be >= 1, got {n_basis}")
        self.n_basis = int(n_basis)
        mean = (
            torch.zeros(state_dim, dtype=DTYPE)
            if init_mean is None
            else torch.as_tensor(init_mean, dtype=DTYPE)
        )
        cov = (
            torch.eye(state_dim, dtype=DTYPE) if init_cov is None else torch.as_tensor(init_cov, dtype=DTYPE)
        )
        if mean.shape != (state_dim,):
            raise ValueError(f"init_mean must have shape ({state_dim},), got {tuple(mean.shape)}")
        if cov.shape != (state_dim, state_dim):
            raise ValueError(f"init_cov must have shape ({state_dim}, {state_dim}), got {tuple(cov.shape)}")
        if not (torch.isfinite(mean).all() and torch.isfinite(cov).all()):
            raise ValueError("init_mean and init_cov must be finite")
        self._init_mean = mean.clone()
        self._init_cov = cov.clone()
        # Square root of the (PSD, possibly singular) init_cov via its eigendecomposition.
        evals, evecs = torch.linalg.eigh(0.5 * (cov + cov.T))
        if bool((evals < -1e-10 * evals.abs().max().clamp_min(1e-300)).any()):
            raise ValueError("init_cov must be positive semi-definite")
        root = evecs * evals.clamp_min(0.0).sqrt()
        self._init_inputs = self._checked("init_inputs", init_inputs, (self.n_basis, state_dim))
        self._init_lengthscales = self._checked("init_lengthscales", init_lengthscales, (state_dim,))
        if self._init_lengthscales is not None and not bool((self._init_lengthscales > 0).all()):
            raise ValueError("init_lengthscales must be > 0")
        if self._init_inputs is None:
            draws = torch.randn(self.n_basis, state_dim, dtype=DTYPE, generator=generator)
            self.pseudo_inputs = nn.Parameter(mean + draws @ root.T)
        else:
            self.pseudo_inputs = nn.Parameter(self._init_inputs.clone())
        self.pseudo_targets = nn.Parameter(
            0.1 * torch.randn(self.n_basis, action_dim, dtype=DTYPE, generator=generator)
        )
        if self._init_lengthscales is None:
            log_lengthscales = torch.zeros(action_dim, state_dim, dtype=DTYPE)
        else:
            log_lengthscales = self._init_lengthscales.log().expand(action_dim, state_dim).clone()
        self.log_lengthscales = nn.Parameter(log_lengthscales)

    @staticmethod
    def _checked(name: str, value: Any, shape: tuple[int, ...]) -> torch.Tensor | None:
        """``value`` as a float64 copy of ``shape``, or None for None; a ``ValueError`` naming ``name``."""
        if value is None:
            return None
        tensor = torch.as_tensor(value, dtype=DTYPE).clone()
        if tuple(tensor.shape) != shape:
            raise ValueError(f"{name} must have shape {shape}, got {tuple(tensor.shape)}")
        if not bool(torch.isfinite(tensor).all()):
            raise ValueError(f"{name} must be finite (no NaN or inf)")
        return tensor

    @property
    def lengthscales(self) -> torch.Tensor:
        """``(U, D)`` lengthscales ``exp(log_lengthscales)``."""
        return self.log_lengthscales.exp()

    def _kernel(self, left: torch.Tensor) -> torch.Tensor:
        """``k_a(left_j, x_i)`` with σ_f = 1: ``left (... x M x D) -> (... x U x M x n_basis)``."""
        return se_ard_kernel(left, self.pseudo_inputs, self.lengthscales)

    def beta(self) -> torch.Tensor:
        """``(U, n_basis)`` weights ``β_a = (K_a + σ_ε² I)⁻¹ Y_{:,a}`` (Cholesky solve, differentiable)."""
        noise = get_settings().rbf_policy_noise_std ** 2
        gram = self._kernel(self.pseudo_inputs)  # U x n x n
        gram = gram + noise * torch.eye(self.n_basis, dtype=gram.dtype, device=gram.device)
        chol = safe_cholesky(gram, what="K + σ_ε² I of the RBF controller")
        return torch.cholesky_solve(self.pseudo_targets.T[..., None], chol)[..., 0]

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """``π(x)``: ``(... x D) -> (... x U)``."""
        kern = self._kernel(state[..., None, :])[..., 0, :]  # ... x U x n
        return (kern * self.beta()).sum(-1)

    def _moments_with(self, beta: torch.Tensor, mean: torch.Tensor, cov: torch.Tensor) -> GaussianMoments:
        out = gp_moments(
            mean,
            cov,
            inputs=self.pseudo_inputs,
            beta=beta,
            k_inv=None,
            lengthscales=self.lengthscales,
            signal_var=torch.ones(self.action_dim, dtype=mean.dtype, device=mean.device),
        )
        jitter = get_settings().rbf_policy_jitter * torch.eye(
            self.action_dim, dtype=mean.dtype, device=mean.device
        )
        return GaussianMoments(out.mean, out.cov + jitter, out.cross)

    def moments(self, mean: torch.Tensor, cov: torch.Tensor) -> GaussianMoments:
        """gp2 moments + 1e-6 jitter: ``mean (... x U)``, ``cov (... x U x U)``, ``cross (... x D x U)``."""
        return self._moments_with(self.beta(), mean, cov)

    def moments_fn(self) -> Block:
        """The moments block with β solved once (for all time steps of one rollout)."""
        beta = self.beta()
        return lambda mean, cov: self._moments_with(beta, mean, cov)

    def parameter_scales(self, input_scale: torch.Tensor) -> dict[str, torch.Tensor]:
        """The centres in input spreads (``c / s``); the targets and the log-lengthscales keep their units."""
        return {"pseudo_inputs": 1.0 / input_scale.reshape(1, self.state_dim)}

    def init_kwargs(self) -> dict[str, Any]:
        """Constructor arguments (plain Python values); see :meth:`Controller.init_kwargs`."""
        kwargs: dict[str, Any] = {
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "n_basis": self.n_basis,
            "init_mean": self._init_mean.tolist(),
            "init_cov": self._init_cov.tolist(),
        }
        if self._init_inputs is not None:
            kwargs["init_inputs"] = self._init_inputs.tolist()
        if self._init_lengthscales is not None:
            kwargs["init_lengthscales"] = self._init_lengthscales.tolist()
        return kwargs
