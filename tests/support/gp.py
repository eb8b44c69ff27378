"""Random SE-ARD GPs for tests, their pointwise posterior, and a naive product-of-Gaussians oracle."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sb3_pilco.moment_matching.types import GPPosterior


def se_kernel(
    a: torch.Tensor, b: torch.Tensor, lengthscales: torch.Tensor, signal_var: torch.Tensor
) -> torch.Tensor:
    """``k_e(a_i, b_j)`` for every output e: ``a (M x F)``, ``b (N x F)`` -> ``E x M x N``."""
    diff = (a[None, :, None, :] - b[None, None, :, :]) / lengthscales[:, None, None, :]
    return signal_var[:, None, None] * torch.exp(-0.5 * diff.square().sum(-1))


@dataclass
class RandomGP:
    """A GP with E outputs trained on random data (exact ``K̃⁻¹``, β)."""

    inputs: torch.Tensor  # N x F
    beta: torch.Tensor  # E x N
    k_inv: torch.Tensor  # E x N x N
    lengthscales: torch.Tensor  # E x F
    signal_var: torch.Tensor  # E
    noise_var: torch.Tensor  # E

    @classmethod
    def draw(
        cls,
        n_pts: int,
        n_in: int,
        n_out: int,
        generator: torch.Generator,
        *,
        input_scale: float = 1.0,
        target_scale: float = 1.0,
    ) -> RandomGP:
        f64 = torch.float64
        inputs = input_scale * torch.randn(n_pts, n_in, dtype=f64, generator=generator)
        lengthscales = 0.7 + 1.3 * torch.rand(n_out, n_in, dtype=f64, generator=generator)
        signal_var = 0.3 + torch.rand(n_out, dtype=f64, generator=generator)
        noise_var = 0.01 + 0.05 * torch.rand(n_out, dtype=f64, generator=generator)
        gram = se_kernel(inputs, inputs, lengthscales, signal_var) + noise_var[:, None, None] * torch.eye(
            n_pts, dtype=f64
        )
        k_inv = torch.cholesky_inverse(torch.linalg.cholesky(gram))
        k_inv = 0.5 * (k_inv + k_inv.mT)
        targets = target_scale * torch.randn(n_out, n_pts, dtype=f64, generator=generator)
        beta = (k_inv @ targets[..., None])[..., 0]
        return cls(inputs, beta, k_inv, lengthscales, signal_var, noise_var)

    def kwargs(self, *, deterministic: bool = False) -> dict[str, torch.Tensor | None]:
        """Keyword arguments of ``gp_moments`` (``k_inv=None`` for gp2 when ``deterministic``)."""
        return dict(
            inputs=self.inputs,
            beta=self.beta,
            k_inv=None if deterministic else self.k_inv,
            lengthscales=self.lengthscales,
            signal_var=self.signal_var,
        )

    def posterior(self, mean_const: torch.Tensor | None = None) -> GPPosterior:
        n_out = self.beta.shape[0]
        const = torch.zeros(n_out, dtype=torch.float64) if mean_const is None else mean_const
        return GPPosterior(
            self.inputs, self.beta, self.k_inv, self.lengthscales, self.signal_var, self.noise_var, const
        )

    def predict(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior mean and latent variance at points ``x (M x F)``: both ``M x E``."""
        kern = se_kernel(x, self.inputs, self.lengthscales, self.signal_var)  # E x M x N
        mean = (kern * self.beta[:, None, :]).sum(-1)
        var = self.signal_var[:, None] - ((kern @ self.k_inv) * kern).sum(-1)
        return mean.T, var.clamp_min(0).T


def gp_moments_oracle(mean, cov, *, inputs, beta, k_inv, lengthscales, signal_var):
    """Naive gp0/gp2 via the product-of-Gaussians form of Q (``pilco_math.md`` §3(i)); loops over pairs.

    Unbatched: ``mean (F,)``, ``cov (F, F)``. Returns ``(M (E,), S (E, E), V (F, E))``.
    """
    n_out, n_in = lengthscales.shape
    eye = torch.eye(n_in, dtype=torch.float64)
    lam = torch.diag_embed(lengthscales.square())  # E x F x F
    nu = inputs - mean
    q = torch.stack(
        [
            signal_var[a]
            / torch.sqrt(torch.det(cov @ torch.linalg.inv(lam[a]) + eye))
            * torch.exp(-0.5 * (nu @ torch.linalg.inv(cov + lam[a]) * nu).sum(-1))
            for a in range(n_out)
        ]
    )
    m = (beta * q).sum(-1)
    v = torch.stack([torch.linalg.solve(cov + lam[a], (beta[a] * q[a]) @ nu) for a in range(n_out)], -1)
    second = torch.empty(n_out, n_out, dtype=torch.float64)
    for a in range(n_out):
        for b in range(n_out):
            ia, ib = torch.linalg.inv(lam[a]), torch.linalg.inv(lam[b])
            lab = torch.linalg.inv(ia + ib)
            det_r = torch.det(cov @ (ia + ib) + eye)
            diff = inputs[:, None, :] - inputs[None, :, :]
            e1 = (diff @ torch.linalg.inv(lam[a] + lam[b]) * diff).sum(-1)
            xbar = (inputs @ ia @ lab)[:, None, :] + (inputs @ ib @ lab)[None, :, :] - mean
            e2 = (xbar @ torch.linalg.inv(cov + lab) * xbar).sum(-1)
            qab = signal_var[a] * signal_var[b] / torch.sqrt(det_r) * torch.exp(-0.5 * e1 - 0.5 * e2)
            second[a, b] = beta[a] @ qab @ beta[b]
            if k_inv is not None and a == b:
                second[a, b] += signal_var[a] - (k_inv[a] * qab).sum()
    s = second - m[:, None] * m[None, :]
    return m, s, v
