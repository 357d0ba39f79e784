"""The MDN's model: a class embedding mapped to K structured Gaussians over whole trajectories.

For a homotopy class c, :class:`MDNNetwork` gives K components over the
time-major flattened trajectory x = [x_1, y_1, x_2, y_2, ...] of D = 2T
entries (normalised units): mixture log weights, a mean trajectory, and a
covariance

    Sigma = W W^T + diag(d),    W = (B (x) I_2) A,

with B the (T, n_basis) smooth temporal basis, A (2 n_basis, r) the
component's loadings in basis coordinates (with r = 2 n_basis, a full
covariance over the weights of the basis: the trajectory is a Gaussian smooth
curve plus a small independent residual) and d >= ``min_var`` a per-entry
variance.

The *shape* of the components (A and d) comes from one network shared by
every class: class embedding -> MLP trunk -> heads, so classes pool what they
learn about how trajectories vary. Their *location* (mean trajectories and
log weights) is a per-class table, like a GMM's means: set from the data
(k-means) and trained only when ``learn_location`` is true.

:func:`lowrank_log_prob` is the exact log-density under such a component
(plus an optional isotropic noise variance), by the Woodbury identity and the
matrix determinant lemma: one r x r Cholesky factor per component, never a
D x D one; :func:`conditional_log_prob` the exact predictive density of the
unobserved steps given noisy observed ones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from topotorch.errors import ConfigError

__all__ = [
    "MDNNetwork",
    "conditional_log_prob",
    "lowrank_log_prob",
    "masked_lowrank_log_prob",
    "mixture_log_prob",
]

_LOG_2PI = math.log(2.0 * math.pi)


class MDNNetwork(nn.Module):
    """Class index -> K Gaussian components over trajectories of ``basis.shape[0]`` steps.

    Parameters
    ----------
    n_classes : int
        Number of classes (rows of the embedding and of the location tables).
    basis : array of shape (T, n_basis)
        Temporal basis of the covariance loadings (a fixed buffer).
    n_components : int
        K, components per class.
    rank : int
        r, the number of correlated modes per component.
    hidden_sizes : sequence of int
        Widths of the MLP trunk over the embedding (empty: the heads read the
        embedding directly).
    embedding_dim : int
        Size of the class embedding.
    min_var : float
        Floor of every entry of ``diag`` (normalised units squared).
    learn_location : bool
        Whether the per-class means and log weights are trained (else fixed
        where :meth:`set_outputs` put them).

    Notes
    -----
    ``forward(labels)`` returns, for labels (B,): ``log_weights`` (B, K),
    ``means`` (B, K, 2T), ``factor`` (B, K, 2T, r) and ``diag`` (B, K, 2T).
    """

    def __init__(
        self,
        n_classes: int,
        basis: np.ndarray | torch.Tensor,
        n_components: int = 3,
        rank: int = 8,
        hidden_sizes: Sequence[int] = (128,),
        embedding_dim: int = 16,
        min_var: float = 1e-4,
        learn_location: bool = False,
    ) -> None:
        super().__init__()
        basis = torch.as_tensor(np.asarray(basis), dtype=torch.float32)
        if basis.ndim != 2 or basis.shape[1] > basis.shape[0]:
            raise ConfigError(f"basis must be (T, n_basis <= T), got {tuple(basis.shape)}")
        if int(n_components) < 1 or int(rank) < 0 or int(n_classes) < 1:
            raise ConfigError(
                f"need n_classes >= 1, n_components >= 1, rank >= 0; got {n_classes}, "
                f"{n_components}, {rank}"
            )
        if not (math.isfinite(min_var) and min_var > 0):
            raise ConfigError(f"min_var must be > 0, got {min_var}")
        self.register_buffer("basis", basis)
        self.n_steps, self.n_basis = int(basis.shape[0]), int(basis.shape[1])
        self.n_components, self.rank = int(n_components), int(rank)
        self.min_var = float(min_var)
        dim = 2 * self.n_steps
        c, k, r = int(n_classes), self.n_components, self.rank
        self.logits = nn.Parameter(torch.zeros(c, k), requires_grad=bool(learn_location))
        self.means = nn.Parameter(torch.zeros(c, k, dim), requires_grad=bool(learn_location))
        self.embedding = nn.Embedding(c, int(embedding_dim))
        layers: list[nn.Module] = []
        width = int(embedding_dim)
        for h in hidden_sizes:
            layers += [nn.Linear(width, int(h)), nn.SiLU()]
            width = int(h)
        self.trunk = nn.Sequential(*layers)
        self.head_loadings = nn.Linear(width, k * 2 * self.n_basis * r) if r else None
        self.head_diag = nn.Linear(width, k * dim)

    def forward(
        self, labels: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        b, k, r = labels.shape[0], self.n_components, self.rank
        t, n = self.n_steps, self.n_basis
        z = self.trunk(self.embedding(labels))
        log_weights = torch.log_softmax(self.logits[labels], dim=-1)
        means = self.means[labels]
        diag = nn.functional.softplus(self.head_diag(z)).reshape(b, k, 2 * t) + self.min_var
        if self.head_loadings is None:
            factor = means.new_zeros((b, k, 2 * t, 0))
        else:
            a = self.head_loadings(z).reshape(b, k, n, 2 * r)  # (basis j, coordinate a x mode)
            # W[2s + a, m] = sum_j B[s, j] A[j, a, m]: time-major rows
            factor = torch.matmul(self.basis.to(a.dtype), a).reshape(b, k, 2 * t, r)
        return log_weights, means, factor, diag

    @torch.no_grad()
    def set_outputs(
        self,
        log_weights: torch.Tensor,
        means: torch.Tensor,
        loadings: torch.Tensor | None,
        diag: torch.Tensor,
    ) -> None:
        """Set the tables and the heads so that class c's outputs are the given targets.

        ``log_weights`` (C, K), ``means`` (C, K, 2T), ``loadings`` (C, K,
        2 n_basis, r) in basis coordinates (row 2j + a: function j, coordinate
        a) and ``diag`` (C, K, 2T) > ``min_var``. The trunk is kept; each head
        gets the minimum-norm least-squares weights on the trunk's class
        features (exact when the features of the C classes, plus a constant,
        are independent: C <= width + 1).
        """
        self.logits.copy_(log_weights.to(self.logits.dtype))
        self.means.copy_(means.to(self.means.dtype))
        z = self.trunk(self.embedding.weight)  # (C, width)
        feats = torch.cat([z, torch.ones_like(z[:, :1])], dim=1).double()
        c = z.shape[0]
        soft = torch.log(torch.expm1((diag - self.min_var).clamp_min(1e-8)))  # softplus^-1
        targets = [(self.head_diag, soft.reshape(c, -1))]
        if self.head_loadings is not None and loadings is not None:
            n, r = self.n_basis, self.rank
            # (C, K, n, 2, r) -> the head's layout (C, K, n, 2 r): [j, a r + m]
            a = loadings.reshape(c, self.n_components, n, 2, r).reshape(c, -1)
            targets.append((self.head_loadings, a))
        for head, y in targets:
            sol = torch.linalg.lstsq(feats, y.double().to(feats.device),
                                     driver="gelsd").solution  # (width + 1, out)
            head.weight.copy_(sol[:-1].T.to(head.weight.dtype))
            head.bias.copy_(sol[-1].to(head.bias.dtype))

    def per_class(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Every class's components: the outputs of :meth:`forward` on ``0 .. C-1``."""
        labels = torch.arange(self.embedding.num_embeddings, device=self.basis.device)
        return self(labels)


