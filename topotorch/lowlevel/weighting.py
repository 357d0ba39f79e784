"""How the class weights combine P(h | p) with the evidence of the observed points.

A GMM expert's component k belongs to class h(k) and has within-class weight
w_k; given the observed points Y its log-likelihood is l_k = log N(Y | k).
With the prior log weights a_k = log P(h(k) | p) + log w_k, the three
weightings are:

- ``joint``: P(k | p, Y) proportional to P(h | p) w_k N(Y | k) (the class weight is
  P(h | p) P(Y | h): with many observed points the likelihood swamps P(h | p));
- ``paper``: the class weight is P(h | p) alone, as in the paper's equation for
  P(X | p, Y); the weights within a class come from Y;
- ``tempered``: the class weight is proportional to P(h | p) P(Y | h)^tau, within-class
  weights from Y (tau = 1 is ``joint``, tau = 0 is ``paper``).

Everything is in log space; a class with P(h | p) = 0 keeps weight exactly 0.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CLASS_WEIGHTINGS", "combine_log_weights", "log_normalise"]

CLASS_WEIGHTINGS = ("joint", "paper", "tempered")


def log_normalise(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """``a`` minus its log-sum-exp along ``axis`` (rows of -inf stay -inf)."""
    top = np.max(a, axis=axis, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    # shift before taking the log-sum: at |a| ~ 1e25 (points far away) adding log(K)
    # to the top would be lost to rounding and the weights would not sum to one
    shifted = a - top
    with np.errstate(divide="ignore"):
        return shifted - np.log(np.sum(np.exp(shifted), axis=axis, keepdims=True))


def _class_logsumexp(a: np.ndarray, members: list[np.ndarray]) -> np.ndarray:
    """(..., C) log-sum-exp of ``a`` (..., K) over each class's components."""
    out = np.empty((*a.shape[:-1], len(members)))
    for c, idx in enumerate(members):
        sub = a[..., idx]
        top = np.max(sub, axis=-1, keepdims=True)
        safe = np.where(np.isfinite(top), top, 0.0)
        with np.errstate(divide="ignore"):
            out[..., c] = np.log(np.sum(np.exp(sub - safe), axis=-1)) + safe[..., 0]
    return out


def combine_log_weights(
    log_prior: np.ndarray,
    loglik: np.ndarray,
    component_class: np.ndarray,
    weighting: str = "joint",
    tau: float = 1.0,
) -> np.ndarray:
    """Normalised log weights (..., K) of the components given the observed points.

    ``log_prior`` (..., K) is log P(h(k) | p) + log w_k, ``loglik`` (..., K) the
    log-likelihood of the observed points under each component, and
    ``component_class`` (K,) the class index of each component (-1 for none: then
    every weighting is ``joint``).
    """
    if weighting not in CLASS_WEIGHTINGS:
        raise ValueError(f"weighting must be one of {CLASS_WEIGHTINGS}, got {weighting!r}")
    joint = log_prior + loglik
    comp = np.asarray(component_class)
    if weighting == "joint" or (weighting == "tempered" and float(tau) == 1.0) or (comp < 0).all():
        return log_normalise(joint)
    labels = np.unique(comp)
    members = [np.flatnonzero(comp == c) for c in labels]
    position = np.searchsorted(labels, comp)
    class_prior = _class_logsumexp(log_prior, members)  # log P(h | p)
    class_joint = _class_logsumexp(joint, members)  # log P(h | p) + log P(Y | h)
    with np.errstate(invalid="ignore"):
        within = joint - class_joint[..., position]  # log of the weights within each class
        evidence = class_joint - class_prior  # log P(Y | h)
    within = np.where(np.isfinite(class_joint[..., position]), within, -np.inf)
    if weighting == "paper":
        class_w = class_prior
    else:
        class_w = class_prior + float(tau) * np.where(np.isfinite(class_prior), evidence, 0.0)
    class_w = log_normalise(class_w)
    return log_normalise(class_w[..., position] + within)
