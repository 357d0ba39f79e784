"""The conditional MDN's nn.Module and its exact log-density of the future.

:class:`ConditionalMDNNetwork` maps the features of an observed prefix (in the agent's
frame, :mod:`~topotorch.lowlevel.mdn.features`) to, for each homotopy class h, a class
score and its Gaussian components over the future displacement from the last observed
point (M in all, each of one class). A component's future is written in the future
basis Phi (``Tu`` steps by ``J`` functions,
:func:`~topotorch.lowlevel.basis.future_basis`): coefficients c (J, 2) with
mean ``mu`` and covariance ``S = W W^T + diag(d)`` (low rank plus diagonal, 2J x 2J),
plus white noise ``s2`` on every coordinate, so the flattened future u (2 Tu) is

    u ~ N((Phi (x) I2) mu, (Phi (x) I2) S (Phi (x) I2)^T + s2 I).

:func:`future_log_prob` evaluates that density exactly without a 2 Tu x 2 Tu matrix: the
basis of each future length is orthogonalised (Phi_t^T Phi_t = Tu I), so the future's
least-squares coefficients are a 2J-dimensional Gaussian with covariance W W^T plus a
diagonal (a LowRankMultivariateNormal, whose only factorisation is r x r) and the rest
of u is white noise of variance s2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.distributions import LowRankMultivariateNormal

__all__ = ["OBJECTIVES", "ConditionalMDNNetwork", "MDNOutput", "future_log_prob",
           "future_projection", "mixture_log_weights", "window_log_likelihood"]

_LOG_2PI = math.log(2.0 * math.pi)


@dataclass
class MDNOutput:
    """What the network gives for a batch of B prefixes: C class scores and M components,
    each of one class (``component_class``).

    Attributes
    ----------
    class_scores : Tensor (B, C)
        The score of each class read from the prefix (added to log P(h | p)).
    log_pi : Tensor (B, M)
        Within-class log weights, normalised over each class's components.
    coef_mean : Tensor (B, M, J, 2)
        Mean basis coefficients of each component's displacement.
    coef_factor : Tensor (B, M, 2J, r)
        W, the low-rank part of the coefficients' covariance (basis-major, axis-minor).
    coef_diag : Tensor (B, M, 2J)
        d, its diagonal part.
    noise_var : Tensor (B, M)
        s2, the white noise of every future coordinate.
    component_class : Tensor (M,)
        The class of each component.
    """

    class_scores: torch.Tensor
    log_pi: torch.Tensor
    coef_mean: torch.Tensor
    coef_factor: torch.Tensor
    coef_diag: torch.Tensor
    noise_var: torch.Tensor
    component_class: torch.Tensor

    def coef_cov(self) -> torch.Tensor:
        """(B, M, 2J, 2J) S = W W^T + diag(d)."""
        w = self.coef_factor
        return w @ w.transpose(-1, -2) + torch.diag_embed(self.coef_diag)


class ConditionalMDNNetwork(nn.Module):
    """An MLP trunk over prefix features and one linear head for every class's components.

    Parameters
    ----------
    n_features : int
        Size of the feature vector of a prefix.
    component_class : sequence of int
        The class (0 .. C-1) of each of the M components; every class has one at least
        (the naive twin: one class).
    n_basis : int
        J, future basis functions per axis.
    rank : int
        r, columns of W.
    hidden_sizes : sequence of int
        Widths of the trunk.
    min_var : float
        Floor of d and s2 (normalised units squared).
    """

    def __init__(self, n_features: int, component_class: Sequence[int], n_basis: int,
                 rank: int, hidden_sizes: Sequence[int] = (128, 128), min_var: float = 1e-4):
        super().__init__()
        cls = torch.as_tensor(list(component_class), dtype=torch.long)
        self.n_classes = int(cls.max()) + 1
        if cls.ndim != 1 or sorted(set(cls.tolist())) != list(range(self.n_classes)):
            raise ValueError(f"component_class must give every class 0..C-1 a component, "
                             f"got {cls.tolist()}")
        self.register_buffer("component_class", cls, persistent=False)
        # (C, M): 0 where a component is of the class, -inf elsewhere
        member = torch.full((self.n_classes, len(cls)), -math.inf)
        member[cls, torch.arange(len(cls))] = 0.0
        self.register_buffer("membership", member, persistent=False)
        self.n_components = len(cls)
        self.n_basis, self.rank, self.min_var = int(n_basis), int(rank), float(min_var)
        layers: list[nn.Module] = []
        width = int(n_features)
        for h in hidden_sizes:
            layers += [nn.Linear(width, int(h)), nn.GELU()]
            width = int(h)
        self.trunk = nn.Sequential(*layers)
        j2 = 2 * self.n_basis
        # per component: log pi, mean (2J), W (2J r), d (2J), s2
        self._per_component = 1 + j2 + j2 * self.rank + j2 + 1
        self.head = nn.Linear(width, self.n_classes + self.n_components * self._per_component)
        with torch.no_grad():  # a calm start: near-equal weights, unit coefficients
            self.head.weight.mul_(0.1)
            self.head.bias.zero_()

    def forward(self, features: torch.Tensor) -> MDNOutput:
        b, c, m, j = features.shape[0], self.n_classes, self.n_components, self.n_basis
        raw = self.head(self.trunk(features))
        scores, comps = raw[:, :c], raw[:, c:].reshape(b, m, self._per_component)
        j2 = 2 * j
        lo = 0

        def take(n):
            nonlocal lo
            out = comps[..., lo:lo + n]
            lo += n
            return out

        logits = take(1)[..., 0]
        # normalised within each class: minus the logsumexp over the class's components
        per_class = (logits[:, None, :] + self.membership).logsumexp(-1)  # (B, C)
        log_pi = logits - per_class[:, self.component_class]
        mean = take(j2).reshape(b, m, j, 2)
        factor = take(j2 * self.rank).reshape(b, m, j2, self.rank)
        diag = nn.functional.softplus(take(j2) + 0.5413) + self.min_var  # softplus(.54) = 1
        # white noise starts at 1% of the unit coefficient variance
        noise = nn.functional.softplus(take(1)[..., 0] - 4.6) + self.min_var
        return MDNOutput(scores, log_pi, mean, factor, diag, noise, self.component_class)


def future_projection(phi: np.ndarray) -> tuple[np.ndarray, int]:
    """(Phi_t, q): the future basis ``phi`` (Tu, J) orthogonalised in its own order,
    Phi_t = sqrt(Tu) Q (Gram-Schmidt, so Phi_t^T Phi_t = Tu I and the first functions stay
    the slowest), with zero columns past q = min(Tu, J) functions."""
    phi = np.asarray(phi, dtype=np.float64)
    tu, j = phi.shape
    q = min(tu, j)
    qm, r = np.linalg.qr(phi[:, :q] if tu < j else phi)
    qm = qm * np.where(np.diag(r) < 0, -1.0, 1.0)  # each keeps its B-spline's sign
    out = np.zeros((tu, j))
    out[:, :q] = math.sqrt(tu) * qm[:, :q]
    return out, q


def mixture_log_weights(out: MDNOutput, class_log_prior: torch.Tensor) -> torch.Tensor:
    """(B, M) log weight of every component: P(h | p, prefix) proportional to
    P(h | p) exp(score_h), times the within-class weights."""
    logits = class_log_prior + out.class_scores
    return torch.log_softmax(logits, dim=-1)[:, out.component_class] + out.log_pi


def future_log_prob(out: MDNOutput, coef: torch.Tensor, mask: torch.Tensor,
                    n_future: torch.Tensor, perp2: torch.Tensor) -> torch.Tensor:
    """(B, M) log N(u | component) of each window's future u (2 Tu coordinates), exactly.

    With Phi_t^T Phi_t = Tu I (:func:`future_projection`), u splits into its
    least-squares coefficients c = Phi_t^T u / Tu, distributed N(mu, W W^T + diag(d) +
    s2 / Tu I) (a LowRankMultivariateNormal), and the rest, white noise of variance s2.

    Parameters
    ----------
    out : MDNOutput
        The network's components.
    coef : Tensor (B, 2J)
        c, zero past the 2q coefficients the window's basis has.
    mask : Tensor (B, 2J)
        1 on those 2q coefficients, 0 past them.
    n_future : Tensor (B,)
        Tu, the future's steps.
    perp2 : Tensor (B,)
        |u|^2 - Tu |c|^2, the squared norm off the basis's span.
    """
    j2 = coef.shape[-1]
    tu = n_future.to(coef.dtype)
    m = mask[:, None, :]
    s2 = out.noise_var
    loc = out.coef_mean.reshape(*out.coef_mean.shape[:2], j2) * m
    factor = out.coef_factor * m[..., None]
    # past 2q: unit variance, zero residual, a known constant taken off below
    diag = torch.where(m > 0, out.coef_diag + s2[..., None] / tu[:, None, None], 1.0)
    inside = LowRankMultivariateNormal(loc, factor, diag, validate_args=False).log_prob(
        coef[:, None, :])
    n_in = mask.sum(-1)  # 2q
    n_all = 2.0 * tu
    const = 0.5 * (j2 - n_in) * _LOG_2PI - 0.5 * n_in * torch.log(tu)
    rest = (n_all - n_in)[:, None]
    outside = -0.5 * rest * (_LOG_2PI + torch.log(s2)) - 0.5 * perp2[:, None] / s2
    return inside + const[:, None] + outside


# marginal: log p(u | prefix) under the whole mixture; joint: log p(u, h | prefix) of the
# track's own class h (a class's components then model that class's futures)
OBJECTIVES = ("marginal", "joint")


def window_log_likelihood(network: ConditionalMDNNetwork, batch: dict,
                          objective: str = "marginal") -> torch.Tensor:
    """(B,) log-likelihood of each window's future (normalised units), per coordinate.

    ``batch`` holds ``features``, ``coef``, ``mask``, ``n_future``, ``perp2``, ``class_log_prior``
    (B, C) and ``label`` (B,) (:meth:`ConditionalMDN._windows`).
    """
    out = network(batch["features"])
    lp = future_log_prob(out, batch["coef"], batch["mask"], batch["n_future"], batch["perp2"])
    log_w = mixture_log_weights(out, batch["class_log_prior"])
    if objective == "joint":
        # log P(h | p, prefix) + log p(u | h, prefix), h the track's own class
        own = out.component_class[None, :] == batch["label"][:, None]
        ll = torch.where(own, log_w + lp, -torch.inf).logsumexp(-1)
    else:
        ll = (log_w + lp).logsumexp(-1)
    return ll / (2.0 * batch["n_future"]).to(ll.dtype)