def lowrank_log_prob(
    x: torch.Tensor,
    means: torch.Tensor,
    factor: torch.Tensor,
    diag: torch.Tensor,
    noise: float = 0.0,
) -> torch.Tensor:
    """log N(x | means, W W^T + diag(d) + noise I), broadcast over leading axes.

    ``x`` (..., D), ``means`` (..., D), ``factor`` W (..., D, r), ``diag`` d
    (..., D). With E = diag(d) + noise I and the capacitance C = I + W^T E^-1 W
    (Cholesky factor L_C), the Woodbury identity gives the Mahalanobis term
    r^T E^-1 r - |L_C^-1 W^T E^-1 r|^2 and the determinant lemma
    log|Sigma| = log|E| + 2 sum log diag L_C.
    """
    e = diag + float(noise)
    res = x - means
    res_e = res / e
    maha = (res * res_e).sum(-1)
    logdet = torch.log(e).sum(-1)
    r = factor.shape[-1]
    if r:
        w_e = factor / e[..., None]  # E^-1 W
        cap = torch.matmul(factor.transpose(-1, -2), w_e)
        cap = cap + torch.eye(r, dtype=cap.dtype, device=cap.device)
        chol = torch.linalg.cholesky(cap)
        u = torch.matmul(res_e[..., None, :], factor)[..., 0, :]  # W^T E^-1 r
        v = torch.linalg.solve_triangular(chol, u[..., None], upper=False)[..., 0]
        maha = maha - (v * v).sum(-1)
        logdet = logdet + 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    return -0.5 * (maha + logdet + x.shape[-1] * _LOG_2PI)


def masked_lowrank_log_prob(
    x: torch.Tensor,
    means: torch.Tensor,
    factor: torch.Tensor,
    diag: torch.Tensor,
    mask: torch.Tensor,
) -> torch.Tensor:
    """log-density of the entries of ``x`` where ``mask`` (..., D) is 1 (their marginal).

    The marginal of a low-rank-plus-diagonal Gaussian over a subset of its
    entries is one too (the rows of W and d on that subset), so the Woodbury
    form of :func:`lowrank_log_prob` applies with the other entries masked
    out. An all-zero mask gives 0.
    """
    m = mask.to(x.dtype)
    res = x - means
    inv = m / diag  # E^-1 on the kept entries, 0 elsewhere
    res_e = res * inv
    maha = (res * res_e).sum(-1)
    logdet = (torch.log(diag) * m).sum(-1)
    r = factor.shape[-1]
    if r:
        cap = torch.matmul(factor.transpose(-1, -2), factor * inv[..., None])
        cap = cap + torch.eye(r, dtype=cap.dtype, device=cap.device)
        chol = torch.linalg.cholesky(cap)
        u = torch.matmul(res_e[..., None, :], factor)[..., 0, :]
        v = torch.linalg.solve_triangular(chol, u[..., None], upper=False)[..., 0]
        maha = maha - (v * v).sum(-1)
        logdet = logdet + 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    return -0.5 * (maha + logdet + m.sum(-1) * _LOG_2PI)


def conditional_log_prob(
    x: torch.Tensor,
    log_weights: torch.Tensor,
    means: torch.Tensor,
    factor: torch.Tensor,
    diag: torch.Tensor,
    n_obs: torch.Tensor,
    noise: float,
) -> torch.Tensor:
    """(B,) log p(x_u | y_o): the unobserved entries given the first ``n_obs`` steps.

    ``x`` (B, D) is a whole trajectory; its first 2 n_obs entries are seen
    with the noise variance ``noise`` added (the observations y_o), the rest
    (x_u) are scored clean, under the (B, K) mixtures: the log of the joint
    mixture density of (y_o, x_u) minus that of y_o alone, each exact. The
    predictive density that a query's posterior gives.
    """
    dim = x.shape[-1]
    observed = (torch.arange(dim, device=x.device)[None, :] < 2 * n_obs[:, None]).to(x.dtype)
    xk = x[:, None, :]
    joint = masked_lowrank_log_prob(
        xk, means, factor, diag + noise * observed[:, None], torch.ones_like(observed[:, None]))
    prefix = masked_lowrank_log_prob(xk, means, factor, diag + noise, observed[:, None])
    return (torch.logsumexp(log_weights + joint, -1)
            - torch.logsumexp(log_weights + prefix, -1))


def mixture_log_prob(
    x: torch.Tensor,
    log_weights: torch.Tensor,
    means: torch.Tensor,
    factor: torch.Tensor,
    diag: torch.Tensor,
    noise: float = 0.0,
) -> torch.Tensor:
    """(B,) log-density of flattened trajectories ``x`` (B, D) under (B, K) mixtures."""
    comp = lowrank_log_prob(x[:, None, :], means, factor, diag, noise)
    return torch.logsumexp(log_weights + comp, dim=-1)
